"""Base-state estimation from leg kinematics and the IMU (section 4.2, Fig. 7).

Numpy only, compiled with numba. Inputs are, per end effector i, its captured world
pose (R_WEi, p_WEi) and its pose and velocity relative to the base from the joint
kinematics (R_BEi, p_BEi in the base frame; w_BEi, v_BEi the relative angular / linear
velocity in the base frame); and the IMU's base orientation R_WB_imu and angular
velocity w_B_imu (in the base frame: the gyro's reading rotated by the IMU's fixed
mounting). Computed in the paper's order: R_b, w_b, x_b, xdot_b (each
needs the previous ones).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ._jit import jit
from .rotation import (
    matrices_to_quats,
    matrix_to_quat,
    quat_to_matrix,
    quaternion_average,
    split_vertical_horizontal,
)
from .spatial import cross, mat_mat, mat_t_vec, mat_vec

FloatArray = NDArray[np.float64]


@dataclass
class BaseEstimate:
    R_WB: FloatArray
    w_WB: FloatArray  # world
    p_WB: FloatArray
    v_WB: FloatArray  # world


def estimate_base(
    alpha: FloatArray,
    alpha_imu: float,
    R_WE: FloatArray,
    p_WE: FloatArray,
    R_BE: FloatArray,
    p_BE: FloatArray,
    w_BE: FloatArray,
    v_BE: FloatArray,
    R_WB_imu: FloatArray,
    w_B_imu: FloatArray,
) -> BaseEstimate:
    """:func:`estimate_base_arrays` as a :class:`BaseEstimate`; the per-contact
    arguments may be lists of arrays."""

    def arr(a: FloatArray, shape: tuple[int, ...]) -> FloatArray:
        return np.ascontiguousarray(np.asarray(a, dtype=np.float64).reshape(shape))

    a = np.asarray(alpha, dtype=np.float64)
    k = a.size
    R, w, p, v = estimate_base_arrays(
        arr(a, (k,)),
        float(alpha_imu),
        arr(R_WE, (k, 3, 3)),
        arr(p_WE, (k, 3)),
        arr(R_BE, (k, 3, 3)),
        arr(p_BE, (k, 3)),
        arr(w_BE, (k, 3)),
        arr(v_BE, (k, 3)),
        arr(R_WB_imu, (3, 3)),
        arr(w_B_imu, (3,)),
    )
    return BaseEstimate(R_WB=R, w_WB=w, p_WB=p, v_WB=v)


@jit
def estimate_base_arrays(
    alpha: FloatArray,
    alpha_imu: float,
    R_WE: FloatArray,
    p_WE: FloatArray,
    R_BE: FloatArray,
    p_BE: FloatArray,
    w_BE: FloatArray,
    v_BE: FloatArray,
    R_WB_imu: FloatArray,
    w_B_imu: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The four steps of section 4.2; returns (R_WB, w_WB, p_WB, v_WB), in world.

    1. R_b: each end effector in rigid contact gives R_WEi R_BEi^T; these are averaged
       with weights alpha_i by (47). Kinematic and IMU orientations are split into
       vertical and horizontal rotations (R = R_ver R_hor,
       ``rotation.split_vertical_horizontal``); the horizontal parts are
       averaged with alpha_IMU / 1 - alpha_IMU, the vertical one is the kinematics'.
    2. w_b: each contact gives -R_b w_BEi (its end effector does not rotate); averaged
       by alpha_i, then fused with the IMU's by alpha_IMU.
    3. x_b: p_WEi - R_b p_BEi, averaged by alpha_i.
    4. xdot_b: -w_b x (R_b p_BEi) - R_b v_BEi (the end effector does not move), averaged.

    Args:
        alpha: (Psi,) contact weights alpha_i >= 0 (normalized here); need sum > 0.
        alpha_imu: weight of the IMU in [0, 1].
        R_WE, p_WE: (Psi, 3, 3), (Psi, 3) captured contact poses.
        R_BE, p_BE, w_BE, v_BE: (Psi, 3, 3), (Psi, 3) x 3: the contacts relative to the
            base from the joint kinematics, in the base frame.
        R_WB_imu, w_B_imu: (3, 3), (3,) the IMU's base orientation (world) and the base's
            angular velocity it measures, in the base frame (taken to world with the
            estimated R_b, so that the IMU's yaw drift does not turn it).

    Invariant to the IMU's drift about the world's vertical: its orientation enters only
    through R_hor, which the drift leaves unchanged, and its rate only in the base frame.
    """
    total = alpha.sum()
    if not total > 0.0:
        raise ValueError("estimate_base: at least one contact weight must be positive")
    used = np.flatnonzero(alpha > 0.0)
    a = alpha[used] / total
    R_kin_i = np.empty((used.size, 3, 3))
    for j, i in enumerate(used):
        R_kin_i[j] = mat_mat(R_WE[i], R_BE[i].T)
    R_kin = quat_to_matrix(quaternion_average(matrices_to_quats(R_kin_i), a))
    R_ver_kin, R_hor_kin = split_vertical_horizontal(R_kin)
    _, R_hor_imu = split_vertical_horizontal(R_WB_imu)
    hor = np.empty((2, 4))
    hor[0] = matrix_to_quat(R_hor_imu)
    hor[1] = matrix_to_quat(R_hor_kin)
    q_hor = quaternion_average(hor, np.array([alpha_imu, 1.0 - alpha_imu]))
    R_b = mat_mat(R_ver_kin, quat_to_matrix(q_hor))

    # Steps 2-4 are linear in the per-contact terms: average them first.
    w_avg, p_avg, pB_avg, v_avg = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
    for j, i in enumerate(used):
        w_avg += a[j] * w_BE[i]
        p_avg += a[j] * p_WE[i]
        pB_avg += a[j] * p_BE[i]
        v_avg += a[j] * v_BE[i]
    w_kin = -mat_vec(R_b, w_avg)
    w_b = alpha_imu * mat_vec(R_b, w_B_imu) + (1.0 - alpha_imu) * w_kin
    r = mat_vec(R_b, pB_avg)
    p_b = p_avg - r
    v_b = -cross(w_b, r) - mat_vec(R_b, v_avg)
    return R_b, w_b, p_b, v_b


