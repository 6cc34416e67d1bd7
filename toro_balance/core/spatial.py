"""Spatial algebra in the paper's conventions (numpy only, compiled with numba).

Wrenches are F = (f, tau) and twists (xdot, omega), as in the paper; Drake's
SpatialForce / SpatialVelocity are (tau, f) / (omega, v). :func:`swap_halves` is the
one conversion between the two.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ._jit import jit

FloatArray = NDArray[np.float64]


@jit
def skew(v: FloatArray) -> FloatArray:
    """Cross-product matrix r^ of (5): skew(r) @ x == cross(r, x)."""
    S = np.zeros((3, 3))
    S[0, 1], S[0, 2] = -v[2], v[1]
    S[1, 0], S[1, 2] = v[2], -v[0]
    S[2, 0], S[2, 1] = -v[1], v[0]
    return S


@jit
def cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """a x b for 3-vectors."""
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


def swap_halves(x: FloatArray) -> FloatArray:
    """Swap the two 3-blocks of a 6-vector or of the rows of a (6, k) matrix.

    Converts Drake's (tau, f) / (omega, v) into the paper's (f, tau) / (xdot, omega)
    and back (the map is its own inverse).
    """
    return np.concatenate((x[3:6], x[0:3]), axis=0)


@jit
def grasp_block(r_ci: FloatArray) -> FloatArray:
    """Rotated contact map G~_i of (6): [[I, 0], [r_ci^, I]] (6 x 6).

    Maps the wrench F_i = (f_i, tau_i) acting at the end effector point x_i, expressed in
    world, to the equivalent wrench at the CoM, with r_ci = x_i - x_c [m] in world.
    """
    G = np.eye(6)
    G[3:6, 0:3] = skew(r_ci)
    return G


@jit
def rotated_grasp_matrix(p_WC: FloatArray, p_WE: FloatArray) -> FloatArray:
    """Rotated grasp matrix G~ of (7) for end effectors at rows of ``p_WE`` (Psi, 3):
    the blocks :func:`grasp_block` side by side.

    Returns:
        (6, 6 Psi) matrix with sum_i G~_i F_i = total wrench about the CoM ``p_WC``.
    """
    k = p_WE.shape[0]
    G = np.empty((6, 6 * k))
    for i in range(k):
        G[:, 6 * i : 6 * i + 6] = grasp_block(p_WE[i] - p_WC)
    return G


@jit
def shift_wrench(F: FloatArray, p_from_to: FloatArray) -> FloatArray:
    """Re-take a wrench (f, tau) about a point displaced by ``p_from_to`` [m].

    The torque about the new point Q of a wrench given about P is tau - (p_PQ x f).
    """
    out = F.copy()
    out[3:6] -= cross(p_from_to, F[0:3])
    return out


@jit
def block_rotation(R: FloatArray) -> FloatArray:
    """blockdiag(R, R) (6 x 6): rotates both halves of a wrench or twist."""
    B = np.zeros((6, 6))
    B[0:3, 0:3] = R
    B[3:6, 3:6] = R
    return B


# ------------------------------------------------------------------ small products
# The tick's 3-vectors and 3x3 rotations: numba compiles ``@`` to a BLAS call, whose
# overhead is several times the arithmetic at this size (0.18 us against 0.04 us for a
# 3x3 product, measured); these loops compile to the arithmetic alone.


@jit
def mat_vec(A: FloatArray, x: FloatArray) -> FloatArray:
    """A @ x for a small matrix A (m, n) and vector x (n,)."""
    m, n = A.shape
    out = np.zeros(m)
    for i in range(m):
        for j in range(n):
            out[i] += A[i, j] * x[j]
    return out


@jit
def mat_t_vec(A: FloatArray, x: FloatArray) -> FloatArray:
    """A^T @ x for a small matrix A (m, n) and vector x (m,)."""
    m, n = A.shape
    out = np.zeros(n)
    for i in range(m):
        for j in range(n):
            out[j] += A[i, j] * x[i]
    return out


@jit
def mat_mat(A: FloatArray, B: FloatArray) -> FloatArray:
    """A @ B for small matrices A (m, k) and B (k, n)."""
    m, k = A.shape
    n = B.shape[1]
    out = np.zeros((m, n))
    for i in range(m):
        for p in range(k):
            a = A[i, p]
            for j in range(n):
                out[i, j] += a * B[p, j]
    return out
