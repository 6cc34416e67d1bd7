"""Rotations: the quaternion rotational spring (45)-(46), quaternion averaging (47) and
the vertical / horizontal split of section 4.2 (note 3). Numpy only.

Quaternions are (w, x, y, z) with w the scalar part eta and (x, y, z) the vector part
eta_vec of the paper's Appendix C.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .spatial import cross

FloatArray = NDArray[np.float64]


def quat_to_matrix(q: FloatArray) -> FloatArray:
    """Rotation matrix of a unit quaternion (w, x, y, z) (normalized first)."""
    w, x, y, z = (float(c) for c in q)
    n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w * n, x * n, y * n, z * n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(R: FloatArray) -> FloatArray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R, dtype=np.float64).tolist()
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s]
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q = [(r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s]
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q = [(r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q = [(r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s]
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0:
        n = -n
    return np.array([q[0] / n, q[1] / n, q[2] / n, q[3] / n])


def axis_angle_to_matrix(axis_angle: FloatArray) -> FloatArray:
    """Rodrigues: the rotation by |a| about a / |a|."""
    ax, ay, az = (float(c) for c in axis_angle)
    a = math.sqrt(ax * ax + ay * ay + az * az)
    if a < 1e-14:
        return np.array([[1.0, -az, ay], [az, 1.0, -ax], [-ay, ax, 1.0]])
    x, y, z = ax / a, ay / a, az / a
    sn, c1 = math.sin(a), 1.0 - math.cos(a)
    return np.array(
        [
            [1.0 - c1 * (y * y + z * z), -sn * z + c1 * x * y, sn * y + c1 * x * z],
            [sn * z + c1 * x * y, 1.0 - c1 * (x * x + z * z), -sn * x + c1 * y * z],
            [-sn * y + c1 * x * z, sn * x + c1 * y * z, 1.0 - c1 * (x * x + y * y)],
        ]
    )


def rotation_angle(R: FloatArray) -> float:
    """Angle [rad] of a rotation matrix, in [0, pi]."""
    c = 0.5 * (float(np.trace(R)) - 1.0)
    return math.acos(max(-1.0, min(1.0, c)))


def spring_potential(Sigma: FloatArray, R: FloatArray) -> float:
    """Potential V = 2 eta_vec^T Sigma eta_vec of the rotational spring (45) [J].

    Args:
        Sigma: (3, 3) symmetric positive definite stiffness [N m / rad].
        R: rotation of frame A' relative to frame A (the orientation error).
    """
    ev = matrix_to_quat(R)[1:4]
    return float(2.0 * ev @ Sigma @ ev)


def spring_torque(Sigma: FloatArray, R: FloatArray) -> FloatArray:
    """Torque tau_r(Sigma, R) of the rotational spring (46), expressed in frame A.

    ``R`` is the orientation of A' relative to A, eta and eta_vec the scalar and vector
    part of its (Hamilton, w >= 0) quaternion. With this convention the torque that is
    the negative gradient of (45) with respect to a rotation of A' expressed in A is

        tau_r = -2 R (eta Sigma eta_vec - eta_vec x Sigma eta_vec)
              = -2 (eta Sigma eta_vec + eta_vec x Sigma eta_vec),

    i.e. (46) with the cross product's sign of the conjugate quaternion convention
    (a test checks it against finite differences of (45)). For a small error
    R = exp(theta^) it is -Sigma theta: the spring pulls A' back onto A.
    """
    q = matrix_to_quat(R)
    eta, ev = q[0], q[1:4]
    Sev = Sigma @ ev
    return np.asarray(-2.0 * R @ (eta * Sev - cross(ev, Sev)), dtype=np.float64)


def quaternion_average(quats: FloatArray, weights: FloatArray) -> FloatArray:
    """Weighted average of unit quaternions (47) (Gramkow 2001).

    Each quaternion is first put on the hemisphere of the first one with non-zero
    weight (note 6: q and -q are the same rotation).

    Args:
        quats: (n, 4) unit quaternions (w, x, y, z).
        weights: (n,) alpha_i >= 0 (need not sum to one; normalization cancels).
    """
    quats = np.asarray(quats, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    nz = np.flatnonzero(weights > 0)
    if nz.size == 0:
        raise ValueError("quaternion_average: all weights are zero")
    ref = quats[nz[0]]
    signs = np.where(quats @ ref >= 0.0, 1.0, -1.0)
    acc = (weights * signs) @ quats
    n = math.sqrt(float(acc @ acc))
    if n < 1e-12:
        raise ValueError("quaternion_average: the rotations are too far apart to average")
    out = acc / n
    return -out if out[0] < 0 else out


def split_vertical_horizontal(R: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Split R = R_hor @ R_ver (section 4.2, note 3).

    R_ver rotates about the world's vertical axis; R_hor about a horizontal axis (the
    smallest rotation taking e_z to R e_z). R_ver is applied first.

    Returns:
        (R_ver, R_hor).
    """
    z0, z1, c = float(R[0, 2]), float(R[1, 2]), float(R[2, 2])
    s = math.sqrt(z0 * z0 + z1 * z1)  # |e_z x z|, the axis (-z1, z0, 0) is horizontal
    if s < 1e-12:
        if c > 0:
            R_hor = np.eye(3)
        else:  # upside down: any horizontal axis; take x
            R_hor = np.diag([1.0, -1.0, -1.0])
    else:
        angle = math.atan2(s, c)
        R_hor = axis_angle_to_matrix(np.array([-z1 / s * angle, z0 / s * angle, 0.0]))
    R_ver = R_hor.T @ R
    return R_ver, R_hor


