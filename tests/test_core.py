"""core/: numpy-only math, against Drake as an oracle and against its own identities."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from pydrake.math import RotationMatrix
from pydrake.multibody.math import SpatialForce

from toro_balance.core.contact import (
    contact_rows_local,
    cop_local,
    newly_lost,
    relax,
    rows_in_world,
)
from toro_balance.core.impedance import impedance_wrench, impedance_wrenches
from toro_balance.core.rotation import (
    axis_angle_to_matrix,
    matrices_to_quats,
    matrix_to_quat,
    quat_to_matrix,
    quaternion_average,
    quats_to_matrices,
    split_vertical_horizontal,
    spring_potential,
    spring_torque,
    spring_torques,
)
from toro_balance.core.spatial import (
    block_rotation,
    grasp_block,
    rotated_grasp_matrix,
    shift_wrench,
    skew,
)
from toro_balance.core.torque import (
    damped_pinv,
    dynamically_consistent_pinv_T,
    null_space_projector,
    null_space_torque,
)
from toro_balance.core.trajectory import min_jerk, sine_with_envelope, waypoint_path
from toro_balance.core.wrench_qp import (
    ContactSpec,
    WrenchQpBuilder,
    build_qp,
    max_violation,
    task_weights,
)
from toro_balance.solvers import BACKENDS, WrenchQpSolver

MG = 76.4 * 9.81


def test_core_does_not_import_drake():
    code = (
        "import sys; sys.modules['pydrake'] = None\n"
        "import toro_balance.core.spatial, toro_balance.core.rotation, toro_balance.core.contact\n"
        "import toro_balance.core.impedance, toro_balance.core.torque, toro_balance.core.wrench_qp\n"
        "import toro_balance.core.trajectory\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def _random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    return quat_to_matrix(q / np.linalg.norm(q))


def test_grasp_matrix_matches_drake_spatial_force_shift(rng):
    """(6): G~_i F_i is F_i shifted from x_i to the CoM (Drake's SpatialForce.Shift)."""
    for _ in range(20):
        p_WC, p_WE = rng.normal(size=3), rng.normal(size=3)
        F = rng.normal(size=6)  # (f, tau) at E, in world
        drake = SpatialForce(tau=F[3:6], f=F[0:3]).Shift(p_WC - p_WE)
        ours = grasp_block(p_WE - p_WC) @ F
        np.testing.assert_allclose(ours[0:3], drake.translational(), atol=1e-12)
        np.testing.assert_allclose(ours[3:6], drake.rotational(), atol=1e-12)
        np.testing.assert_allclose(shift_wrench(F, p_WC - p_WE), ours, atol=1e-12)
    p_WE = rng.normal(size=(3, 3))
    G = rotated_grasp_matrix(np.zeros(3), p_WE)
    assert G.shape == (6, 18)
    np.testing.assert_allclose(G[:, 6:12], grasp_block(p_WE[1]))


def test_skew_is_the_cross_product(rng):
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b))


def test_quaternion_round_trip_matches_drake(rng):
    for _ in range(20):
        R = _random_rotation(rng)
        q = matrix_to_quat(R)
        np.testing.assert_allclose(quat_to_matrix(q), R, atol=1e-12)
        qd = RotationMatrix(R).ToQuaternion().wxyz()
        assert abs(abs(qd @ q) - 1.0) < 1e-12


def test_spring_torque_is_minus_gradient_of_potential(rng):
    """(46) = -dV/dphi of (45), for a rotation phi of A' applied in frame A."""
    for _ in range(10):
        A = rng.normal(size=(3, 3))
        Sigma = A @ A.T + np.eye(3)
        R = axis_angle_to_matrix(rng.uniform(-1.0, 1.0, size=3))
        h = 1e-6
        grad = np.zeros(3)
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            grad[k] = (
                spring_potential(Sigma, axis_angle_to_matrix(e) @ R)
                - spring_potential(Sigma, axis_angle_to_matrix(-e) @ R)
            ) / (2 * h)
        np.testing.assert_allclose(spring_torque(Sigma, R), -grad, rtol=1e-5, atol=1e-7)


