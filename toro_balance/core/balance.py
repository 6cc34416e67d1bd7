"""One tick of the balancer's arithmetic (sections 3 and 4.1), composed of the
equations' functions in the other ``core`` modules. Numpy only, compiled with numba.

The inputs are Drake's multibody quantities at the estimated state (mass matrix, frame
Jacobians and poses, in Drake's orderings; ``shared/notes/drake-mapping.md``), the
reference vector (``signals.ReferenceLayout``) and the blended task assignment:

1. :func:`com_coordinates`: the CoM coordinates (10)-(12): J_com, x_c, xdot_c, the end
   effectors' twists, J and M22, the rotated grasp matrix G~ (7);
2. :func:`balance_qp`: with those, the CoM/hip impedance (19) and the end-effector
   impedances (20), the desired CoM wrench W_c of (25), the null-space torque (37)-(39)
   and the QP (26)-(33);
3. :func:`balance_torques`: the torque mapping (35) + (37), clamped to the limits, the
   residuals of (28)/(29) and the wrenches in the local contact frames.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ._jit import jit
from .contact import ROWS_PER_CONTACT
from .impedance import impedance_wrenches
from .rotation import quat_to_matrix, quats_to_matrices
from .spatial import mat_mat, mat_t_vec, rotated_grasp_matrix
from .torque import null_space_pd, null_space_torque, torque_mapping
from .wrench_qp import (
    assemble_qp_into,
    decouple_into,
    pinned_values,
    residuals,
    shift_point,
    shifted_qp_into,
)

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.intp]

# The reference vector's layout (signals.ReferenceLayout; a test checks they agree).
REF_EE0 = 19
REF_EE_SIZE = 25


@jit
def all_finite(a: FloatArray, b: FloatArray) -> bool:
    """No NaN or inf in ``a`` and ``b``."""
    for v in a:
        if not np.isfinite(v):
            return False
    for v in b:
        if not np.isfinite(v):
            return False
    return True


@jit
def any_nonzero(a: FloatArray, rows: IndexArray) -> bool:
    """Whether any of ``a[rows]`` is not zero."""
    for r in rows:
        if a[r] != 0.0:
            return True
    return False


@jit
def _rotate_rows(out: FloatArray, src: FloatArray, R: FloatArray, r0: int) -> None:
    """out[r0:r0+3, :] = R @ src[r0:r0+3, :]."""
    for j in range(src.shape[1]):
        x, y, z = src[r0, j], src[r0 + 1, j], src[r0 + 2, j]
        for a in range(3):
            out[r0 + a, j] = R[a, 0] * x + R[a, 1] * y + R[a, 2] * z


@jit
def _rotate_columns(out: FloatArray, R: FloatArray, c0: int) -> None:
    """out[:, c0:c0+3] = out[:, c0:c0+3] @ R^T, in place."""
    for i in range(out.shape[0]):
        x, y, z = out[i, c0], out[i, c0 + 1], out[i, c0 + 2]
        for a in range(3):
            out[i, c0 + a] = x * R[a, 0] + y * R[a, 1] + z * R[a, 2]


@jit
def base_to_world(
    M_B: FloatArray, J_B: FloatArray, X_BE: FloatArray, q_base: FloatArray, vs: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Drake's mass matrix, frame Jacobians and frame poses at the base pose ``q_base``
    from the same quantities computed with the base at the identity pose (one kinematics
    pass of the joint positions, shared by the estimator and the balancer).

    With the floating base's velocities (w_WB, v_WB) expressed in world at ``vs`` and
    R = R_WB, the base-frame velocities are T^T v with T = blockdiag(R, R, I) over v's
    blocks. The kinetic energy does not depend on the base pose in those coordinates, so
    M_D = T M_B T^T; a frame's spatial velocity in world is blockdiag(R, R) times the one
    in the base frame, so J_D = blockdiag(R, R) J_B T^T per frame; X_WE = X_WB X_BE.

    Args:
        M_B: (nv, nv) the mass matrix with the base at the identity pose.
        J_B: (6 Psi, nv) the contact frames' spatial velocity Jacobians there (rows (w,
            v) per frame, about the frame origin).
        X_BE: (Psi, 3, 4) the frames' poses there (the poses relative to the base).
        q_base: (7,) the base's quaternion (w, x, y, z; normalized here) and position.
        vs: the base's first velocity index.

    Returns:
        (M_D, J_D, p_WB (3,), R_WB (3, 3), p_WE (Psi, 3), R_WE (Psi, 3, 3)).
    """
    k = X_BE.shape[0]
    M = np.empty_like(M_B)
    J = np.empty_like(J_B)
    p, R = np.empty(3), np.empty((3, 3))
    p_WE, R_WE = np.empty((k, 3)), np.empty((k, 3, 3))
    base_to_world_into(M_B, J_B, X_BE, q_base, vs, M, J, p, R, p_WE, R_WE)
    return M, J, p, R, p_WE, R_WE


