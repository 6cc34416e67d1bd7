"""Rotations: the quaternion rotational spring (45)-(46), quaternion averaging (47) and
the vertical / horizontal split of section 4.2 (note 3). Numpy only.

Quaternions are (w, x, y, z) with w the scalar part eta and (x, y, z) the vector part
eta_vec of the paper's Appendix C.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .spatial import cross, skew

FloatArray = NDArray[np.float64]


def quat_to_matrix(q: FloatArray) -> FloatArray:
    """Rotation matrix of a unit quaternion (w, x, y, z) (normalized first)."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(R: FloatArray) -> FloatArray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    tr = float(np.trace(R))
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = np.array(
            [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
        )
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array(
            [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
        )
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = np.array(
            [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
        )
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = np.array(
            [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
        )
    q = np.asarray(q / np.linalg.norm(q), dtype=np.float64)
    return -q if q[0] < 0 else q


def axis_angle_to_matrix(axis_angle: FloatArray) -> FloatArray:
    """Rodrigues: the rotation by |a| about a / |a|."""
    a = float(np.linalg.norm(axis_angle))
    if a < 1e-14:
        return np.eye(3) + skew(axis_angle)
    k = skew(axis_angle / a)
    return np.eye(3) + math.sin(a) * k + (1.0 - math.cos(a)) * (k @ k)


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
    acc = np.zeros(4)
    for q, a in zip(quats, weights, strict=True):
        acc += a * (q if float(q @ ref) >= 0.0 else -q)
    n = float(np.linalg.norm(acc))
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
    ez = np.array([0.0, 0.0, 1.0])
    z = R[:, 2]
    axis = np.cross(ez, z)  # horizontal
    s = float(np.linalg.norm(axis))
    c = float(z[2])
    if s < 1e-12:
        if c > 0:
            R_hor = np.eye(3)
        else:  # upside down: any horizontal axis; take x
            R_hor = np.diag([1.0, -1.0, -1.0])
    else:
        R_hor = axis_angle_to_matrix(axis / s * math.atan2(s, c))
    R_ver = R_hor.T @ R
    return R_ver, R_hor
