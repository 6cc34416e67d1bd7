"""Rotations: the quaternion rotational spring (45)-(46), quaternion averaging (47) and
the vertical / horizontal split of section 4.2 (note 3). Numpy only, compiled with
numba (``core._jit``).

Quaternions are (w, x, y, z) with w the scalar part eta and (x, y, z) the vector part
eta_vec of the paper's Appendix C.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ._jit import jit
from .spatial import cross, mat_mat

FloatArray = NDArray[np.float64]


@jit
def quat_to_matrix(q: FloatArray) -> FloatArray:
    """Rotation matrix of a unit quaternion (w, x, y, z) (normalized first)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w * n, x * n, y * n, z * n
    R = np.empty((3, 3))
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)
    return R


@jit
def matrix_to_quat(R: FloatArray) -> FloatArray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    r00, r01, r02 = R[0, 0], R[0, 1], R[0, 2]
    r10, r11, r12 = R[1, 0], R[1, 1], R[1, 2]
    r20, r21, r22 = R[2, 0], R[2, 1], R[2, 2]
    tr = r00 + r11 + r22
    q = np.empty(4)
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q[0], q[1], q[2], q[3] = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q[0], q[1], q[2], q[3] = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q[0], q[1], q[2], q[3] = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q[0], q[1], q[2], q[3] = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0:
        n = -n
    return q / n


@jit
def axis_angle_to_matrix(axis_angle: FloatArray) -> FloatArray:
    """Rodrigues: the rotation by |a| about a / |a|."""
    ax, ay, az = axis_angle[0], axis_angle[1], axis_angle[2]
    a = math.sqrt(ax * ax + ay * ay + az * az)
    R = np.empty((3, 3))
    if a < 1e-14:
        R[0, 0], R[0, 1], R[0, 2] = 1.0, -az, ay
        R[1, 0], R[1, 1], R[1, 2] = az, 1.0, -ax
        R[2, 0], R[2, 1], R[2, 2] = -ay, ax, 1.0
        return R
    x, y, z = ax / a, ay / a, az / a
    sn, c1 = math.sin(a), 1.0 - math.cos(a)
    R[0, 0] = 1.0 - c1 * (y * y + z * z)
    R[0, 1] = -sn * z + c1 * x * y
    R[0, 2] = sn * y + c1 * x * z
    R[1, 0] = sn * z + c1 * x * y
    R[1, 1] = 1.0 - c1 * (x * x + z * z)
    R[1, 2] = -sn * x + c1 * y * z
    R[2, 0] = -sn * y + c1 * x * z
    R[2, 1] = sn * x + c1 * y * z
    R[2, 2] = 1.0 - c1 * (x * x + y * y)
    return R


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
    ev = matrix_to_quat(np.asarray(R, dtype=np.float64))[1:4]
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
    R = exp(theta^) it is -Sigma theta: the spring pulls A' back onto A. The controller
    uses the second form with a diagonal Sigma (:func:`spring_torque_diag`).
    """
    R = np.asarray(R, dtype=np.float64)
    q = matrix_to_quat(R)
    eta, ev = q[0], q[1:4]
    Sev = np.asarray(Sigma, dtype=np.float64) @ ev
    return np.asarray(-2.0 * R @ (eta * Sev - cross(ev, Sev)), dtype=np.float64)


@jit
def spring_torque_diag(sigma: FloatArray, R: FloatArray) -> FloatArray:
    """:func:`spring_torque` (46) for a diagonal stiffness ``sigma`` (3,) [N m / rad]:
    -2 (eta Sigma eta_vec + eta_vec x Sigma eta_vec), in frame A."""
    q = matrix_to_quat(R)
    eta: float = q[0]
    ev = q[1:4]
    Sev = sigma * ev
    return -2.0 * (eta * Sev + cross(ev, Sev))


@jit
def quaternion_average(quats: FloatArray, weights: FloatArray) -> FloatArray:
    """Weighted average of unit quaternions (47) (Gramkow 2001).

    Each quaternion is first put on the hemisphere of the first one with non-zero
    weight (note 6: q and -q are the same rotation).

    Args:
        quats: (n, 4) unit quaternions (w, x, y, z).
        weights: (n,) alpha_i >= 0 (need not sum to one; normalization cancels).
    """
    n = quats.shape[0]
    first = -1
    for i in range(n):
        if weights[i] > 0:
            first = i
            break
    if first < 0:
        raise ValueError("quaternion_average: all weights are zero")
    ref = quats[first]
    acc = np.zeros(4)
    for i in range(n):
        d = (
            quats[i, 0] * ref[0]
            + quats[i, 1] * ref[1]
            + quats[i, 2] * ref[2]
            + quats[i, 3] * ref[3]
        )
        s = weights[i] if d >= 0.0 else -weights[i]
        acc += s * quats[i]
    norm = math.sqrt(acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2] + acc[3] * acc[3])
    if norm < 1e-12:
        raise ValueError("quaternion_average: the rotations are too far apart to average")
    out = acc / norm
    return -out if out[0] < 0 else out


@jit
def split_vertical_horizontal(R: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Split R = R_ver @ R_hor (section 4.2, note 3): first R_hor about a horizontal
    axis of the world, then R_ver about the world's vertical axis.

    R_hor is the smallest rotation taking ``g = R^T e_z`` (the world's vertical seen in
    the rotated frame) to e_z; it depends on ``g`` alone, so a rotation about the world's
    vertical applied to R (an IMU's yaw drift, ``Rz @ R``) changes R_ver only. (The
    other order, R_hor @ R_ver, would turn R_hor's axis with the drift.)

    Returns:
        (R_ver, R_hor).
    """
    gx, gy, c = R[2, 0], R[2, 1], R[2, 2]
    s = math.sqrt(gx * gx + gy * gy)  # |g x e_z|; the axis (gy, -gx, 0) is horizontal
    if s < 1e-12:
        R_hor = np.eye(3)
        if c <= 0:  # upside down: any horizontal axis; take x
            R_hor[1, 1] = -1.0
            R_hor[2, 2] = -1.0
    else:
        angle = math.atan2(s, c)
        R_hor = axis_angle_to_matrix(np.array([gy / s * angle, -gx / s * angle, 0.0]))
    R_ver = mat_mat(R, R_hor.T)
    return R_ver, R_hor


# ---------------------------------------------------------------------- batched forms
# The controller applies these to every end effector at once; each equals the
# single-rotation function above row by row.


@jit
def quats_to_matrices(q: FloatArray) -> FloatArray:
    """(k, 3, 3) rotation matrices of (k, 4) quaternions (w, x, y, z), normalized first."""
    out = np.empty((q.shape[0], 3, 3))
    for i in range(q.shape[0]):
        out[i] = quat_to_matrix(q[i])
    return out


@jit
def matrices_to_quats(R: FloatArray) -> FloatArray:
    """(k, 4) unit quaternions (w >= 0) of (k, 3, 3) rotation matrices."""
    out = np.empty((R.shape[0], 4))
    for i in range(R.shape[0]):
        out[i] = matrix_to_quat(R[i])
    return out


@jit
def spring_torques(Sigma_diag: FloatArray, R: FloatArray) -> FloatArray:
    """:func:`spring_torque_diag` (46) for (k, 3, 3) relative rotations and (k, 3)
    diagonal stiffnesses; (k, 3) torques, each in its frame A."""
    out = np.empty((R.shape[0], 3))
    for i in range(R.shape[0]):
        out[i] = spring_torque_diag(Sigma_diag[i], R[i])
    return out