@jit
def estimated_state(
    x: FloatArray,
    qs: int,
    vs: int,
    alpha: FloatArray,
    alpha_imu: float,
    R_WE: FloatArray,
    p_WE: FloatArray,
    X_BE: FloatArray,
    V_BE: FloatArray,
    imu: FloatArray,
    R_BI: FloatArray,
    w_BI: FloatArray,
) -> FloatArray:
    """The plant state ``x`` (joints filled, q and v) with the floating base of
    :func:`estimate_base_arrays` written in at ``qs`` (quaternion, position) and ``vs``
    (angular, linear velocity in world); a copy.

    Args:
        alpha: (Psi,) the contact weights (times their captured flags).
        R_WE, p_WE: the captured contact poses.
        X_BE: (Psi, 3, 4) the contacts' poses relative to the base (rotation | position),
            V_BE: (Psi, 6) their spatial velocities relative to the base (w, v), both in
            the base frame (the joint kinematics).
        imu: (7,) the IMU's orientation quaternion (w, x, y, z) in world and its angular
            velocity in its own frame I; R_BI: the IMU's orientation in the base and
            w_BI (3,) its angular velocity relative to the base, in the base frame (both
            from the joint kinematics; constant and zero for an IMU on the base).
    The base's orientation from the IMU is R_WI R_BI^T and its angular velocity, in the
    base frame, R_BI w_I - w_BI.
    With no contact to lean on (every alpha_i 0) the orientation and angular velocity
    are the IMU's and the position and velocity zero.
    """
    R_WI = quat_to_matrix(imu[0:4])
    R_WB_imu = mat_mat(R_WI, R_BI.T)
    w_B_imu = mat_vec(R_BI, imu[4:7]) - w_BI
    out = x.copy()
    if alpha.sum() > 0.0:
        R, w, p, v = estimate_base_arrays(
            alpha,
            alpha_imu,
            R_WE,
            p_WE,
            np.ascontiguousarray(X_BE[:, :, 0:3]),
            np.ascontiguousarray(X_BE[:, :, 3]),
            np.ascontiguousarray(V_BE[:, 0:3]),
            np.ascontiguousarray(V_BE[:, 3:6]),
            R_WB_imu,
            w_B_imu,
        )
    else:
        R, w, p, v = R_WB_imu, mat_vec(R_WB_imu, w_B_imu), np.zeros(3), np.zeros(3)
    out[qs : qs + 4] = matrix_to_quat(R)
    out[qs + 4 : qs + 7] = p
    out[vs : vs + 3] = w
    out[vs + 3 : vs + 6] = v
    return out


@jit
def gyro_bias_step(
    bias: FloatArray,
    gain: float,
    gyro: FloatArray,
    alpha: FloatArray,
    V_BE: FloatArray,
    R_BI: FloatArray,
    w_BI: FloatArray,
) -> bool:
    """One step of the gyro bias filter, in place: ``bias`` (3,) [rad/s], in the IMU
    frame, moves by ``gain`` toward the gyro's reading ``gyro`` (3,) minus the angular
    velocity that the contacts measure (a contact that does not rotate in the world
    gives w_B = -w_BE), their weights ``alpha`` (Psi,) times their captured flags, their
    velocities relative to the base ``V_BE`` (Psi, 6) (w, v) in the base frame; R_BI and
    w_BI the IMU's orientation and angular velocity relative to the base (the latter in
    the base frame; :func:`estimated_state`). Returns False (and leaves ``bias``) when no contact
    weighs: nothing then measures the rate besides the gyro."""
    total = alpha.sum()
    if not total > 0.0:
        return False
    w_B = np.zeros(3)
    for i in range(alpha.size):
        for a in range(3):
            w_B[a] -= alpha[i] * V_BE[i, a]
    w_B /= total
    w_I = mat_t_vec(R_BI, w_B + w_BI)
    for a in range(3):
        bias[a] += gain * (gyro[a] - w_I[a] - bias[a])
    return True
