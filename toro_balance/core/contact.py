"""Rectangle contact model of section 4.1 as linear rows C F <= d (numpy only; the
per-tick functions compiled with numba).

In the local end-effector frame T~_i (z normal to the surface, pointing away from the
environment into the robot; x, y along the rectangle's axes of symmetry) the contact
wrench F~ = (fx, fy, fz, tx, ty, tz) [N, N m], taken about the frame origin, must have

* (30) a minimum normal force:      fz >= f_min
* (31) a four-sided friction pyramid: |fx| <= mu fz, |fy| <= mu fz
* (32)/(34) the CoP inside the rectangle [x_min, x_max] x [y_min, y_max], with
  p_x = -ty / fz and p_y = tx / fz:  x_min fz <= -ty <= x_max fz, y_min fz <= tx <= y_max fz;
* an extension of the paper: the yaw-moment rows of the rectangle's contact wrench
  cone (Caron, Pham, Nakamura, ICRA 2015, for four corner contacts with friction mu
  and half-sizes X, Y about the rectangle's centre c; wrench taken about c):
  tau_min <= tz <= tau_max with
  tau_max = mu (X + Y) fz - |Y fx + mu tx| - |X fy + mu ty| and
  tau_min = -mu (X + Y) fz + |Y fx - mu tx| + |X fy - mu ty| (8 linear rows). Without them
  the QP may put a yaw moment on a lightly loaded foot whose CoP sits at a corner,
  and the foot pivots about that corner (seen in simulation under lateral pushes).
  ``torsion=False`` leaves the rows unbounded.

Rows can be relaxed continuously (``activation`` < 1) for end effectors that are only
partly assigned to balancing, so a task-assignment change never jumps the QP.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ._jit import jit
from .spatial import block_rotation

FloatArray = NDArray[np.float64]

ROWS_PER_CONTACT = 17
ROW_NAMES = (
    "min_force",
    "friction_+x",
    "friction_-x",
    "friction_+y",
    "friction_-y",
    "cop_y_max",
    "cop_y_min",
    "cop_x_max",
    "cop_x_min",
    *(f"yaw_max_{a}{b}" for a in "+-" for b in "+-"),
    *(f"yaw_min_{a}{b}" for a in "+-" for b in "+-"),
)


def contact_rows_local(
    f_min: float,
    mu: float,
    cop_x: tuple[float, float],
    cop_y: tuple[float, float],
    torsion: bool = True,
) -> tuple[FloatArray, FloatArray]:
    """(C, d) with C F~ <= d for the rectangle contact, in the local frame.

    Args:
        f_min: minimum normal force [N] (30).
        mu: friction pyramid coefficient (31).
        cop_x, cop_y: (min, max) extent of the rectangle [m] (32).
        torsion: include the torsional friction rows (module docstring).

    Returns:
        C (17, 6) and d (17,), rows named by ``ROW_NAMES``.
    """
    (x0, x1), (y0, y1) = cop_x, cop_y
    C = np.zeros((ROWS_PER_CONTACT, 6))
    C[0:9] = np.array(
        [
            [0, 0, -1, 0, 0, 0],
            [1, 0, -mu, 0, 0, 0],
            [-1, 0, -mu, 0, 0, 0],
            [0, 1, -mu, 0, 0, 0],
            [0, -1, -mu, 0, 0, 0],
            [0, 0, -y1, 1, 0, 0],  # tx <= y_max fz
            [0, 0, y0, -1, 0, 0],  # tx >= y_min fz
            [0, 0, -x1, 0, -1, 0],  # -ty <= x_max fz
            [0, 0, x0, 0, 1, 0],  # -ty >= x_min fz
        ]
    )
    # Yaw rows in the wrench about the centre c: (f, t - c x f) = S F~.
    X, Y = 0.5 * (x1 - x0), 0.5 * (y1 - y0)
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    S = np.eye(6)
    S[3:6, 0:3] = -np.array([[0.0, 0.0, cy], [0.0, 0.0, -cx], [-cy, cx, 0.0]])  # -skew(c)
    k = 9
    for a in (1.0, -1.0):
        for b in (1.0, -1.0):
            # tz + a (Y fx + mu tx) + b (X fy + mu ty) - mu (X + Y) fz <= 0
            C[k] = np.array([a * Y, b * X, -mu * (X + Y), a * mu, b * mu, 1.0]) @ S
            # -tz + a (Y fx - mu tx) + b (X fy - mu ty) - mu (X + Y) fz <= 0
            C[k + 4] = np.array([a * Y, b * X, -mu * (X + Y), -a * mu, -b * mu, -1.0]) @ S
            k += 1
    d = np.zeros(ROWS_PER_CONTACT)
    d[0] = -f_min
    if not torsion:
        d[9:17] = np.inf
    return C, d


def relax(
    d: FloatArray,
    f_min: FloatArray | float,
    normal: FloatArray | float,
    tangential: FloatArray | float,
    rotational: FloatArray | float,
    force_slack: float,
    torque_slack: float,
) -> FloatArray:
    """Bounds of the rows of :func:`contact_rows_local` for activations in [0, 1].

    Activation 1 is the contact model, 0 removes the rows in practice (pushed out by
    the slack, [N] for (30)-(31), [N m] for (32) and the yaw rows). In between, the first
    half of a blend pulls the slack in and the second half ramps the minimum normal
    force from 0 to f_min, so the bound that can be active moves slowly through the
    whole blend (a continuous assignment change never jumps the commanded wrench).

    ``d`` is (17,) for one contact or (k, 17) for k, with ``f_min`` and the activations
    scalars or (k,) arrays (:func:`relax_rows` does the work).
    """
    rows = np.atleast_2d(np.asarray(d, dtype=np.float64))
    k = rows.shape[0]

    def per_contact(a: FloatArray | float) -> FloatArray:
        return np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=np.float64), (k,)))

    out = relax_rows(
        np.ascontiguousarray(rows),
        per_contact(f_min),
        per_contact(normal),
        per_contact(tangential),
        per_contact(rotational),
        float(force_slack),
        float(torque_slack),
    )
    return out.reshape(np.shape(d))


@jit
def relax_rows(
    d: FloatArray,
    f_min: FloatArray,
    normal: FloatArray,
    tangential: FloatArray,
    rotational: FloatArray,
    force_slack: float,
    torque_slack: float,
) -> FloatArray:
    """:func:`relax` for k contacts: ``d`` (k, 17), the rest (k,)."""
    out = d.copy()
    for i in range(d.shape[0]):
        out[i, 0] = -f_min[i] * max(0.0, 2.0 * normal[i] - 1.0)
        out[i, 0] += force_slack * max(0.0, 1.0 - 2.0 * normal[i])
        out[i, 1:5] += force_slack * max(0.0, 1.0 - 2.0 * tangential[i])
        out[i, 5:] += torque_slack * max(0.0, 1.0 - 2.0 * rotational[i])
    return out


def rows_in_world(C_local: FloatArray, R_WE: FloatArray) -> FloatArray:
    """Rotate contact rows into the QP's (world) frame: F~ = blockdiag(R^T, R^T) F_W."""
    return C_local @ block_rotation(R_WE.T)


