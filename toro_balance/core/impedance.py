"""Cartesian impedances of (19) and (20) (numpy only).

Sign convention of the paper: F^imp is the wrench that the environment is expected to
apply for the current deviation (K dx + D dxdot, ...); the controller generates its
negative. Deviations follow (17): dx = x - x_d, dR = R_d^T R, dv = v - v_d.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .rotation import spring_torque

FloatArray = NDArray[np.float64]


def impedance_wrench(
    p: FloatArray,
    p_des: FloatArray,
    v: FloatArray,
    v_des: FloatArray,
    R: FloatArray,
    R_des: FloatArray,
    w: FloatArray,
    w_des: FloatArray,
    K: FloatArray,
    D: FloatArray,
    Sigma: FloatArray,
    B: FloatArray,
    gains_in_desired_frame: bool,
) -> FloatArray:
    """F^imp = (K dx + D dxdot, -tau_r(Sigma, dR) + B dw), in world (19)/(20).

    Args:
        p, p_des: position and desired position [m] (world).
        v, v_des: linear velocity and desired [m/s] (world).
        R, R_des: orientation and desired orientation (world).
        w, w_des: angular velocity and desired [rad/s] (world).
        K, D: (3,) translational stiffness [N/m] and damping [N s/m].
        Sigma, B: (3,) rotational stiffness [N m/rad] and damping [N m s/rad].
        gains_in_desired_frame: the diagonal gains act along the desired frame's axes
            (end effectors) rather than the world's (the CoM translation of (19)).
    Returns:
        (6,) wrench (f, tau) [N, N m] in world.
    """
    dR = R_des.T @ R
    # tau_r of (46) is expressed in the desired frame; rotate to world.
    tau_r = R_des @ spring_torque(np.diag(Sigma), dR)
    # Diagonal gains along the axes of Rg: Rg diag(K) Rg^T dx = Rg (K * (Rg^T dx)).
    dw = R_des @ (B * (R_des.T @ (w - w_des)))
    if gains_in_desired_frame:
        f = R_des @ (K * (R_des.T @ (p - p_des)) + D * (R_des.T @ (v - v_des)))
    else:
        f = K * (p - p_des) + D * (v - v_des)
    tau = -tau_r + dw
    return np.concatenate((f, tau))