def test_spring_small_angle_is_a_linear_spring():
    Sigma = np.diag([200.0, 100.0, 100.0])
    theta = np.array([1e-4, -2e-4, 3e-4])
    np.testing.assert_allclose(
        spring_torque(Sigma, axis_angle_to_matrix(theta)), -Sigma @ theta, rtol=1e-3
    )


def test_quaternion_average_of_rotations_about_one_axis_is_the_middle():
    axis = np.array([0.3, -0.5, 0.8])
    axis /= np.linalg.norm(axis)
    qa = matrix_to_quat(axis_angle_to_matrix(0.2 * axis))
    qb = matrix_to_quat(axis_angle_to_matrix(0.8 * axis))
    mid = quaternion_average(np.array([qa, -qb]), np.array([0.5, 0.5]))  # sign-flipped input
    np.testing.assert_allclose(quat_to_matrix(mid), axis_angle_to_matrix(0.5 * axis), atol=1e-12)


def test_vertical_horizontal_split_recomposes(rng):
    for _ in range(20):
        R = _random_rotation(rng)
        R_ver, R_hor = split_vertical_horizontal(R)
        np.testing.assert_allclose(R_ver @ R_hor, R, atol=1e-12)
        # R_hor depends only on the world's vertical seen in the frame (R^T e_z): a yaw
        # about the world's vertical applied to R leaves it unchanged.
        yaw = axis_angle_to_matrix(np.array([0.0, 0.0, rng.uniform(-3.0, 3.0)]))
        np.testing.assert_allclose(split_vertical_horizontal(yaw @ R)[1], R_hor, atol=1e-12)
        np.testing.assert_allclose(R_ver[:, 2], [0, 0, 1], atol=1e-12)  # about vertical
        q = matrix_to_quat(R_hor)
        assert abs(q[3]) < 1e-12  # axis in the horizontal plane


def test_contact_rows_accept_inside_and_reject_outside(rng):
    """Every wrench that four corner forces inside the friction pyramid can produce is
    accepted (the rows are necessary conditions of the rectangle's wrench cone)."""
    x0, x1, y0, y1, mu = -0.07, 0.13, -0.045, 0.045, 0.4
    C, d = contact_rows_local(50.0, mu, (x0, x1), (y0, y1))
    corners = [np.array([x, y, 0.0]) for x in (x0, x1) for y in (y0, y1)]
    inside = []
    for _ in range(500):
        F = np.zeros(6)
        for p in corners:
            fz = rng.uniform(15.0, 200.0)
            f = np.array([*(rng.uniform(-1, 1, size=2) * mu * fz), fz])
            F[0:3] += f
            F[3:6] += np.cross(p, f)
        inside.append(F)
        assert np.all(C @ F <= d + 1e-9)
    # CoP (34) of a pure normal force at (px, py).
    F = np.array([0, 0, 100.0, 0.02 * 100.0, -0.05 * 100.0, 0])
    np.testing.assert_allclose(cop_local(F), [0.05, 0.02])
    fz = 300.0
    bad = {
        "min_force": np.array([0, 0, 40.0, 0, 0, 0]),
        "friction_+x": np.array([0.41 * fz, 0, fz, 0, 0, 0]),
        "friction_-y": np.array([0, -0.41 * fz, fz, 0, 0, 0]),
        "cop_y_max": np.array([0, 0, fz, 0.046 * fz, 0, 0]),
        "cop_x_max": np.array([0, 0, fz, 0, -0.131 * fz, 0]),
        "cop_x_min": np.array([0, 0, fz, 0, 0.071 * fz, 0]),
        "yaw": np.array([0, 0, fz, 0, -0.03 * fz, 1.05 * mu * 0.145 * fz]),  # CoP at the centre
    }
    for name, F in bad.items():
        assert np.any(C @ F > d + 1e-9), name
    # Relaxed rows (activation 0) accept what the contact would not; activation 1 is
    # the model; half way the slack is gone and f_min ramps.
    dr = relax(d, 50.0, 0.0, 0.0, 0.0, 2000.0, 500.0)
    assert np.all(C @ bad["min_force"] <= dr)
    np.testing.assert_allclose(relax(d, 50.0, 1.0, 1.0, 1.0, 2000.0, 500.0), d)
    assert relax(d, 50.0, 0.75, 1.0, 1.0, 2000.0, 500.0)[0] == pytest.approx(-25.0)


