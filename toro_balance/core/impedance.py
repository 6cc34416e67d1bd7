"""Cartesian impedances of (19) and (20) (numpy only, compiled with numba).

Sign convention of the paper: F^imp is the wrench that the environment is expected to
apply for the current deviation (K dx + D dxdot, ...); the controller generates its
negative. Deviations follow (17): dx = x - x_d, dR = R_d^T R, dv = v - v_d.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ._jit import jit
from .rotation import spring_torque_diag
from .spatial import mat_mat, mat_t_vec, mat_vec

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
        gains_in_desired_frame: the diagonal translational gains act along the desired
            frame's axes (end effectors) rather than the world's (the CoM of (19)); the
            rotational gains always act along the desired frame's axes.
    Returns:
        (6,) wrench (f, tau) [N, N m] in world.
    """

    def row(a: FloatArray) -> FloatArray:
        return np.ascontiguousarray(np.asarray(a, dtype=np.float64)[None])

    out: FloatArray = impedance_wrenches(
        row(p),
        row(p_des),
        row(v),
        row(v_des),
        row(R),
        row(R_des),
        row(w),
        row(w_des),
        row(K),
        row(D),
        row(Sigma),
        row(B),
        not gains_in_desired_frame,
    )
    return np.asarray(out[0], dtype=np.float64)


@jit
def impedance_wrenches(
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
    translation_in_world: bool,
) -> FloatArray:
    """:func:`impedance_wrench` for k frames at once: every argument gets a leading
    axis k ((k, 3) vectors and gains, (k, 3, 3) rotations). Returns (k, 6) wrenches in
    world. Deviations follow (17): dR = R_d^T R; the spring torque tau_r (46) is
    expressed in the desired frame and rotated to world.
    """
    k = p.shape[0]
    out = np.empty((k, 6))
    for i in range(k):
        Rd = R_des[i]
        tau_r = spring_torque_diag(Sigma[i], mat_mat(Rd.T, R[i]))
        dw = mat_t_vec(Rd, w[i] - w_des[i])
        if translation_in_world:
            out[i, 0:3] = K[i] * (p[i] - p_des[i]) + D[i] * (v[i] - v_des[i])
        else:
            dx = mat_t_vec(Rd, p[i] - p_des[i])
            dv = mat_t_vec(Rd, v[i] - v_des[i])
            out[i, 0:3] = mat_vec(Rd, K[i] * dx + D[i] * dv)
        out[i, 3:6] = mat_vec(Rd, B[i] * dw - tau_r)
    return out
