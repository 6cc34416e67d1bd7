"""BalancePlanner: references, desired wrenches and the task assignment over time."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from ..config import PlannerConfig
from ..core.trajectory import sine_with_envelope, waypoint_path
from ..signals import ReferenceLayout

G0 = np.array([0.0, 0.0, 9.81])


@dataclass
class InitialPose:
    """What the planner plans around: the robot's initial CoM, hip and end effectors."""

    p_WC: np.ndarray
    quat_WB: np.ndarray  # (w, x, y, z)
    X_WE: list[RigidTransform]
    mass: float


class BalancePlanner(LeafSystem):
    """Time-indexed references for the balancer (CoM waypoints / sinusoid, hip, end
    effectors), desired wrenches F^d, task assignment and contact weights alpha_i.

    The default desired wrench distribution F_bal^d splits m g0 evenly over the end
    effectors assigned fully to balancing (the paper's wrench distribution task).

    .. pydrake_system::

        name: BalancePlanner
        output_ports:
        - reference
        - task_assignment
        - contact_weights
    """

    def __init__(
        self,
        config: PlannerConfig,
        initial: InitialPose,
        balance_weights: list[list[float]],
    ) -> None:
        super().__init__()
        self._cfg = config
        self._init = initial
        self._num_ee = len(initial.X_WE)
        self._layout = ReferenceLayout(self._num_ee)
        self._weights = np.asarray(balance_weights, dtype=float).reshape(self._num_ee, 6)
        wp = config.com_waypoints
        self._wp_times = np.array([w.time for w in wp], dtype=float)
        self._wp_points = np.array([w.offset_W for w in wp], dtype=float).reshape(-1, 3)
        axis = np.asarray(config.com_sine.axis, dtype=float)
        n = np.linalg.norm(axis)
        self._sine_axis = axis / n if n > 0 else axis
        self.DeclareVectorOutputPort("reference", self._layout.size, self._calc_reference)
        self.DeclareVectorOutputPort("task_assignment", 6 * self._num_ee, self._calc_tasks)
        self.DeclareVectorOutputPort("contact_weights", self._num_ee, self._calc_alpha)

    @property
    def layout(self) -> ReferenceLayout:
        return self._layout

    def com_reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired CoM position, velocity and acceleration [m, m/s, m/s^2] at ``t``."""
        p, v, a = waypoint_path(t, self._wp_times, self._wp_points, self._cfg.com_interpolation)
        s = self._cfg.com_sine
        y, yd, ydd = sine_with_envelope(
            t, s.amplitude, s.frequency, s.start_time, s.ramp_up, s.hold, s.ramp_down
        )
        ax = self._sine_axis
        return self._init.p_WC + p + y * ax, v + yd * ax, a + ydd * ax

    def _calc_reference(self, context: Context, output: BasicVector) -> None:
        t = context.get_time()
        x = self._layout.zeros()
        r = self._layout.unpack(x)
        r["com_p"][:], r["com_v"][:], r["com_a"][:] = self.com_reference(t)
        r["hip_q"][:] = self._init.quat_WB
        full = np.all(self._weights >= 1.0, axis=1)
        share = self._init.mass * G0 / max(int(full.sum()), 1)
        for i, X in enumerate(self._init.X_WE):
            r["ee_p"][i] = X.translation()
            r["ee_q"][i] = X.rotation().ToQuaternion().wxyz()
            if full[i]:
                r["F_d"][i, 0:3] = share
        output.SetFromVector(x)

    def _calc_tasks(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._weights.reshape(-1))

    def _calc_alpha(self, context: Context, output: BasicVector) -> None:
        full = np.all(self._weights >= 1.0, axis=1).astype(float)
        total = full.sum()
        output.SetFromVector(full / total if total > 0 else full)
