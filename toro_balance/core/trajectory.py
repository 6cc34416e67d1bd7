"""Smooth scalar profiles used by the planner (numpy only).

Minimum-jerk segments have zero velocity and acceleration at both ends, so a
reference built from them has a continuous acceleration (no spikes at waypoints).
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def min_jerk(s: float) -> tuple[float, float, float]:
    """Minimum-jerk blend h(s) = 10 s^3 - 15 s^4 + 6 s^5 on s in [0, 1], clamped.

    Returns:
        (h, dh/ds, d2h/ds2).
    """
    if s <= 0.0:
        return 0.0, 0.0, 0.0
    if s >= 1.0:
        return 1.0, 0.0, 0.0
    s2 = s * s
    h = s2 * s * (10.0 - 15.0 * s + 6.0 * s2)
    dh = 30.0 * s2 * (1.0 - s) ** 2
    ddh = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s)
    return h, dh, ddh


def waypoint_path(
    t: float, times: FloatArray, points: FloatArray, interpolation: str
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Position, velocity and acceleration of a waypoint path at time ``t``.

    Args:
        t: time [s].
        times: (N,) increasing waypoint times [s]; before the first the path is zero.
        points: (N, 3) waypoint values (e.g. CoM offsets [m]).
        interpolation: "minimum_jerk" (rest-to-rest segments ending at each waypoint
            time, starting at the previous waypoint's time) or "step" (jump at each time).
    """
    dim = points.shape[1] if points.ndim == 2 else 3
    ts = [float(ti) for ti in times]  # (plain floats: the segment's arithmetic is scalar)
    k = bisect.bisect_right(ts, t)  # the waypoints at or before t; t < ts[k]
    prev_p = points[k - 1] if k > 0 else np.zeros(dim)
    if k == len(ts) or interpolation == "step":
        return np.array(prev_p, dtype=np.float64), np.zeros(dim), np.zeros(dim)
    prev_t = ts[k - 1] if k > 0 else 0.0
    T = ts[k] - prev_t
    if T <= 0.0:
        return np.array(prev_p, dtype=np.float64), np.zeros(dim), np.zeros(dim)
    h, dh, ddh = min_jerk((t - prev_t) / T)
    d = points[k] - prev_p
    return prev_p + h * d, dh / T * d, ddh / (T * T) * d


def sine_with_envelope(
    t: float,
    amplitude: float,
    frequency: float,
    start: float,
    ramp_up: float,
    hold: float,
    ramp_down: float,
) -> tuple[float, float, float]:
    """y(t) = A env(t) sin(w (t - start)) with a minimum-jerk envelope (section 5.3).

    The envelope rises 0 -> 1 over ``ramp_up`` s, holds ``hold`` s and falls over
    ``ramp_down`` s. Returns (y, ydot, yddot) with exact derivatives.
    """
    tau = t - start
    total = ramp_up + hold + ramp_down
    if amplitude == 0.0 or tau <= 0.0 or tau >= total:
        return 0.0, 0.0, 0.0
    if tau < ramp_up:
        e, de, dde = min_jerk(tau / ramp_up)
        de, dde = de / ramp_up, dde / ramp_up**2
    elif tau < ramp_up + hold:
        e, de, dde = 1.0, 0.0, 0.0
    else:
        h, dh, ddh = min_jerk((tau - ramp_up - hold) / ramp_down)
        e, de, dde = 1.0 - h, -dh / ramp_down, -ddh / ramp_down**2
    w = 2.0 * math.pi * frequency
    s, c = math.sin(w * tau), math.cos(w * tau)
    y = amplitude * e * s
    yd = amplitude * (de * s + e * w * c)
    ydd = amplitude * (dde * s + 2.0 * de * w * c - e * w * w * s)
    return y, yd, ydd
