"""Gains a robot can take: the discrete-time limit of the null-space joint PD (39), and
a working :class:`BalancerConfig` derived from a plant the project has never seen.

The discrete-time model (one joint of inertia ``I``, the balancer's period ``dt``): the
balancer's torque ``tau_k = -K q_k - D qdot_k`` is computed at a tick from the state of
that tick and acts on the plant during the next step (Drake updates every discrete
state of one instant from the same old state, so the plant steps with the previous
tick's output: one period of delay); the plant integrates semi-implicitly,
``qdot_{k+1} = qdot_k + dt tau / I``, ``q_{k+1} = q_k + dt qdot_{k+1}``. With
``alpha = K dt^2 / I`` and ``beta = D dt / I`` the characteristic polynomial is
``z^3 - 2 z^2 + (1 + alpha + beta) z - beta``; Jury's test gives it all roots inside
the unit circle iff ``0 < beta < 1`` and ``alpha < beta (1 - beta)``, i.e.

    K < I / (4 dt^2)   and   D_min(K) < D < D_max(K),
    D_min/max = (I / dt) (1 -/+ sqrt(1 - 4 K dt^2 / I)) / 2.

(``K = 0``: ``0 <= D < I / dt``, the position then drifts but does not grow.) The
joint inertia used is the diagonal entry ``M_jj`` of the mass matrix at the model's
default state: what the joint moves with every other degree of freedom held, which for
a distal joint (a wrist, an ankle of a lifted foot) is the light limb beyond it.
"""

from __future__ import annotations

import math

import numpy as np


def pd_damping_range(K: float, inertia: float, dt: float) -> tuple[float, float] | None:
    """(D_min, D_max) of the damping that keeps a joint PD with stiffness ``K`` stable at
    period ``dt`` on a joint of ``inertia`` (module docstring); None when no damping
    does (``K >= I / (4 dt^2)``)."""
    alpha = K * dt * dt / inertia
    if alpha >= 0.25:
        return None
    r = math.sqrt(1.0 - 4.0 * alpha)
    scale = inertia / dt
    return 0.5 * scale * (1.0 - r), 0.5 * scale * (1.0 + r)


def pd_stable(K: float, D: float, inertia: float, dt: float) -> bool:
    """Whether the joint PD (K, D) is stable at period ``dt`` (module docstring)."""
    if K == 0.0:
        return 0.0 <= D < inertia / dt
    rng = pd_damping_range(K, inertia, dt)
    return rng is not None and rng[0] < D < rng[1]


def joint_inertias(M: np.ndarray, joint_v: np.ndarray) -> np.ndarray:
    """The diagonal of the mass matrix ``M`` at the velocity indices ``joint_v``."""
    return np.ascontiguousarray(np.diag(M)[joint_v])


def null_gain_problem(K: float, D: float, inertia: float, dt: float) -> str:
    """'' when the joint PD (K, D) is stable (module docstring), else what is wrong and
    the limit, in one phrase."""
    if pd_stable(K, D, inertia, dt):
        return ""
    k_max = inertia / (4.0 * dt * dt)
    if K >= k_max:
        return f"K_null {K:g} is at or above the discrete-time limit {k_max:.3g} N m/rad"
    if K == 0.0:
        return f"D_null {D:g} is at or above the discrete-time limit {inertia / dt:.3g} N m s/rad"
    lo, hi = pd_damping_range(K, inertia, dt)  # type: ignore[misc]
    if D >= hi:
        return (
            f"D_null {D:g} is at or above the discrete-time limit {hi:.3g} N m s/rad "
            f"(with K_null {K:g})"
        )
    return (
        f"D_null {D:g} is at or below the {lo:.3g} N m s/rad the one-period delay needs "
        f"with K_null {K:g}"
    )