@jit
def base_to_world_into(
    M_B: FloatArray,
    J_B: FloatArray,
    X_BE: FloatArray,
    q_base: FloatArray,
    vs: int,
    M: FloatArray,
    J: FloatArray,
    p: FloatArray,
    R: FloatArray,
    p_WE: FloatArray,
    R_WE: FloatArray,
) -> None:
    """:func:`base_to_world` written into M, J, p (p_WB), R (R_WB), p_WE, R_WE."""
    R[:] = quat_to_matrix(q_base[0:4])
    p[:] = q_base[4:7]
    k = X_BE.shape[0]
    M[:] = M_B
    J[:] = J_B
    _rotate_rows(M, M_B, R, vs)  # T M_B
    _rotate_rows(M, M_B, R, vs + 3)
    _rotate_columns(M, R, vs)  # (T M_B) T^T
    _rotate_columns(M, R, vs + 3)
    for r in range(2 * k):  # blockdiag(R, R) J_B, then T^T
        _rotate_rows(J, J_B, R, 3 * r)
    _rotate_columns(J, R, vs)
    _rotate_columns(J, R, vs + 3)
    for i in range(k):
        for a in range(3):
            p_WE[i, a] = p[a]
            for c in range(3):
                p_WE[i, a] += R[a, c] * X_BE[i, c, 3]
                R_WE[i, a, c] = (
                    R[a, 0] * X_BE[i, 0, c] + R[a, 1] * X_BE[i, 1, c] + R[a, 2] * X_BE[i, 2, c]
                )


@jit
def com_from_mass_matrix(M_D: FloatArray, p_WB: FloatArray, vs: int) -> FloatArray:
    """The CoM of the bodies moving with the base, from Drake's mass matrix ``M_D`` and
    the base position: with v's base block (w_WB, v_WB) at ``vs`` in world, M's
    (v_WB, w_WB) block is -m [p_WC - p_WB]x and its (v_WB, v_WB) block m I."""
    S = M_D[vs + 3 : vs + 6, vs : vs + 3]
    m = (M_D[vs + 3, vs + 3] + M_D[vs + 4, vs + 4] + M_D[vs + 5, vs + 5]) / 3.0
    r = np.empty(3)
    r[0] = 0.5 * (S[1, 2] - S[2, 1]) / m
    r[1] = 0.5 * (S[2, 0] - S[0, 2]) / m
    r[2] = 0.5 * (S[0, 1] - S[1, 0]) / m
    return p_WB + r