def test_contact_rows_rotate_with_the_frame(rng):
    C, d = contact_rows_local(20.0, 0.4, (-0.03, 0.03), (-0.03, 0.03))
    R = _random_rotation(rng)
    F_local = np.array([1.0, -2.0, 100.0, 0.5, -0.5, 0.1])
    F_world = np.concatenate((R @ F_local[0:3], R @ F_local[3:6]))
    np.testing.assert_allclose(rows_in_world(C, R) @ F_world, C @ F_local, atol=1e-10)


def test_impedance_sign_and_gains():
    """(19)/(20): a displacement +dx gives F = K dx (the expected external wrench)."""
    K, D, S, B = (
        np.array([600.0, 600, 600]),
        np.array([30.0, 30, 30]),
        np.array([15.0, 15, 15]),
        np.array([0.5, 0.5, 0.5]),
    )
    F = impedance_wrench(
        np.array([0.01, 0, 0]), np.zeros(3), np.array([0, 0.1, 0]), np.zeros(3),
        axis_angle_to_matrix(np.array([0, 0, 0.01])), np.eye(3), np.zeros(3), np.zeros(3),
        K, D, S, B, gains_in_desired_frame=True,
    )  # fmt: skip
    np.testing.assert_allclose(F[0:3], [6.0, 3.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(F[3:6], [0, 0, 0.15], rtol=1e-4)


def test_damped_pinv_and_dynamically_consistent_inverse(rng):
    J = rng.normal(size=(6, 9))
    np.testing.assert_allclose(damped_pinv(J, 0.0), np.linalg.pinv(J), atol=1e-10)
    np.testing.assert_allclose(
        damped_pinv(J.T, 0.1), np.linalg.solve(J @ J.T + 0.01 * np.eye(6), J), atol=1e-10
    )
    A = rng.normal(size=(9, 9))
    M = A @ A.T + 9 * np.eye(9)
    JTp = dynamically_consistent_pinv_T(J, M)
    np.testing.assert_allclose(JTp @ J.T, np.eye(6), atol=1e-10)
    N = null_space_projector(J, M)
    # (37): the projected torque produces no task-space acceleration, J M^-1 N tau = 0.
    np.testing.assert_allclose(J @ np.linalg.solve(M, N @ rng.normal(size=9)), 0, atol=1e-10)


def test_minimum_jerk_and_sine_are_smooth():
    assert min_jerk(0.0) == (0.0, 0.0, 0.0) and min_jerk(1.0) == (1.0, 0.0, 0.0)
    h, dh, _ = min_jerk(0.5)
    assert h == pytest.approx(0.5) and dh == pytest.approx(1.875)
    times, pts = np.array([1.0, 2.0]), np.array([[0, 0.05, 0], [0, 0.05, 0]])
    p, v, a = waypoint_path(0.5, times, pts, "minimum_jerk")
    assert p[1] == pytest.approx(0.025) and a[1] == pytest.approx(0.0, abs=1e-12)
    p, _, _ = waypoint_path(0.999, times, pts, "step")
    assert p[1] == 0.0
    # Envelope ramps: finite differences of y match ydot, and acceleration is continuous.
    ts = np.linspace(0.0, 22.0, 22001)
    y = np.array([sine_with_envelope(t, 0.06, 1 / 3, 1.0, 5.0, 10.0, 5.0) for t in ts])
    np.testing.assert_allclose(np.gradient(y[:, 0], ts), y[:, 1], atol=2e-4)
    assert np.max(np.abs(np.diff(y[:, 2]))) < 1e-3  # no spikes at the ramp corners
    assert np.max(np.abs(y[:, 0])) == pytest.approx(0.06, rel=1e-3)


# --------------------------------------------------------------------------- the QP
def _feet(y=0.113):
    specs = [
        ContactSpec(
            50.0,
            0.4,
            (-0.07, 0.13),
            (-0.045, 0.045),
            np.array([1e-3] * 3 + [1.0] * 3),
            np.full(6, 1e3),
        )
        for _ in range(2)
    ]
    p_WE = np.array([[0.0, -y, 0.0], [0.0, y, 0.0]])
    return specs, p_WE


def _static_qp(p_WC, F_d=None, tau_rows=False):
    specs, p_WE = _feet()
    G = rotated_grasp_matrix(p_WC, p_WE)
    W_c = np.array([0, 0, MG, 0, 0, 0])
    Fd = np.zeros((2, 6)) if F_d is None else F_d
    kw = {}
    if tau_rows:
        J = np.random.default_rng(0).normal(size=(12, 12)) * 0.3
        kw = dict(J=J, ff=np.zeros(12), tau_offset=np.zeros(12), tau_max=np.full(12, 150.0))
    return (
        build_qp(G, W_c, np.full(6, 1e6), [np.eye(3)] * 2, np.ones((2, 6)), specs, Fd, Fd, **kw),
        G,
        W_c,
    )


@pytest.mark.parametrize("backend", BACKENDS)
def test_symmetric_stance_splits_the_weight_evenly(backend):
    qp, G, W_c = _static_qp(np.array([0.0, 0.0, 0.96]))
    sol = WrenchQpSolver(backend, 12, qp.A.shape[0]).solve(qp)
    assert sol.success
    F = sol.x.reshape(2, 6)
    assert F[0, 2] == pytest.approx(MG / 2, abs=1.0) and F[1, 2] == pytest.approx(MG / 2, abs=1.0)
    np.testing.assert_allclose(G @ sol.x, W_c, atol=1.0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_qp_meets_hard_constraints_within_tolerance(backend, rng):
    # Tolerances: the active-set solvers and Clarabel are exact to ~1e-6; OSQP's eps
    # 1e-6 gives <0.05 N.
    tol = {"daqp": 1e-6, "clarabel": 1e-5, "osqp": 0.05}[backend]
    solver = None
    for _ in range(10):
        p_WC = np.array(
            [rng.uniform(-0.05, 0.1), rng.uniform(-0.2, 0.2), 0.96]
        )  # some beyond a foot
        qp, G, W_c = _static_qp(p_WC, tau_rows=True)
        solver = solver or WrenchQpSolver(backend, 12, qp.A.shape[0])
        sol = solver.solve(qp)
        assert sol.success
        assert max_violation(qp, sol.x) < tol


def test_the_slack_form_has_the_condensed_minimizer(rng):
    """delta_c as a variable with the rows G F - delta_c = W_c (the form every back end
    solves) has the minimizer of the condensed cost |G F - W_c|^2_Qc + (27) + (28) under
    the same inequalities, also where (29) cannot be met (the CoM beyond the feet)."""
    import daqp

    for y in (0.0, 0.15, 0.4):  # 0.4 m: beyond the feet, delta_c far from 0
        qp, G, W_c = _static_qp(np.array([0.02, y, 0.96]), tau_rows=True)
        sol = WrenchQpSolver("daqp", 12, qp.A.shape[0]).solve(qp)
        assert sol.success
        Q_c = np.diag(qp.H[12:, 12:])
        eq = qp.blocks["com"]
        H = qp.H[:12, :12] + G.T @ np.diag(Q_c) @ G
        g = qp.g[:12] - G.T @ (Q_c * W_c)
        rows = np.ones(qp.A.shape[0], dtype=bool)
        rows[eq] = False
        A = qp.A[rows, :12]
        lo, hi = np.maximum(qp.lb[rows], -1e30), np.minimum(qp.ub[rows], 1e30)
        x, _, flag, _ = daqp.solve(H, g, A, hi, lo, np.zeros(A.shape[0], dtype=np.int32))
        assert flag >= 1
        np.testing.assert_allclose(sol.x, x, atol=1e-4 * max(1.0, np.abs(x).max()))
        np.testing.assert_allclose(sol.delta_c, G @ sol.x - W_c, atol=1e-6)
        if y == 0.4:
            assert np.linalg.norm(sol.delta_c) > 1.0


def test_static_case_of_remark_4():
    """Remark 4 / (21): at rest the balancing wrenches generate the whole CoM wrench
    (delta_c = 0 up to the soft weighting) and, with the CoM between the feet, F_bal is
    what the QP commands: sum f_z = m g, the moments about the CoM vanish."""
    p_WC = np.array([0.02, 0.03, 0.96])
    qp, G, W_c = _static_qp(p_WC)
    sol = WrenchQpSolver("daqp", 12, qp.A.shape[0]).solve(qp)
    F = sol.x.reshape(2, 6)
    np.testing.assert_allclose(G @ sol.x, W_c, atol=0.05)  # Q_c >> Q_bal
    assert F[:, 2].sum() == pytest.approx(MG, abs=0.05)
    # The foot under the CoM carries more (weight shifted, as in section 5.1).
    assert F[1, 2] > F[0, 2]


def _feet_and_free_hand(free):
    """Both feet balancing, a hand 1.4 m up and 0.4 m out in the impedance task (target
    wrench 0), and a CoM wrench the feet cannot give: a 150 N sideways force at the
    CoM, whose moment needs a CoP 0.19 m beyond the CoM, outside both soles."""
    specs, p_feet = _feet()
    hand = ContactSpec(20.0, 0.4, (-0.03, 0.03), (-0.03, 0.03), np.full(6, 1 / 40), np.full(6, 1e3))
    p_WC = np.array([0.0, 0.0, 0.96])
    p_WE = np.vstack((p_feet, [0.3, -0.4, 1.4]))
    G = rotated_grasp_matrix(p_WC, p_WE)
    W_c = np.array([0.0, 150.0, MG, 0.0, 0.0, 0.0])
    w = np.vstack((np.ones((2, 6)), np.zeros((1, 6))))
    targets = np.zeros((3, 6))
    qp = build_qp(
        G,
        W_c,
        np.full(6, 1e6),
        [np.eye(3)] * 3,
        w,
        specs + [hand],
        targets,
        targets,
        free=np.array([False, False, free]),
    )
    sol = WrenchQpSolver("daqp", 18, qp.A.shape[0]).solve(qp)
    assert sol.success
    return sol.x.reshape(3, 6), G, W_c, qp


def test_a_free_end_effector_keeps_its_impedance_wrench():
    """With Table 1's Q_c = 1e6 against Q_int = 1e3, the QP meets an infeasible CoM
    wrench (29) by relaxing (28) at a hand in the air: tens of N a limb in free space
    cannot exert. Marked free (weight 1e8), the hand keeps its impedance wrench to within
    Q_c / free_weight of the CoM residual, and (29) is relaxed instead."""
    F_used, G, W_c, _ = _feet_and_free_hand(free=False)
    F_free, _, _, qp = _feet_and_free_hand(free=True)
    assert np.abs(F_used[2]).max() > 10.0  # relaxed (28): the hand "pushes" on the air
    residual = np.linalg.norm(G @ F_free.ravel() - W_c)
    assert residual > 10.0  # the CoM wrench is what gives way now
    # Q_c / free_weight = 1e-2, times the hand's lever about the CoM (~1.5 m):
    assert np.abs(F_free[2]).max() < 0.03 * residual
    assert max_violation(qp, F_free.ravel()) < 1e-6  # the feet's contact model holds


def test_free_weight_blends_continuously_to_balancing():
    """A free end effector with a fractional assignment (a contact declared lost, blended
    to interaction): its (28) weight moves between free_weight and Q_int with the
    assignment, log-linearly, so the
    log of the blended DoF's total weight is the quadratic (1-s)^2 a + s(1-s) b + s c in
    the blend s (a = ln 1e8, b = ln Q_int = ln 1e3, c = ln Q_bal = ln 1e-3), without jumps;
    its slope is largest at s = 0: |-2a + b + c| = 36.8, i.e. 0.074 per 1 ms tick of a
    0.5 s blend."""
    specs, _ = _feet()
    b = WrenchQpBuilder(specs[:1], free_weight=1e8)
    free = np.array([True])
    prev = None
    worst = 0.0
    for s in np.linspace(0.0, 1.0, 501):
        w = np.array([[0.0, 0.0, s, 0.0, 0.0, 0.0]])
        qb, qi, _ = b.weights(w, free)
        total = qb + qi
        if prev is not None:
            worst = max(worst, float(np.max(np.abs(np.log(total / prev)))))
        prev = total
    assert b.weights(np.zeros((1, 6)), free)[1] == pytest.approx(np.full((1, 6), 1e8))
    assert worst < 0.075
    # Not free: exactly Table 1's weights.
    np.testing.assert_allclose(b.weights(np.zeros((1, 6)), None)[1], np.full((1, 6), 1e3))


# ------------------------------------------------------------------ batched forms (tick)


def _random_rotations(rng, n):
    R = [quat_to_matrix(rng.normal(size=4)) for _ in range(n)]
    R += [np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])]
    return np.array(R)


def test_batched_rotation_helpers_equal_the_single_ones(rng):
    R = _random_rotations(rng, 60)
    Q = matrices_to_quats(R)
    for Ri, qi in zip(R, Q, strict=True):
        np.testing.assert_allclose(qi, matrix_to_quat(Ri), atol=1e-12)
    np.testing.assert_allclose(quats_to_matrices(Q), R, atol=1e-12)
    # small errors take the vectorized trace branch
    small = np.array([axis_angle_to_matrix(0.2 * rng.normal(size=3)) for _ in range(8)])
    for Ri, qi in zip(small, matrices_to_quats(small), strict=True):
        np.testing.assert_allclose(qi, matrix_to_quat(Ri), atol=1e-12)
    S = rng.uniform(1.0, 300.0, size=(len(R), 3))
    for Si, Ri, ti in zip(S, R, spring_torques(S, R), strict=True):
        np.testing.assert_allclose(ti, spring_torque(np.diag(Si), Ri), atol=1e-9)


def test_batched_impedance_equals_the_single_one(rng):
    k = 5
    p, pd, v, vd, w, wd = (rng.normal(size=(k, 3)) for _ in range(6))
    R, Rd = _random_rotations(rng, k)[:k], _random_rotations(rng, k)[:k]
    K, D, L, B = (rng.uniform(1.0, 600.0, size=(k, 3)) for _ in range(4))
    for in_world in (False, True):
        out = impedance_wrenches(p, pd, v, vd, R, Rd, w, wd, K, D, L, B, in_world)
        for i in range(k):
            ref = impedance_wrench(
                p[i],
                pd[i],
                v[i],
                vd[i],
                R[i],
                Rd[i],
                w[i],
                wd[i],
                K[i],
                D[i],
                L[i],
                B[i],
                gains_in_desired_frame=not in_world,
            )
            np.testing.assert_allclose(out[i], ref, atol=1e-9)


def test_null_space_torque_equals_the_projector(rng):
    J = rng.normal(size=(24, 27))
    A = rng.normal(size=(27, 27))
    M = A @ A.T + 27.0 * np.eye(27)
    tau0 = rng.normal(size=27)
    for rho in (0.0, 0.05):
        np.testing.assert_allclose(
            null_space_torque(J, M, tau0, rho), null_space_projector(J, M, rho) @ tau0, atol=1e-9
        )


def test_qp_builder_reuses_its_caches_correctly(rng):
    """One builder over changing assignments and frames gives what a fresh build gives."""
    specs = [
        ContactSpec(
            50.0,
            0.4,
            (-0.06, 0.12),
            (-0.035, 0.035),
            np.r_[[1e-3] * 3, [1.0] * 3],
            np.full(6, 1e3),
            torsion=i % 2 == 0,
        )
        for i in range(3)
    ]
    builder = WrenchQpBuilder(specs)
    for _ in range(4):
        G = rotated_grasp_matrix(rng.normal(size=3), rng.normal(size=(3, 3)))
        R = _random_rotations(rng, 3)[:3]
        w = rng.uniform(0.0, 1.0, size=(3, 6))
        Fb, Fi = rng.normal(size=(3, 6)), rng.normal(size=(3, 6))
        J = rng.normal(size=(18, 10))
        tau_max = np.where(rng.uniform(size=10) < 0.3, np.inf, 80.0)
        args = (G, rng.normal(size=6) * 100, np.full(6, 1e6), R, w)
        a = builder.build(*args, Fb, Fi, J=J, tau_max=tau_max)
        b = WrenchQpBuilder(specs).build(*args, Fb, Fi, J=J, tau_max=tau_max)
        for name in ("H", "g", "A", "lb", "ub", "x_shift"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        # and the per-block definition of (27)/(28): H_ii = Rb diag(qb + qi) Rb^T; (29) is
        # Q_c on delta_c, and its rows G F - delta_c = W_c close A.
        qb, qi = task_weights(w[1], specs[1].Q_bal, specs[1].Q_int)
        Rb = block_rotation(R[1])
        Hii = Rb @ np.diag(qb + qi) @ Rb.T
        np.testing.assert_allclose(a.H[6:12, 6:12], Hii, rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(a.H[18:, 18:], np.diag(np.full(6, 1e6)))
        np.testing.assert_array_equal(a.A[a.blocks["com"], :18], G)
        np.testing.assert_array_equal(a.A[a.blocks["com"], 18:], -np.eye(6))
        np.testing.assert_array_equal(a.lb[a.blocks["com"]], args[1])
        np.testing.assert_array_equal(a.ub[a.blocks["com"]], args[1])


def test_newly_lost_never_drops_the_last_support():
    T, F = True, False
    # feet 0, 1 (supports), bar hand 2 (not a support)
    sup = np.array([T, T, F])
    # only the hand past the threshold: it is lost, the feet stay
    assert newly_lost(np.array([F, F, T]), np.array([0.0, 0.0, 0.1]), sup).tolist() == [F, F, T]
    # one foot past it: lost, the other remains
    assert newly_lost(np.array([T, F, F]), np.array([0.05, 0.01, 0.0]), sup).tolist() == [T, F, F]
    # both feet past it: the one that drifted least is kept, the hand still goes
    got = newly_lost(np.array([T, T, T]), np.array([0.03, 0.05, 0.1]), sup)
    assert got.tolist() == [F, T, T]
    # the last remaining support (the other already lost, so not in sup) is kept
    assert newly_lost(
        np.array([F, T, F]), np.array([0.0, 0.05, 0.0]), np.array([F, T, F])
    ).tolist() == [F, F, F]
    # no support left at all (nothing to keep): candidates go through unchanged
    assert newly_lost(
        np.array([F, F, T]), np.array([0.0, 0.0, 0.1]), np.array([F, F, F])
    ).tolist() == [F, F, T]
