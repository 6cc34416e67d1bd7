"""Torque mapping (35), damped pseudo-inverse (36) and null-space control (37)-(39)
(numpy only, compiled with numba; the factorizations are LAPACK's)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ._jit import jit

FloatArray = NDArray[np.float64]


@jit
def damped_pinv(J: FloatArray, rho: float) -> FloatArray:
    """J^+ = (J^T J + rho^2 I)^-1 J^T of (36), computed as J^T (J J^T + rho^2 I)^-1
    (the same matrix; the smaller system when J is wide)."""
    m, n = J.shape
    if m <= n:
        out = J.T @ np.linalg.solve(J @ J.T + rho * rho * np.eye(m), np.eye(m))
    else:
        out = np.linalg.solve(J.T @ J + rho * rho * np.eye(n), np.ascontiguousarray(J.T))
    return np.asarray(out, dtype=np.float64)


@jit
def torque_mapping(J: FloatArray, ff: FloatArray, F_opt: FloatArray) -> FloatArray:
    """tau = J^T (ff - F^opt) of (35), ff = Lambda_2 vdot_d + mu_2 v_d [N m]."""
    return J.T @ (ff - F_opt)


@jit
def dynamically_consistent_pinv_T(J: FloatArray, M22: FloatArray, rho: float = 0.0) -> FloatArray:
    """(J^T)^+ = (J M22^-1 J^T)^-1 J M22^-1 of (38), damped by rho^2 I for robustness."""
    Minv_JT = np.linalg.solve(M22, np.ascontiguousarray(J.T))  # M22^-1 J^T
    Lam = J @ Minv_JT + rho * rho * np.eye(J.shape[0])
    return np.asarray(np.linalg.solve(Lam, np.ascontiguousarray(Minv_JT.T)), dtype=np.float64)


@jit
def null_space_projector(J: FloatArray, M22: FloatArray, rho: float = 0.0) -> FloatArray:
    """N = I - J^T (J^T)^+ of (37): projects joint torques into the null space of the task."""
    n = J.shape[1]
    return np.eye(n) - J.T @ dynamically_consistent_pinv_T(J, M22, rho)


@jit
def null_space_pd(
    q: FloatArray, q0: FloatArray, qdot: FloatArray, K: FloatArray, D: FloatArray
) -> FloatArray:
    """tau_Null^imp = -K (q - q0) - D qdot of (39), diagonal gains (n,)."""
    return -K * (q - q0) - D * qdot


@jit
def null_space_torque(
    J: FloatArray, M22: FloatArray, tau0: FloatArray, rho: float = 0.0
) -> FloatArray:
    """N tau0 of (37) without forming N: tau0 - J^T (J M22^-1 J^T + rho^2 I)^-1 J M22^-1 tau0
    (equals ``null_space_projector(J, M22, rho) @ tau0``)."""
    m, n = J.shape
    rhs = np.empty((n, m + 1))
    rhs[:, :m] = J.T
    rhs[:, m] = tau0
    y = np.linalg.solve(M22, rhs)  # M22^-1 [J^T, tau0]
    Lam = J @ np.ascontiguousarray(y[:, :m])
    for i in range(m):
        Lam[i, i] += rho * rho
    return tau0 - J.T @ np.linalg.solve(Lam, J @ np.ascontiguousarray(y[:, m]))
