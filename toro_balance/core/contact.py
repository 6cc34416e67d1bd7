"""Rectangle contact model of section 4.1 as linear rows C F <= d (numpy only).

In the local end-effector frame T~_i (z normal to the surface, pointing away from the
environment into the robot; x, y along the rectangle's axes of symmetry) the contact
wrench F~ = (fx, fy, fz, tx, ty, tz) [N, N m], taken about the frame origin, must have

* (30) a minimum normal force:      fz >= f_min
* (31) a four-sided friction pyramid: |fx| <= mu fz, |fy| <= mu fz
* (32)/(34) the CoP inside the rectangle [x_min, x_max] x [y_min, y_max], with
  p_x = -ty / fz and p_y = tx / fz:  x_min fz <= -ty <= x_max fz, y_min fz <= tx <= y_max fz.

Rows can be relaxed continuously (``activation`` < 1) for end effectors that are only
partly assigned to balancing, so a task-assignment change never jumps the QP.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .spatial import block_rotation

FloatArray = NDArray[np.float64]

ROWS_PER_CONTACT = 9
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
)


def contact_rows_local(
    f_min: float,
    mu: float,
    cop_x: tuple[float, float],
    cop_y: tuple[float, float],
) -> tuple[FloatArray, FloatArray]:
    """(C, d) with C F~ <= d for the rectangle contact, in the local frame.

    Args:
        f_min: minimum normal force [N] (30).
        mu: friction pyramid coefficient (31).
        cop_x, cop_y: (min, max) extent of the rectangle [m] (32).

    Returns:
        C (9, 6) and d (9,), rows named by ``ROW_NAMES``.
    """
    (x0, x1), (y0, y1) = cop_x, cop_y
    C = np.array(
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
        ],
        dtype=np.float64,
    )
    d = np.zeros(ROWS_PER_CONTACT)
    d[0] = -f_min
    return C, d


def relax(
    d: FloatArray,
    normal: float,
    tangential: float,
    rotational: float,
    force_slack: float,
    torque_slack: float,
) -> FloatArray:
    """Relax the bounds of rows from :func:`contact_rows_local` by activation in [0, 1].

    With activation 1 the rows are the contact model; with 0 they are pushed out by the
    slack ([N] for the force rows (30)-(31), [N m] for the CoP rows (32)), which removes
    them in practice while staying continuous in the activation.
    """
    out = d.copy()
    out[0] += (1.0 - normal) * force_slack
    out[1:5] += (1.0 - tangential) * force_slack
    out[5:9] += (1.0 - rotational) * torque_slack
    return out


def rows_in_world(C_local: FloatArray, R_WE: FloatArray) -> FloatArray:
    """Rotate contact rows into the QP's (world) frame: F~ = blockdiag(R^T, R^T) F_W."""
    return C_local @ block_rotation(R_WE.T)


def cop_local(F_local: FloatArray) -> FloatArray:
    """Centre of pressure (p_x, p_y) [m] of a local wrench about the frame origin (34)."""
    fz = F_local[2]
    return np.array([-F_local[4] / fz, F_local[3] / fz])
