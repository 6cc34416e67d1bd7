"""Base-state estimation from leg kinematics and the IMU (section 4.2, Fig. 7).

Numpy only. Inputs are, per end effector i, its captured world pose (R_WEi, p_WEi) and
its pose and velocity relative to the base from the joint kinematics (R_BEi, p_BEi in
the base frame; w_BEi, v_BEi the relative angular / linear velocity in the base frame);
and the IMU's base orientation R_WB_imu and angular velocity w_WB_imu (world).
Computed in the paper's order: R_b, w_b, x_b, xdot_b (each needs the previous ones).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .rotation import (
    matrices_to_quats,
    matrix_to_quat,
    quat_to_matrix,
    quaternion_average,
    split_vertical_horizontal,
)
from .spatial import cross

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
    R_WE: list[FloatArray],
    p_WE: list[FloatArray],
    R_BE: list[FloatArray],
    p_BE: list[FloatArray],
    w_BE: list[FloatArray],
    v_BE: list[FloatArray],
    R_WB_imu: FloatArray,
    w_WB_imu: FloatArray,
) -> BaseEstimate:
    """The four steps of section 4.2.

    1. R_b: each end effector in rigid contact gives R_WEi R_BEi^T; these are averaged
       with weights alpha_i by (47). Kinematic and IMU orientations are split into
       vertical and horizontal rotations (R = R_hor R_ver); the horizontal parts are
       averaged with alpha_IMU / 1 - alpha_IMU, the vertical one is the kinematics'.
    2. w_b: each contact gives -R_b w_BEi (its end effector does not rotate); averaged
       by alpha_i, then fused with the IMU's by alpha_IMU.
    3. x_b: p_WEi - R_b p_BEi, averaged by alpha_i.
    4. xdot_b: -w_b x (R_b p_BEi) - R_b v_BEi (the end effector does not move), averaged.

    Args:
        alpha: (Psi,) contact weights alpha_i >= 0 (normalized here); need sum > 0.
        alpha_imu: weight of the IMU in [0, 1].
    """
    alpha = np.asarray(alpha, dtype=np.float64)
    total = float(alpha.sum())
    if total <= 0.0:
        raise ValueError("estimate_base: at least one contact weight must be positive")
    used = np.flatnonzero(alpha > 0.0)
    a = alpha[used] / total
    R_kin_i = np.asarray(R_WE)[used] @ np.swapaxes(np.asarray(R_BE)[used], 1, 2)
    R_kin = quat_to_matrix(quaternion_average(matrices_to_quats(R_kin_i), a))
    R_ver_kin, R_hor_kin = split_vertical_horizontal(R_kin)
    _, R_hor_imu = split_vertical_horizontal(R_WB_imu)
    q_hor = quaternion_average(
        np.array([matrix_to_quat(R_hor_imu), matrix_to_quat(R_hor_kin)]),
        np.array([alpha_imu, 1.0 - alpha_imu]),
    )
    R_b = quat_to_matrix(q_hor) @ R_ver_kin

    # Steps 2-4 are linear in the per-contact terms: average them first.
    w_kin = -(R_b @ (a @ np.asarray(w_BE)[used]))
    w_b = alpha_imu * np.asarray(w_WB_imu, dtype=np.float64) + (1.0 - alpha_imu) * w_kin
    p_b = a @ np.asarray(p_WE)[used] - R_b @ (a @ np.asarray(p_BE)[used])
    r = R_b @ (a @ np.asarray(p_BE)[used])
    v_b = -cross(w_b, r) - R_b @ (a @ np.asarray(v_BE)[used])
    return BaseEstimate(R_WB=R_b, w_WB=w_b, p_WB=p_b, v_WB=v_b)