def cop_local(F_local: FloatArray) -> FloatArray:
    """Centre of pressure (p_x, p_y) [m] of a local wrench about the frame origin (34)."""
    fz = F_local[2]
    return np.array([-F_local[4] / fz, F_local[3] / fz])


def convex_hull_2d(points: FloatArray) -> FloatArray:
    """Counter-clockwise convex hull of (n, 2) points (Andrew's monotone chain)."""
    pts = sorted({(float(x), float(y)) for x, y in np.asarray(points, dtype=np.float64)})
    if len(pts) <= 2:
        return np.array(pts)

    def turn(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and turn(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and turn(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def closest_point_in_polygon(p: FloatArray, hull: FloatArray) -> FloatArray:
    """``p`` (2,) if it lies in the convex polygon ``hull`` (ccw, from
    :func:`convex_hull_2d`), else the closest point of its boundary."""
    p = np.asarray(p, dtype=np.float64)
    n = len(hull)
    if n == 0:
        raise ValueError("closest_point_in_polygon: empty polygon")
    if n == 1:
        return np.array(hull[0], dtype=np.float64)
    inside = n >= 3
    best, best_d = np.array(hull[0], dtype=np.float64), np.inf
    for i in range(n):
        a, b = hull[i], hull[(i + 1) % n]
        e = b - a
        if n >= 3 and e[0] * (p[1] - a[1]) - e[1] * (p[0] - a[0]) < 0:
            inside = False  # right of a ccw edge
        s = float(np.clip((p - a) @ e / max(float(e @ e), 1e-300), 0.0, 1.0))
        q = a + s * e
        d = float((p - q) @ (p - q))
        if d < best_d:
            best, best_d = q, d
    return p.copy() if inside else best


def support_polygon(
    p_WE: FloatArray,
    R_WE: FloatArray,
    cop_x: list[tuple[float, float]],
    cop_y: list[tuple[float, float]],
    margin: float = 0.0,
) -> FloatArray:
    """Horizontal support polygon (ccw hull, world x-y) of rectangle contacts, each
    shrunk by ``margin`` [m] on every side (collapsing to its centre line if smaller)."""
    corners = []
    for p, R, (x0, x1), (y0, y1) in zip(p_WE, R_WE, cop_x, cop_y, strict=True):
        cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        hx, hy = max(0.5 * (x1 - x0) - margin, 0.0), max(0.5 * (y1 - y0) - margin, 0.0)
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                corners.append((p + R @ np.array([cx + sx * hx, cy + sy * hy, 0.0]))[0:2])
    return convex_hull_2d(np.array(corners))


def newly_lost(
    candidates: NDArray[np.bool_],
    drift: FloatArray,
    supports: NDArray[np.bool_],
) -> NDArray[np.bool_]:
    """Which of the ``candidates`` (balancing contacts past the loss threshold, not yet
    lost) to declare lost, so that at least one of the remaining ``supports`` (balancing
    contacts, not lost, able to carry the weight: vertical normal) stays.

    If every remaining support is a candidate, the one with the smallest ``drift`` stays:
    when all supports appear to move together the estimate itself has drifted (e.g. the
    stance sole rolling under a push), and dropping every support would leave the
    controller nothing to balance on.
    """
    out = np.asarray(candidates, dtype=bool).copy()
    sup = np.asarray(supports, dtype=bool)
    if sup.any() and not (sup & ~out).any():
        keep = np.flatnonzero(sup)[np.argmin(np.asarray(drift, dtype=float)[sup])]
        out[keep] = False
    return out