# ---------------------------------------------------------------------- batched forms
# The controller's tick applies these to every end effector at once; each equals the
# single-rotation function above row by row (tests check it).


def quats_to_matrices(q: FloatArray) -> FloatArray:
    """(k, 3, 3) rotation matrices of (k, 4) quaternions (w, x, y, z), normalized first."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.sqrt(np.einsum("ij,ij->i", q, q))[:, None]
    w, x, y, z = q.T
    out = np.empty((q.shape[0], 3, 3))
    out[:, 0, 0] = 1 - 2 * (y * y + z * z)
    out[:, 0, 1] = 2 * (x * y - w * z)
    out[:, 0, 2] = 2 * (x * z + w * y)
    out[:, 1, 0] = 2 * (x * y + w * z)
    out[:, 1, 1] = 1 - 2 * (x * x + z * z)
    out[:, 1, 2] = 2 * (y * z - w * x)
    out[:, 2, 0] = 2 * (x * z - w * y)
    out[:, 2, 1] = 2 * (y * z + w * x)
    out[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def _cross_rows(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise a x b for (k, 3) arrays (cheaper than np.cross for small k)."""
    return a[:, _C1] * b[:, _C2] - a[:, _C2] * b[:, _C1]


_C1 = np.array([1, 2, 0])
_C2 = np.array([2, 0, 1])
_VEE = (slice(None), np.array([2, 0, 1]), np.array([1, 2, 0]))


def matrices_to_quats(R: FloatArray) -> FloatArray:
    """(k, 4) unit quaternions (w >= 0) of (k, 3, 3) rotation matrices.

    When every rotation is below ~138 deg (trace > -0.5), the trace branch of
    Shepperd's method is exact and well conditioned for all rows at once; otherwise
    each row goes through :func:`matrix_to_quat`.
    """
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R, axis1=1, axis2=2)
    if tr.min() <= -0.5:
        return np.array([matrix_to_quat(Ri) for Ri in R])
    q = np.empty((R.shape[0], 4))
    s = np.sqrt(1.0 + tr)  # = 2 eta
    q[:, 0] = 0.5 * s
    q[:, 1:4] = (R - np.swapaxes(R, 1, 2))[_VEE] / (2.0 * s[:, None])
    return q


def spring_torques(Sigma_diag: FloatArray, R: FloatArray) -> FloatArray:
    """:func:`spring_torque` (46) for (k, 3, 3) relative rotations and (k, 3) diagonal
    stiffnesses; (k, 3) torques, each in its frame A (the second form of its docstring,
    -2 (eta Sigma eta_vec + eta_vec x Sigma eta_vec))."""
    q = matrices_to_quats(R)
    ev = q[:, 1:4]
    Sev = Sigma_diag * ev
    return -2.0 * (q[:, 0:1] * Sev + _cross_rows(ev, Sev))