@jit
def com_coordinates(
    M_D: FloatArray,
    J_D: FloatArray,
    v: FloatArray,
    p_WB: FloatArray,
    p_WE: FloatArray,
    mass: float,
    vs: int,
    joint_v: IndexArray,
) -> tuple[
    FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray
]:
    """The paper's quantities in CoM coordinates from Drake's, at one state.

    Args:
        M_D: (nv, nv) mass matrix, Drake's velocity order.
        J_D: (6 Psi, nv) the contact frames' spatial velocity Jacobians (rows (w, v) per
            frame, in world).
        v: (nv,) generalized velocities (base block (w_WB, v_WB) at ``vs``, in world).
        p_WB, p_WE: (3,), (Psi, 3) the base's and the contact frames' positions.
        mass: the robot's mass [kg].
        joint_v: (n,) the joints' indices in v, in the paper's joint order.

    Returns:
        (J_com (3, nv), p_WC, v_WC, V_WE (Psi, 6) twists (xdot, w), J (6 Psi, n) of (12),
        M22 (n, n) of (11), G (6, 6 Psi) of (7), J_bc (3, n)).

    The CoM Jacobian is read off the mass matrix: the momentum conjugate to the base's
    world-frame translational velocity is the total linear momentum, so
    M_D[v_WB rows] = m J_com (a test checks it against Drake's CoM Jacobian).
    J (12) is S Jbar P^T Tbar^-1 and M22 (11) the joint block of Tbar^-T Mbar Tbar^-1,
    with Tbar^-1's joint columns T_q = [-J_bc; 0; I] in the paper's order
    nu = (v_WB, w_WB, qdot): J = J_q - J_v J_bc per frame, and
    M22 = M_qq - J_bc^T M_vq - M_qv J_bc + J_bc^T M_vv J_bc.
    """
    k = p_WE.shape[0]
    J_com = M_D[vs + 3 : vs + 6] / mass
    p_WC = com_from_mass_matrix(M_D, p_WB, vs)
    v_WC = J_com @ v
    J_bc = np.ascontiguousarray(J_com[:, joint_v])
    # Per frame, the paper's rows (v, w) are Drake's rows (3:6, 0:3).
    V_D = J_D @ v
    V_WE = np.empty((k, 6))
    J = np.empty((6 * k, joint_v.size))
    for i in range(k):
        for h, src in ((0, 3), (1, 0)):
            V_WE[i, 3 * h : 3 * h + 3] = V_D[6 * i + src : 6 * i + src + 3]
            rows = J_D[6 * i + src : 6 * i + src + 3]
            J[6 * i + 3 * h : 6 * i + 3 * h + 3] = rows[:, joint_v] - mat_mat(
                rows[:, vs + 3 : vs + 6], J_bc
            )
    # M22 = T_q^T Mbar T_q with the blocks of Mbar (v: base translation, q: joints).
    M_v = M_D[vs + 3 : vs + 6]
    M_vq = np.ascontiguousarray(M_v[:, joint_v])
    M_vv = np.ascontiguousarray(M_v[:, vs + 3 : vs + 6])
    M_qq = np.ascontiguousarray(M_D[joint_v][:, joint_v])
    JtM = J_bc.T @ M_vq
    M22 = M_qq - JtM - JtM.T + J_bc.T @ mat_mat(M_vv, J_bc)
    G = rotated_grasp_matrix(p_WC, p_WE)
    return J_com, p_WC, v_WC, V_WE, J, M22, G, J_bc


# The QP's arrays of one tick or stage, written by :func:`stage_qp`: H, g, A, lb, ub (the
# pinned wrenches decoupled, ``wrench_qp.decouple``), x_shift, pinned, and the shifted
# form g_s, lo, hi (``wrench_qp.shifted_qp``).
QpArrays = tuple[
    FloatArray, FloatArray, FloatArray, FloatArray, FloatArray,
    FloatArray, FloatArray, FloatArray, FloatArray, FloatArray,
]  # fmt: skip


def qp_arrays(num_ee: int, num_torque_rows: int) -> QpArrays:
    """Allocate the :data:`QpArrays` of a QP with ``num_ee`` end effectors and
    ``num_torque_rows`` rows of (33)."""
    nz = 6 * num_ee + 6
    rows = ROWS_PER_CONTACT * num_ee + num_torque_rows + 6
    return (
        np.zeros((nz, nz)), np.zeros(nz), np.zeros((rows, nz)), np.zeros(rows), np.zeros(rows),
        np.zeros(nz), np.zeros(nz), np.zeros(nz), np.zeros(rows), np.zeros(rows),
    )  # fmt: skip


