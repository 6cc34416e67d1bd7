"""Layouts of the vector signals exchanged between the planner, estimator and balancer.

Every signal is a flat vector so that it can be logged with Drake's VectorLogSink;
these classes name the slices. Orientations are unit quaternions (w, x, y, z);
twists are (linear, angular) and wrenches (force, torque) as in the paper, all in
the world frame unless stated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ReferenceLayout:
    """The ``reference`` port (BalanceReference) for ``num_ee`` end effectors.

    ``[p_WC, v_WC, a_WC (9) | quat_WB, w_WB, wdot_WB (10) | per end effector:
    p_WE, quat_WE, v_WE, w_WE, a_WE, wdot_WE, F_d (25)]``; ``F_d`` is the desired
    wrench (f, tau) that the environment applies at the end effector, in world.
    """

    num_ee: int

    COM = slice(0, 9)
    HIP = slice(9, 19)
    EE0 = 19
    EE_SIZE = 25

    @property
    def size(self) -> int:
        return self.EE0 + self.EE_SIZE * self.num_ee

    def ee(self, i: int) -> slice:
        s = self.EE0 + self.EE_SIZE * i
        return slice(s, s + self.EE_SIZE)

    def unpack(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Views into ``x``: com_p, com_v, com_a, hip_q, hip_w, hip_wd, and (num_ee, .)
        arrays ee_p, ee_q, ee_v, ee_w, ee_a, ee_wd, F_d."""
        ee = x[self.EE0 :].reshape(self.num_ee, self.EE_SIZE)
        return {
            "com_p": x[0:3],
            "com_v": x[3:6],
            "com_a": x[6:9],
            "hip_q": x[9:13],
            "hip_w": x[13:16],
            "hip_wd": x[16:19],
            "ee_p": ee[:, 0:3],
            "ee_q": ee[:, 3:7],
            "ee_v": ee[:, 7:10],
            "ee_w": ee[:, 10:13],
            "ee_a": ee[:, 13:16],
            "ee_wd": ee[:, 16:19],
            "F_d": ee[:, 19:25],
        }

    def ee_positions(self, x: np.ndarray) -> np.ndarray:
        """(num_ee, 3) view of the desired end-effector positions in ``x``."""
        return x[self.EE0 :].reshape(self.num_ee, self.EE_SIZE)[:, 0:3]

    def zeros(self) -> np.ndarray:
        x = np.zeros(self.size)
        x[9] = 1.0
        for i in range(self.num_ee):
            x[self.ee(i).start + 3] = 1.0
        return x


@dataclass(frozen=True)
class DiagnosticsLayout:
    """The balancer's ``diagnostics`` port.

    ``[qp_status, qp_iterations, qp_solve_time_s, delta_c_norm, delta_int_norm,
    fallback_flag, safe_mode_flag, torque_saturated_count, nan_input_flag, tick_time_s,
    qp_failures_total, torque_clamped_total, contacts_lost, contacts_lost_total,
    contacts_reacquired_total, F_c_des (6)]``. ``qp_status`` 0 = solved, 1 = failed
    (last valid solution reused), 2 = skipped (safe mode); ``contacts_lost`` the number
    of contacts lost now (see ``BalancerConfig.contact_loss_distance``),
    ``contacts_lost_total`` and ``contacts_reacquired_total`` the losses declared and the
    re-acquisitions made since the start (``contact_reacquire_force``); ``tick_time_s``
    the update's wall time with the estimator and the simulated sensors it evaluates.
    """

    NAMES = (
        "qp_status",
        "qp_iterations",
        "qp_solve_time_s",
        "delta_c_norm",
        "delta_int_norm",
        "fallback",
        "safe_mode",
        "torque_saturated",
        "nan_input",
        "tick_time_s",
        "qp_failures_total",
        "torque_clamped_total",
        "contacts_lost",
        "contacts_lost_total",
        "contacts_reacquired_total",
    )
    WC = 15  # start of the desired CoM wrench of (25), 6 entries
    size = 21

    def index(self, name: str) -> int:
        return self.NAMES.index(name)


DIAG = DiagnosticsLayout()
