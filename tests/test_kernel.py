"""The compiled kernel against the numpy reference it reimplements.

Tolerances: the kernel evaluates the same formulas in another order, so its QP
matrices and quantities agree to rounding (relative 1e-12 of each array's scale). The
QP solution amplifies rounding by H's condition (Q_c = 1e6 against Q_bal = 1e-3; ~1e-4 N
seen with six feet sharing the load), so forces and torques are compared to 1e-3 N / N m:
a thousandth of the QP accuracy target (1 N, design.md section 8).
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector

from toro_balance import kernel
from toro_balance._native.build import find_compiler
from toro_balance.config import ConfigError, load_scenario
from toro_balance.core.estimation import estimate_base
from toro_balance.core.rotation import axis_angle_to_matrix, matrix_to_quat, quat_to_matrix
from toro_balance.diagram import build_diagram
from toro_balance.resources import scenario_path

needs_kernel = pytest.mark.skipif(not kernel.available(), reason=kernel.status())


def test_kernel_is_built_where_a_compiler_exists():
    # The install (hatch_build.py) compiles it whenever a C compiler is on the machine.
    if find_compiler() is None:
        pytest.skip("no C compiler: the numpy path is the documented fallback")
    assert kernel.available(), kernel.status()
    assert kernel.status().startswith("native:")


def _close(a, b, rel=1e-12):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert np.array_equal(np.isfinite(a), np.isfinite(b))
    fin = np.isfinite(a)
    scale = max(1.0, float(np.max(np.abs(a[fin]), initial=0.0)))
    assert np.max(np.abs(a[fin] - b[fin]), initial=0.0) <= rel * scale


def _balancer_inputs(name: str, *overrides: str, t: float = 0.3):
    st = build_diagram(load_scenario(scenario_path(name), [f"duration={t + 0.1}", *overrides]))
    sim = Simulator(st.diagram)
    sim.Initialize()
    sim.AdvanceTo(t)
    bal = st.balancer
    ctx = bal.GetMyContextFromRoot(sim.get_context())
    x = bal.GetInputPort("estimated_state").Eval(ctx).copy()
    ref = bal.GetInputPort("reference").Eval(ctx).copy()
    w = np.clip(bal.GetInputPort("task_assignment").Eval(ctx).reshape(-1, 6), 0.0, 1.0)
    return st, bal.algorithm, x, ref, w


def _failed(nx):
    from toro_balance.solvers import QpSolution

    return QpSolution(np.full(nx, np.nan), False, 0, 0.0, "failed (test)")


def _compare_ticks(alg, x, ref, w, F_warm=None, lost=None):
    alg.qp_recorder = []
    a = alg.tick_numpy(x, ref, w, F_warm, F_warm, lost)
    b = alg.tick(x, ref, w, F_warm, F_warm, lost)
    qp_a, qp_b = alg.qp_recorder
    alg.qp_recorder = None
    for f in ("H", "g", "A", "lb", "ub", "x_shift", "pinned"):
        _close(getattr(qp_a, f), getattr(qp_b, f))
    _close(a.W_c, b.W_c)
    for f in ("u", "F_world", "F_local"):
        assert np.max(np.abs(getattr(a, f) - getattr(b, f))) < 1e-3, f
    assert a.qp_ok and b.qp_ok
    assert a.saturated == b.saturated
    assert b.delta_c == pytest.approx(a.delta_c, rel=1e-6, abs=1e-6)
    assert b.delta_int == pytest.approx(a.delta_int, rel=1e-6, abs=1e-6)
    for f in ("p_WC", "p_WE", "R_WE"):  # the kernel's from its joint tree and M, numpy's
        _close(getattr(a, f), getattr(b, f))  # from Drake's queries
    return a, b


@needs_kernel
def test_tick_equals_numpy_standing_blending_and_moving(rng):
    st, alg, x, ref, w = _balancer_inputs("stand")
    assert alg.kernel == "native"
    _compare_ticks(alg, x, ref, w)
    # Partial assignments (log-linear weight blends, relaxed contact rows).
    _compare_ticks(alg, x, ref, rng.uniform(0.0, 1.0, w.shape))
    # A contact declared lost, half-way blended to interaction, then wholly: its (28)
    # weight moves towards free_weight, then its wrench is pinned (QpData.pinned).
    lost = np.array([True, False, False, False])
    half = w.copy()
    half[0] = 0.5
    _compare_ticks(alg, x, ref, half, lost=lost)
    gone = w.copy()
    gone[0] = 0.0
    dropped = ref.copy()  # the balancer drops a lost contact's F^d
    alg.layout.unpack(dropped)["F_d"][0] = 0.0
    a, _ = _compare_ticks(alg, x, dropped, gone, lost=lost)
    # Pinned at the impedance (20), ~0 at the reference pose: not the 375 N it carried.
    assert np.abs(a.F_world[0:6]).max() < 1.0
    # A moving reference: the feed-forward of (25)/(35) enters W_c, (33) and (35).
    moving = ref.copy()
    moving[3:9] = rng.normal(size=6) * 0.1
    moving[13:19] = rng.normal(size=6) * 0.1
    moving[19 + 7 : 19 + 19] = rng.normal(size=12) * 0.1
    a, _ = _compare_ticks(alg, x, moving, w)
    assert np.abs(a.W_c - alg.tick_numpy(x, ref, w, None, None).W_c).max() > 1.0
    # A rotated hip and end-effector reference (spring torques (46) away from zero).
    turned = ref.copy()
    turned[9:13] = matrix_to_quat(axis_angle_to_matrix(np.array([0.2, -0.1, 0.3])))
    turned[19 + 3 : 19 + 7] = matrix_to_quat(axis_angle_to_matrix(np.array([0.0, 0.3, 0.1])))
    _compare_ticks(alg, x, turned, w)


@needs_kernel
def test_tick_equals_numpy_with_saturated_torques_and_box_lift():
    # Torque limits at 15 %: rows of (33) bind (a torque sits on its limit).
    _, alg, x, ref, w = _balancer_inputs(
        "stand", "controller.balancer.torque_limit_scale=0.15", "estimator.enabled=false"
    )
    a, b = _compare_ticks(alg, x, ref, w)
    limit = alg.model.u_limit * 0.15
    assert np.any(np.isclose(np.abs(a.u), limit, rtol=1e-6) & np.isfinite(limit))
    # Clamping (counted) happens when the QP falls back: a wrench outside the rows. The
    # compiled solve fails at once (no iteration allowed: rows bind), and so does its
    # DAQP fallback (patched), as do the solves of the numpy path.
    F_bad = np.full(6 * alg.model.num_ee, 300.0)
    alg.solver.native_qp(*(alg._ws.b[k] for k in ("H", "g_s", "A", "lo", "hi"))).max_iter = 0
    alg.solver.native_result = lambda status, *args: _failed(args[3][0].shape[0])
    alg.solver.solve_arrays = lambda *args: _failed(args[0].shape[0])
    alg.solver.solve = lambda qp, x0=None: _failed(qp.H.shape[0])
    a = alg.tick_numpy(x, ref, w, F_bad, F_bad)
    b = alg.tick(x, ref, w, F_bad, F_bad)
    assert a.saturated > 0 and a.saturated == b.saturated and not b.qp_ok
    np.testing.assert_allclose(b.u, a.u, atol=1e-9)
    np.testing.assert_allclose(b.F_world, F_bad)
    # The box lift: hands balancing with nonzero F^d.
    _, alg, x, ref, w = _balancer_inputs("box_lift", t=1.5)
    _compare_ticks(alg, x, ref, w)


@needs_kernel
def test_tick_equals_numpy_on_the_synthetic_robot():
    from toro_balance.synthetic import build_legged_diagram

    for legs in (2, 6):
        diagram, plant, ports = build_legged_diagram(legs)
        sim = Simulator(diagram)
        sim.Initialize()
        sim.AdvanceTo(0.05)
        bal = ports.balancer
        ctx = bal.GetMyContextFromRoot(sim.get_context())
        x = bal.GetInputPort("estimated_state").Eval(ctx)
        ref = bal.GetInputPort("reference").Eval(ctx)
        w = bal.GetInputPort("task_assignment").Eval(ctx).reshape(-1, 6)
        assert bal.algorithm.kernel == "native"
        _compare_ticks(bal.algorithm, x, ref, w)


@needs_kernel
def test_estimation_equals_numpy(rng):
    k = 4
    R_BI = axis_angle_to_matrix(rng.normal(size=3) * 0.2)
    for alpha_imu in (0.0, 0.4, 1.0):
        ews = kernel.EstimatorWorkspace(k, alpha_imu, R_BI)
        R_WB = axis_angle_to_matrix(rng.normal(size=3) * 0.3)
        ews.R_BE[:] = [axis_angle_to_matrix(rng.normal(size=3)) for _ in range(k)]
        ews.p_BE[:] = rng.normal(size=(k, 3))
        ews.w_BE[:] = rng.normal(size=(k, 3))
        ews.v_BE[:] = rng.normal(size=(k, 3))
        # Captured poses consistent with R_WB up to a few degrees of kinematic error.
        ews.R_WE[:] = [axis_angle_to_matrix(rng.normal(size=3) * 0.03) @ R_WB @ R for R in ews.R_BE]
        ews.p_WE[:] = rng.normal(size=(k, 3))
        ews.alpha[:] = [1.0, 0.0, 0.5, 2.0]
        R_WI = axis_angle_to_matrix(rng.normal(size=3) * 0.05) @ R_WB @ R_BI
        ews.imu[0:4] = matrix_to_quat(R_WI)
        ews.imu[4:7] = rng.normal(size=3)
        assert ews.estimate()
        ref = estimate_base(
            ews.alpha,
            alpha_imu,
            list(ews.R_WE),
            list(ews.p_WE),
            list(ews.R_BE),
            list(ews.p_BE),
            list(ews.w_BE),
            list(ews.v_BE),
            quat_to_matrix(ews.imu[0:4]) @ R_BI.T,
            quat_to_matrix(ews.imu[0:4]) @ ews.imu[4:7],
        )
        o = ews.out
        np.testing.assert_allclose(o[13:22].reshape(3, 3), ref.R_WB, atol=1e-12)
        np.testing.assert_allclose(o[0:4], matrix_to_quat(ref.R_WB), atol=1e-12)
        np.testing.assert_allclose(o[4:7], ref.p_WB, atol=1e-12)
        np.testing.assert_allclose(o[7:10], ref.w_WB, atol=1e-12)
        np.testing.assert_allclose(o[10:13], ref.v_WB, atol=1e-12)
    # No weight: the kernel declines (the estimator's numpy path then uses the IMU).
    ews.alpha[:] = 0.0
    assert not ews.estimate()


@needs_kernel
def test_estimator_system_native_equals_numpy():
    st = build_diagram(load_scenario(scenario_path("tracking"), ["duration=0.5"]))
    sim = Simulator(st.diagram)
    sim.Initialize()
    sim.AdvanceTo(0.4)
    est = st.estimator
    assert est.kernel == "native"
    ctx = est.GetMyContextFromRoot(sim.get_context())
    a = BasicVector(est.GetOutputPort("estimated_state").size())
    b = BasicVector(a.size())
    est._calc(ctx, a)
    est._calc_native(ctx, b)
    np.testing.assert_allclose(b.get_value(), a.get_value(), atol=1e-12)
    # No contact to lean on (every weight 0): the kernel program stops at the estimate
    # and the numpy path answers (the IMU's orientation), never a half-written state.
    est.GetInputPort("contact_weights").FixValue(ctx, np.zeros(4))
    est._calc(ctx, a)
    est._calc_native(ctx, b)
    assert np.all(np.isfinite(b.get_value()))
    np.testing.assert_array_equal(b.get_value(), a.get_value())


@needs_kernel
def test_closed_loop_native_equals_numpy():
    from toro_balance.analysis import simulate, summarize

    out = {}
    for k in ("native", "numpy"):
        sc = load_scenario(
            scenario_path("tracking"),
            ["duration=1.0", f"controller.balancer.kernel={k}", f"estimator.kernel={k}"],
        )
        station = build_diagram(sc)
        assert station.balancer.algorithm.kernel == k and station.estimator.kernel == k
        out[k] = summarize(simulate(station, sc.duration))
    a, b = out["native"], out["numpy"]
    assert a["com_error_max_m"] == pytest.approx(b["com_error_max_m"], rel=1e-6)
    assert a["hip_error_max_deg"] == pytest.approx(b["hip_error_max_deg"], rel=1e-6)
    for ee in ("r_foot", "l_foot"):
        assert a["contacts"][ee]["fz_final"] == pytest.approx(
            b["contacts"][ee]["fz_final"], rel=1e-6
        )


def test_numpy_fallback_and_explicit_choice(monkeypatch):
    # Without the library: "auto" runs numpy, "native" is a clear configuration error.
    monkeypatch.setattr(kernel, "_LIB", None)
    monkeypatch.setattr(kernel, "_STATUS", "numpy: not built (test)")
    sc = load_scenario(scenario_path("stand"), ["duration=0.1"])
    st = build_diagram(sc)
    assert st.balancer.algorithm.kernel == "numpy" and st.estimator.kernel == "numpy"
    bad = load_scenario(scenario_path("stand"), ["controller.balancer.kernel=native"])
    with pytest.raises(ConfigError, match="kernel.*not built"):
        build_diagram(bad)
    bad = load_scenario(scenario_path("stand"), ["estimator.kernel=native"])
    with pytest.raises(ConfigError, match="kernel.*not built"):
        build_diagram(bad)
    with pytest.raises(ConfigError, match="kernel"):
        load_scenario(scenario_path("stand"), ["controller.balancer.kernel=fortran"])


@needs_kernel
def test_a_library_from_another_source_is_refused(monkeypatch):
    monkeypatch.setattr(kernel, "_LIB", None)
    monkeypatch.setattr(kernel, "_STATUS", "")
    monkeypatch.setattr(kernel, "source_hash", lambda: "0" * 16)
    assert not kernel.available()
    assert "another tick.c" in kernel.status()


def test_damped_pinv_forms_agree_with_core(rng):
    from toro_balance.core.torque import damped_pinv

    for m, n in ((6, 9), (9, 6)):  # wide and tall
        J = rng.normal(size=(m, n))
        y, g = rng.normal(size=m), rng.normal(size=n)
        ref = damped_pinv(J, 0.1)
        for native in (True, False):
            P = kernel.DampedPinv(m, n, native=native)
            P.J[:] = J
            P.factor(0.1)
            np.testing.assert_allclose(P.apply(y), ref @ y, atol=1e-10)
            np.testing.assert_allclose(P.apply_t(g), ref.T @ g, atol=1e-10)
    # rho = 0 at a rank-deficient J: the SVD pseudo-inverse, in both paths.
    J = rng.normal(size=(3, 6))
    J = np.vstack((J, J[0:1]))  # (4, 6), rank 3
    for native in (True, False):
        P = kernel.DampedPinv(4, 6, native=native)
        P.J[:] = J
        P.factor(0.0)
        y = rng.normal(size=4)
        np.testing.assert_allclose(P.apply(y), np.linalg.pinv(J) @ y, atol=1e-9)


@needs_kernel
def test_tree_kinematics_equals_drake(rng):
    """The compiled joint-tree kinematics against Drake's, to 1e-12: the estimator's
    relative poses and velocities (base at the identity and at rest) of TORO's four
    end-effector frames at 20 random joint states, and the balancer's world poses and
    Jacobians, and the CoM read off the mass matrix, at 10 random states with a random
    base pose; the mass matrix itself (composite-rigid-body algorithm), also with the
    model error applied, and the bias terms (Newton-Euler). A prismatic joint on a path
    is refused (Drake's queries then stay)."""
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import PrismaticJoint, SpatialInertia

    from toro_balance.diagram import TORO_END_EFFECTORS, add_toro
    from toro_balance.robot import RobotModel

    plant = MultibodyPlant(0.0)
    add_toro(plant)
    plant.Finalize()
    m = RobotModel(plant, list(TORO_END_EFFECTORS.values()), "pelvis")
    tree = m.tree_kinematics()
    ctx = plant.CreateDefaultContext()
    for _ in range(20):
        x = np.zeros(plant.num_positions() + plant.num_velocities())
        x[0] = 1.0
        tree.q[:] = rng.uniform(-1.5, 1.5, m.n)
        tree.qd[:] = rng.normal(0.0, 2.0, m.n)
        x[m.joint_q], x[m.nq + m.joint_v] = tree.q, tree.qd
        plant.SetPositionsAndVelocities(ctx, x)
        tree.compute()
        for i, f in enumerate(m.frames):
            X, V = f.CalcPoseInWorld(ctx), f.CalcSpatialVelocityInWorld(ctx)
            np.testing.assert_allclose(tree.R_BE[i], X.rotation().matrix(), atol=1e-12)
            np.testing.assert_allclose(tree.p_BE[i], X.translation(), atol=1e-12)
            np.testing.assert_allclose(tree.w_BE[i], V.rotational(), atol=1e-12)
            np.testing.assert_allclose(tree.v_BE[i], V.translational(), atol=1e-12)

    # In world, for a random base pose: the poses and Drake's spatial-velocity Jacobians.
    from pydrake.multibody.tree import JacobianWrtVariable

    k, nv = len(m.frames), plant.num_velocities()
    R_WE, p_WE, J = np.zeros((k, 3, 3)), np.zeros((k, 3)), np.zeros((6 * k, nv))
    M, p_WC = np.zeros((nv, nv)), np.zeros(3)
    vs = m.base.floating_velocities_start_in_v()
    tree.use_world_buffers(R_WE, p_WE, J, vs)
    tree.use_com_buffers(M, p_WC, vs)
    W = plant.world_frame()
    for _ in range(10):
        x = np.zeros(plant.num_positions() + nv)
        quat = rng.normal(size=4)
        x[0:4], x[4:7] = quat / np.linalg.norm(quat), rng.normal(size=3)
        tree.q[:] = x[m.joint_q] = rng.uniform(-1.5, 1.5, m.n)
        plant.SetPositions(ctx, x[: m.nq])
        tree.compute()
        tree.base[:] = np.concatenate((1.3 * x[0:4], x[4:7]))  # (quaternion unnormalized)
        tree.world()
        np.testing.assert_allclose(tree.R_WB, quat_to_matrix(x[0:4]), atol=1e-15)
        M[:] = plant.CalcMassMatrix(ctx)
        tree.com()
        np.testing.assert_allclose(p_WC, plant.CalcCenterOfMassPositionInWorld(ctx), atol=1e-12)
        for i, f in enumerate(m.frames):
            X = f.CalcPoseInWorld(ctx)
            np.testing.assert_allclose(R_WE[i], X.rotation().matrix(), atol=1e-12)
            np.testing.assert_allclose(p_WE[i], X.translation(), atol=1e-12)
            J_drake = plant.CalcJacobianSpatialVelocity(
                ctx, JacobianWrtVariable.kV, f, np.zeros(3), W, W
            )
            np.testing.assert_allclose(J[6 * i : 6 * i + 6], J_drake, atol=1e-12)

    # The mass matrix by the composite-rigid-body algorithm, also after the model error
    # (scaled inertias, a shifted base COM) is applied in the model's context.
    from toro_balance.balancing import apply_model_error

    b = m.query_buffers()
    assert m.attach_tree_kinematics(b) and m._tree.has_mass_matrix
    for scale, offset in ((1.0, np.zeros(3)), (1.2, np.array([0.02, -0.01, 0.03]))):
        if scale != 1.0:
            apply_model_error(m, scale, offset)
        for _ in range(5):
            x = np.zeros(plant.num_positions() + nv)
            quat = rng.normal(size=4)
            x[0:4], x[4:7] = quat / np.linalg.norm(quat), rng.normal(size=3)
            x[m.joint_q] = rng.uniform(-1.5, 1.5, m.n)
            m.query_into(x, b)
            m.set_state(x)
            M_drake = plant.CalcMassMatrix(m.ctx)
            np.testing.assert_allclose(b["M_D"], M_drake, atol=1e-12 * np.abs(M_drake).max())
            np.testing.assert_allclose(
                b["p_WC"], plant.CalcCenterOfMassPositionInWorld(m.ctx), atol=1e-12
            )

    # The velocity-product terms by Newton-Euler on the tree: Drake's bias term C(q, v) v
    # and the frames' bias spatial accelerations Jdot v, at random states and velocities
    # (the model error still applied: the tree reads the context's inertias).
    tree = m._tree
    for _ in range(5):
        x = np.zeros(plant.num_positions() + nv)
        quat = rng.normal(size=4)
        x[0:4], x[4:7] = quat / np.linalg.norm(quat), rng.normal(size=3)
        x[m.joint_q] = rng.uniform(-1.5, 1.5, m.n)
        x[m.nq :] = rng.normal(0.0, 2.0, nv)
        m.query_into(x, b)
        m.set_state(x)
        tree.bias_v[:] = x[m.nq :]
        tree.bias(frames=True)
        b_drake = plant.CalcBiasTerm(m.ctx)
        np.testing.assert_allclose(tree.bias_b, b_drake, atol=1e-12 * np.abs(b_drake).max())
        for i, f in enumerate(m.frames):
            A = plant.CalcBiasSpatialAcceleration(
                m.ctx, JacobianWrtVariable.kV, f, np.zeros(3), W, W
            ).get_coeffs()
            np.testing.assert_allclose(tree.bias_A[i], A, atol=1e-12 * np.abs(A).max())

    slider = MultibodyPlant(0.0)
    inertia = SpatialInertia.SolidBoxWithMass(1.0, 0.1, 0.1, 0.1)
    base = slider.AddRigidBody("base", inertia)
    tip = slider.AddRigidBody("tip", inertia)
    slider.AddJoint(PrismaticJoint("slide", base.body_frame(), tip.body_frame(), [1.0, 0.0, 0.0]))
    slider.Finalize()
    with pytest.raises(ValueError, match="prismatic"):
        kernel.TreeKinematics(slider, base, [tip.body_frame()], {7: 0}, {6: 0})


def _random_qp(rng, n, m, cond):
    """SPD H with eigenvalues spread over ``cond``, rows with two, one or no finite
    sides, around a point x_f that satisfies them all (so the QP is feasible)."""
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    H = Q @ np.diag(np.logspace(0, np.log10(cond), n)) @ Q.T
    H = 0.5 * (H + H.T)
    g = rng.normal(size=n) * 10.0 * np.sqrt(cond)
    A = rng.normal(size=(m, n))
    x_f = rng.normal(size=n)
    ax = A @ x_f
    lo, hi = ax - rng.uniform(0.0, 1.0, m), ax + rng.uniform(0.0, 1.0, m)
    lo[rng.random(m) < 0.3] = -1e30
    hi[rng.random(m) < 0.3] = 1e30
    lo[0], hi[0] = ax[0], ax[0]  # an equality row
    A[1], lo[1], hi[1] = 2.0 * A[2], 2.0 * lo[2], 2.0 * hi[2]  # a dependent row
    return H, g, A, lo, hi


@needs_kernel
def test_dense_qp_solves_random_qps_like_daqp(rng):
    """The compiled dual active-set solver (Goldfarb-Idnani) on random feasible QPs with
    Hessians conditioned up to 1e9 (the wrench QP spans 1e-3 to 1e6), an equality row
    and a linearly dependent row: optimal, feasible to 1e-9 (relative), and the same
    minimizer as DAQP to 1e-6 relative."""
    import daqp

    worst = 0.0
    for trial in range(60):
        n, m = int(rng.integers(3, 25)), int(rng.integers(3, 60))
        H, g, A, lo, hi = _random_qp(rng, n, m, 10.0 ** rng.uniform(0, 9))
        x, status, _ = kernel.DenseQp(n, m).solve(H, g, A, lo, hi)
        assert status == 0, trial
        ax = A @ x
        assert np.all(ax >= lo - 1e-9 * (1 + np.abs(lo))), trial
        assert np.all(ax <= hi + 1e-9 * (1 + np.abs(hi))), trial
        y, _, exitflag, _ = daqp.solve(H, g, A, hi, lo, np.zeros(m, dtype=np.int32))
        assert exitflag >= 1, trial
        worst = max(worst, np.abs(x - np.asarray(y)).max() / (1.0 + np.abs(y).max()))
    assert worst < 1e-6


@needs_kernel
def test_dense_qp_reports_infeasible_and_indefinite_problems(rng):
    """Contradicting rows give status 1 (infeasible), an indefinite H status 3; the
    'native' back end then hands the QP to DAQP, which reports the failure too."""
    from toro_balance.solvers import WrenchQpSolver

    n = 4
    H, g = np.eye(n), np.zeros(n)
    A = np.vstack((np.eye(n)[0], -np.eye(n)[0]))
    lo, hi = np.array([1.0, 1.0]), np.array([1e30, 1e30])  # x0 >= 1 and -x0 >= 1
    _, status, _ = kernel.DenseQp(n, 2).solve(H, g, A, lo, hi)
    assert status == 1
    _, status, _ = kernel.DenseQp(n, 2).solve(-H, g, A, -lo, hi)
    assert status == 3
    sol = WrenchQpSolver("native", n, 2).solve_arrays(
        H, g, A, lo, hi, np.zeros(n), None, lambda: None
    )
    assert not sol.success and sol.status.startswith("native: infeasible")


@needs_kernel
def test_program_steps_do_what_numpy_does_and_stop_on_failure(rng):
    a, b = rng.normal(size=5), rng.normal(size=5)
    idx = np.array([4, 0, 2])
    gathered, scattered, product, summed, copied = (np.zeros(3), np.zeros(5), *np.zeros((3, 5)))
    prog = kernel.Program(
        [
            kernel.copy_step(a, copied),
            kernel.gather_step(idx, a, gathered),
            kernel.scatter_step(idx, b[0:3], scattered),
            kernel.mul_step(a, b, product),
            kernel.add_finite_step(a, b, summed),
        ]
    )
    assert prog.run() == 5 and not prog.status.any() and (prog.seconds >= 0).all()
    np.testing.assert_array_equal(copied, a)
    np.testing.assert_array_equal(gathered, a[idx])
    expected = np.zeros(5)
    expected[idx] = b[0:3]
    np.testing.assert_array_equal(scattered, expected)
    np.testing.assert_array_equal(product, a * b)
    np.testing.assert_array_equal(summed, a + b)
    # A non-finite sum stops the program: the step after it does not run.
    b[3] = np.nan
    after = np.zeros(5)
    prog = kernel.Program([kernel.add_finite_step(a, b, summed), kernel.copy_step(a, after)])
    assert prog.run() == 0 and prog.status[0] == 1 and not after.any()
    # ... also when it is the last step (then the run is not complete either).
    prog = kernel.Program([kernel.copy_step(a, after), kernel.finite_step(b)])
    assert prog.run() == 1 and prog.status[1] == 1 and prog.size == 2
    # Pointers are checked when the program is built, never at run time.
    with pytest.raises(ValueError, match="indices"):
        kernel.gather_step(np.array([5]), a, np.zeros(1))
    with pytest.raises(ValueError, match="indices"):
        kernel.scatter_step(np.array([0, 1]), a[0:1], np.zeros(5))
    with pytest.raises(ValueError, match="contiguous float64"):
        kernel.copy_step(a[::2], np.zeros(3))
    with pytest.raises(ValueError, match="contiguous float64"):
        kernel.mul_step(a, b[0:4], np.zeros(5))


@needs_kernel
def test_baseline_build_gives_the_same_bits_as_the_installed_one(tmp_path, monkeypatch):
    # Where the compiler supports it, the hot entry points are cloned for AVX2 and the
    # loader picks one by the CPU (tick.c, TB_HOT). Without FMA and without
    # reassociation both clones compute the same floats: a closed loop with the
    # baseline build alone (-DTB_NO_CLONES, what a CPU without AVX2 runs) logs exactly
    # what the installed library logs, the measured times aside.
    from toro_balance._native.build import compile_kernel
    from toro_balance.signals import DIAG

    path, message = compile_kernel(tmp_path, ("-DTB_NO_CLONES",))
    assert path is not None, message
    runs = []
    for lib in (None, kernel._Library(path)):
        if lib is not None:
            monkeypatch.setattr(kernel, "_LIB", lib)
            assert kernel._load() is lib
        sc = load_scenario(scenario_path("tracking"), ["duration=0.3"])
        station = build_diagram(sc)
        assert station.balancer.algorithm.kernel == "native"
        sim = Simulator(station.diagram)
        sim.AdvanceTo(sc.duration)
        root = sim.get_context()
        runs.append({k: v.FindLog(root).data().copy() for k, v in station.loggers.items()})
    a, b = runs
    assert a.keys() == b.keys() and "state" in a and "diagnostics" in a
    timed = [i for i, name in enumerate(DIAG.NAMES) if name.endswith("time_s")]
    for name in a:
        x, y = a[name], b[name]
        if name == "diagnostics":
            x, y = np.delete(x, timed, axis=0), np.delete(y, timed, axis=0)
        assert x.shape == y.shape and x.shape[1] > 50, name  # 0.3 s at 5 ms
        assert np.array_equal(x, y, equal_nan=True), name


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler")
def test_a_toolchain_without_multiversioning_gets_the_baseline_build(tmp_path, monkeypatch):
    # A compiler that rejects the AVX2 clones (no ifunc: musl, say) still gets a
    # kernel, built without them; one that fails on everything reports why.
    from toro_balance._native.build import compile_kernel

    real = find_compiler()
    picky = tmp_path / "picky-cc"
    picky.write_text(
        "#!/bin/sh\n"
        'case "$*" in *-DTB_NO_CLONES*) exec ' + str(real) + ' "$@";; esac\n'
        'echo "target_clones: ifunc is not supported" >&2; exit 1\n'
    )
    picky.chmod(0o755)
    monkeypatch.setenv("CC", str(picky))
    path, message = compile_kernel(tmp_path)
    assert path is not None and path.exists(), message
    assert "-DTB_NO_CLONES" in message
    broken = tmp_path / "broken-cc"
    broken.write_text('#!/bin/sh\necho "no such thing" >&2; exit 1\n')
    broken.chmod(0o755)
    monkeypatch.setenv("CC", str(broken))
    path, message = compile_kernel(tmp_path / "out")
    assert path is None and "no such thing" in message