@jit
def balance_qp(
    M_D: FloatArray,
    J_D: FloatArray,
    x: FloatArray,
    p_WB: FloatArray,
    R_WB: FloatArray,
    p_WE: FloatArray,
    R_WE: FloatArray,
    mass: float,
    vs: int,
    joint_q: IndexArray,
    joint_v: IndexArray,
    ref: FloatArray,
    w: FloatArray,
    qb: FloatArray,
    qi: FloatArray,
    ub_c: FloatArray,
    free: NDArray[np.bool_],
    com_gains: FloatArray,
    ee_gains: FloatArray,
    Q_c: FloatArray,
    mg: FloatArray,
    q0: FloatArray,
    K_null: FloatArray,
    D_null: FloatArray,
    null_space_damping: float,
    C: FloatArray,
    tau_max_rows: FloatArray,
    torque_rows: IndexArray,
    ff1: FloatArray,
    ff2: FloatArray,
    out: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    qp: QpArrays,
) -> None:
    """The desired CoM wrench, the null-space torque and the QP of one tick, written into
    the workspace ``out`` and ``qp``.

    Args:
        M_D, J_D, p_WB, R_WB, p_WE, R_WE: Drake's mass matrix, the contact frames'
            Jacobians (rows (w, v) per frame) and the base's and frames' poses at the
            state ``x`` = (q, v) (:func:`com_coordinates`); mass, vs as there; joint_q,
            joint_v: the joints' indices in q and v, in the paper's joint order.
        ref: the reference vector (``signals.ReferenceLayout``).
        w: (Psi, 6) the blended task assignment; qb, qi, ub_c its QP weights and contact
            bounds (``wrench_qp.qp_weights``); free: (Psi,) end effectors whose (28) the
            QP keeps (free or lost).
        com_gains: (4, 3) rows K_c, D_c, Sigma_c, B_c of (19); ee_gains: (Psi, 4, 3) the
            same of (20) per end effector.
        Q_c: (6,) CoM task weight of (29); mg: (m g0, 0) of (25).
        q0, K_null, D_null: nominal posture and diagonal gains of (39);
            null_space_damping: rho of (38).
        C: (Psi, 17, 6) local contact rows; tau_max_rows, torque_rows: the limits and the
            joints with a row of (33).
        ff1, ff2: (6,), (6 Psi,) the feed-forward Lambda vdot_d + mu v_d of (25)/(35).
        out: written: p_WC (3,), J (6 Psi, n) of (12), G (6, 6 Psi) of (7), W_c (6,) of
            (25), targets (Psi, 6) = F^d + F^imp of (20), tau_null (n,) of (37).
        qp: written: the QP (:data:`QpArrays`, :func:`stage_qp`).
    """
    p_WC_o, J_o, G_o, W_c_o, targets_o, tau_null_o = out
    k = p_WE.shape[0]
    v = x[x.size - M_D.shape[0] :]
    J_com, p_WC, v_WC, V_WE, J, M22, G, J_bc = com_coordinates(
        M_D, J_D, v, p_WB, p_WE, mass, vs, joint_v
    )
    ee = np.ascontiguousarray(ref[REF_EE0:]).reshape(k, REF_EE_SIZE)
    # (19): CoM translation in world axes, hip rotation about the desired hip frame.
    F_c_imp = impedance_wrenches(
        p_WC.reshape(1, 3),
        ref[0:3].copy().reshape(1, 3),
        v_WC.reshape(1, 3),
        ref[3:6].copy().reshape(1, 3),
        R_WB.reshape(1, 3, 3),
        quat_to_matrix(ref[9:13]).reshape(1, 3, 3),
        v[vs : vs + 3].copy().reshape(1, 3),
        ref[13:16].copy().reshape(1, 3),
        com_gains[0:1],
        com_gains[1:2],
        com_gains[2:3],
        com_gains[3:4],
        True,
    )[0]
    # (20) for every end effector (section 4.1), plus the desired wrench F^d.
    targets = np.ascontiguousarray(ee[:, 19:25]) + impedance_wrenches(
        p_WE,
        np.ascontiguousarray(ee[:, 0:3]),
        np.ascontiguousarray(V_WE[:, 0:3]),
        np.ascontiguousarray(ee[:, 7:10]),
        R_WE,
        quats_to_matrices(np.ascontiguousarray(ee[:, 3:7])),
        np.ascontiguousarray(V_WE[:, 3:6]),
        np.ascontiguousarray(ee[:, 10:13]),
        np.ascontiguousarray(ee_gains[:, 0]),
        np.ascontiguousarray(ee_gains[:, 1]),
        np.ascontiguousarray(ee_gains[:, 2]),
        np.ascontiguousarray(ee_gains[:, 3]),
        False,
    )
    # (25): the wrench the contacts must apply at the CoM.
    W_c = ff1 + G @ ff2 + mg - F_c_imp
    # (37)-(39): null-space posture control about the nominal posture.
    tau_null = null_space_torque(
        J, M22, null_space_pd(x[joint_q], q0, v[joint_v], K_null, D_null), null_space_damping
    )
    p_WC_o[:] = p_WC
    J_o[:] = J
    G_o[:] = G
    W_c_o[:] = W_c
    targets_o[:] = targets
    tau_null_o[:] = tau_null
    stage_qp(
        G, W_c, Q_c, R_WE, w, qb, qi, ub_c, free, C, targets, J, ff2, tau_null,
        tau_max_rows, torque_rows, qp,
    )  # fmt: skip


