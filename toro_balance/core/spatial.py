"""Spatial algebra in the paper's conventions (numpy only).

Wrenches are F = (f, tau) and twists (xdot, omega), as in the paper; Drake's
SpatialForce / SpatialVelocity are (tau, f) / (omega, v). :func:`swap_halves` is the
one conversion between the two (used by ``robot.py``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def skew(v: FloatArray) -> FloatArray:
    """Cross-product matrix r^ of (5): skew(r) @ x == cross(r, x)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]], dtype=np.float64)


def cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """a x b for 3-vectors (numpy's cross is slow for single vectors)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def swap_halves(x: FloatArray) -> FloatArray:
    """Swap the two 3-blocks of a 6-vector or of the rows of a (6, k) matrix.

    Converts Drake's (tau, f) / (omega, v) into the paper's (f, tau) / (xdot, omega)
    and back (the map is its own inverse).
    """
    return np.concatenate((x[3:6], x[0:3]), axis=0)


def grasp_block(r_ci: FloatArray) -> FloatArray:
    """Rotated contact map G~_i of (6): [[I, 0], [r_ci^, I]] (6 x 6).

    Maps the wrench F_i = (f_i, tau_i) acting at the end effector point x_i, expressed in
    world, to the equivalent wrench at the CoM, with r_ci = x_i - x_c [m] in world.
    """
    G = np.eye(6)
    G[3:6, 0:3] = skew(r_ci)
    return G


def rotated_grasp_matrix(p_WC: FloatArray, p_WE: FloatArray) -> FloatArray:
    """Rotated grasp matrix G~ of (7) for end effectors at rows of ``p_WE`` (Psi, 3):
    the blocks :func:`grasp_block` side by side.

    Returns:
        (6, 6 Psi) matrix with sum_i G~_i F_i = total wrench about the CoM ``p_WC``.
    """
    n = p_WE.shape[0]
    r = (p_WE - p_WC).T  # (3, Psi)
    G = np.zeros((6, 6, n))  # G[:, :, i] is block i
    G[_I6, _I6] = 1.0
    G[3, 1] = -r[2]
    G[3, 2] = r[1]
    G[4, 0] = r[2]
    G[4, 2] = -r[0]
    G[5, 0] = -r[1]
    G[5, 1] = r[0]
    return G.transpose(0, 2, 1).reshape(6, 6 * n)


_I6 = np.arange(6)


def shift_wrench(F: FloatArray, p_from_to: FloatArray) -> FloatArray:
    """Re-take a wrench (f, tau) about a point displaced by ``p_from_to`` [m].

    The torque about the new point Q of a wrench given about P is tau - (p_PQ x f).
    """
    return np.concatenate((F[0:3], F[3:6] - cross(p_from_to, F[0:3])))


def block_rotation(R: FloatArray) -> FloatArray:
    """blockdiag(R, R) (6 x 6): rotates both halves of a wrench or twist."""
    B = np.zeros((6, 6))
    B[0:3, 0:3] = R
    B[3:6, 3:6] = R
    return B