@jit
def stage_qp(
    G: FloatArray,
    W_c: FloatArray,
    Q_c: FloatArray,
    R_WE: FloatArray,
    w: FloatArray,
    qb: FloatArray,
    qi: FloatArray,
    ub_c: FloatArray,
    free: NDArray[np.bool_],
    C: FloatArray,
    targets: FloatArray,
    J: FloatArray,
    ff2: FloatArray,
    tau_null: FloatArray,
    tau_max_rows: FloatArray,
    torque_rows: IndexArray,
    qp: QpArrays,
) -> None:
    """The QP (26)-(33) for the assignment ``w`` and the end effectors marked ``free``
    (their weights and bounds qb, qi, ub_c), from the tick's quantities of
    :func:`balance_qp`, written into ``qp`` (:data:`QpArrays`): H, g, A, lb, ub with the
    pinned wrenches decoupled (``wrench_qp.decouple``), x_shift, pinned, and the shifted
    form g_s, lo, hi (``wrench_qp.shifted_qp``)."""
    H, g, A, lb, ub, x_shift, pinned, g_s, lo, hi = qp
    assemble_qp_into(
        G, W_c, Q_c, R_WE, qb, qi, ub_c, C, targets, targets, J, ff2, tau_null,
        tau_max_rows, torque_rows, H, g, A, lb, ub,
    )  # fmt: skip
    pinned[:] = pinned_values(w, free, targets)
    x_shift[:] = shift_point(G, W_c, pinned)
    if not np.isnan(pinned).all():
        decouple_into(H, g, A, lb, ub, pinned)
    shifted_qp_into(H, g, A, lb, ub, x_shift, g_s, lo, hi)


@jit
def balance_torques(
    y: FloatArray,
    x_shift: FloatArray,
    solved: bool,
    F_fallback: FloatArray,
    J: FloatArray,
    ff2: FloatArray,
    tau_null: FloatArray,
    servo: NDArray[np.bool_],
    tau_max: FloatArray,
    G: FloatArray,
    W_c: FloatArray,
    R_WE: FloatArray,
    w: FloatArray,
    targets: FloatArray,
    out: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
) -> tuple[int, float, float]:
    """Joint torques of (35) + (37) for the contact wrenches of the QP's solution.

    Args:
        y, x_shift: the QP's solution in shifted variables and the shift (F = y +
            x_shift over the 6 Psi wrench variables, in world); ``solved``: whether the
            QP succeeded; else F_fallback (the last valid solution) is used.
        J, ff2, tau_null: (12), the feed-forward of (35) and the null-space torque (37).
        servo: joints that get no torque (their own position servo holds them);
            tau_max: the limits [N m].
        G, W_c, R_WE, w, targets: for the residuals of (28)/(29).

        out: written: F (6 Psi,) in world, tau_cmd (n,) before the clamp, tau (n,)
            clamped to +-tau_max, F in the local contact frames (6 Psi,).

    Returns:
        (the number of joints clamped, |delta_c| of (29), |delta_int| of (28)).
    """
    F, tau_cmd, tau, F_local = out
    nF = 6 * R_WE.shape[0]
    if solved:
        F[:] = y[:nF] + x_shift[:nF]
    else:
        F[:] = F_fallback
    tau_cmd[:] = torque_mapping(J, ff2, F) + tau_null
    saturated = 0
    for j in range(tau.size):
        if servo[j]:
            tau_cmd[j] = 0.0
        tau[j] = min(max(tau_cmd[j], -tau_max[j]), tau_max[j])
        if abs(tau[j] - tau_cmd[j]) > 1e-9:
            saturated += 1
    dc, di = residuals(G, W_c, F, R_WE, w, targets)
    k = R_WE.shape[0]
    for i in range(k):
        F_local[6 * i : 6 * i + 3] = mat_t_vec(R_WE[i], F[6 * i : 6 * i + 3])
        F_local[6 * i + 3 : 6 * i + 6] = mat_t_vec(R_WE[i], F[6 * i + 3 : 6 * i + 6])
    return saturated, dc, di
