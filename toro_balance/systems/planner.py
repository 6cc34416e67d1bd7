"""BalancePlanner: references, desired wrenches and the task assignment over time."""

from __future__ import annotations

import bisect
import math
import typing
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import BasicVector, Context

from ..config import PlannerConfig
from ..core.trajectory import min_jerk, sine_with_envelope, waypoint_path
from ..errors import ConfigError
from ..signals import ReferenceLayout
from .leaf import Leaf

G0 = np.array([0.0, 0.0, 9.81])


@dataclass
class InitialPose:
    """What the planner plans around: the robot's initial CoM, hip and end effectors."""

    p_WC: np.ndarray
    quat_WB: np.ndarray  # (w, x, y, z)
    X_WE: list[RigidTransform]
    mass: float


def initial_pose_of(
    plant: MultibodyPlant,
    robot: ModelInstanceIndex | None,
    ee_frames: list[str],
    base_body: str,
) -> InitialPose:
    """CoM, base orientation and end-effector poses of ``robot`` at the plant's default state."""
    ctx = plant.CreateDefaultContext()
    args = () if robot is None else (robot,)
    instances = [robot] if robot is not None else None
    base = plant.GetBodyByName(base_body, *args)
    com = (
        plant.CalcCenterOfMassPositionInWorld(ctx, instances)
        if instances
        else plant.CalcCenterOfMassPositionInWorld(ctx)
    )
    mass = plant.CalcTotalMass(ctx, instances) if instances else plant.CalcTotalMass(ctx)
    return InitialPose(
        p_WC=com,
        quat_WB=base.EvalPoseInWorld(ctx).rotation().ToQuaternion().wxyz(),
        X_WE=[plant.GetFrameByName(f, *args).CalcPoseInWorld(ctx) for f in ee_frames],
        mass=mass,
    )


def static_split(full: np.ndarray, p_WE: np.ndarray, p_WC: np.ndarray) -> np.ndarray:
    """Fractions lambda_i >= 0 (summing to 1) of the weight for the end effectors at
    ``p_WE`` (Psi, 3), each balancing ``full[i]`` in [0, 1], whose weighted mean ground
    position is as close as it can be to the CoM's ``p_WC``: the static equilibrium of
    the forces alone (no contact moments). Two supports: the lever rule, clipped to
    [0, 1]; more: the least-squares fractions with the even split as a tie-break
    (1e-6), over every subset of the supports, the best whose fractions are >= 0.
    Partly balancing end effectors are scaled by ``full``; with nothing balancing, zeros."""
    idx = np.flatnonzero(full > 0.0)
    out = np.zeros(len(full))
    if len(idx) == 0:
        return out
    c = p_WC[:2]
    P = p_WE[idx, :2]
    if len(idx) == 1:
        lam = np.ones(1)
    elif len(idx) == 2:
        e = P[1] - P[0]
        s = float(np.clip((c - P[0]) @ e / max(float(e @ e), 1e-12), 0.0, 1.0))
        lam = np.array([1.0 - s, s])
    else:
        best, lam = np.inf, np.full(len(idx), 1.0 / len(idx))
        n = len(idx)
        for mask in range(1, 1 << n):
            sub = [j for j in range(n) if mask >> j & 1]
            A = np.vstack([P[sub].T, np.sqrt(1e-6) * np.eye(len(sub))])
            b = np.concatenate([c, np.full(len(sub), np.sqrt(1e-6) / n)])
            # min |A l - b|^2 s.t. sum(l) = 1 (KKT).
            K = np.block([[2 * A.T @ A, np.ones((len(sub), 1))], [np.ones((1, len(sub))), 0.0]])
            sol = np.linalg.lstsq(K, np.concatenate([2 * A.T @ b, [1.0]]), rcond=None)[0]
            l_sub = sol[: len(sub)]
            if (l_sub >= -1e-12).all():
                cost = float(np.sum((A @ l_sub - b) ** 2))
                if cost < best:
                    best, lam = cost, np.zeros(n)
                    lam[sub] = np.maximum(l_sub, 0.0)
    weighted = lam * full[idx]
    total = float(weighted.sum())
    out[idx] = weighted / total if total > 1e-12 else full[idx] / float(full[idx].sum())
    return out


def _rotation_segments(
    waypoints: list,
) -> tuple[list[float], list[np.ndarray], list[np.ndarray]]:
    """(times, R at each waypoint (world, relative to the initial; the identity before
    the first), each segment's world rotation vector phi with R_k+1 = exp(phi) R_k) of
    waypoints with ``time`` and ``rotation_W``, for :meth:`BalancePlanner._rotation`."""
    Rs = [np.eye(3)]
    phis = []
    for w in waypoints:
        rv = np.asarray(w.rotation_W, float)
        angle = float(np.linalg.norm(rv))
        R = RotationMatrix(AngleAxis(angle, rv / angle)).matrix() if angle > 0 else np.eye(3)
        aa = RotationMatrix(R @ Rs[-1].T).ToAngleAxis()
        phis.append(aa.angle() * aa.axis())
        Rs.append(R)
    return [float(w.time) for w in waypoints], Rs, phis


class BalancePlanner(Leaf):
    """Time-indexed references for the balancer (CoM waypoints / sinusoid, hip, end
    effectors), desired wrenches F^d, task assignment and contact weights alpha_i.

    All signals are continuous in time: positions follow minimum-jerk segments between
    waypoints (zero velocity and acceleration at each), orientations (the end
    effectors' ``rotation_W``, ``hip_waypoints``) minimum-jerk along each segment's
    geodesic, desired wrenches ramp
    minimum-jerk between wrench waypoints, assignment changes blend minimum-jerk over
    their duration. The default desired wrench distribution F_bal^d splits m g0 evenly
    over the end effectors assigned fully to balancing (the paper's wrench distribution
    task); scheduled wrenches add to it. Contact weights alpha_i (estimator, Table 2):
    equal over the fully balancing end effectors, 0 for the others.

    Touch-downs (``EeSchedule.touchdowns``) are completed by measurement: from a
    touch-down's time the end effector's reference moves along its contact normal (the
    initial contact frame's -z) at the touch-down's speed until the input
    ``contact_loads`` (the measured normal force per end effector [N], declared only
    with touch-downs) passes its force; the periodic update (``period``) records that
    time in the state, the reference stops at the point reached, and the assignment
    blends to the touch-down's ``balance`` from then on.

    .. pydrake_system::

        name: BalancePlanner
        input_ports:
        - com_offset (only with com_offset_input)
        - contact_loads (only with touch-downs)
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
        ee_names: list[str] | None = None,
        com_offset_input: bool = False,
        period: float = 0.001,
    ) -> None:
        super().__init__()
        ee_names = ee_names or [f"ee{i}" for i in range(len(initial.X_WE))]
        if len(ee_names) != len(initial.X_WE):
            raise ConfigError(
                f"planner: {len(ee_names)} end-effector names for {len(initial.X_WE)} poses"
            )
        self._cfg = config
        self._init = initial
        self._w_cache_t: tuple | None = None
        self._w_cache = np.zeros(0)
        self._ee_p0 = np.array([X.translation() for X in initial.X_WE]).reshape(-1, 3)
        self._ee_q0 = np.array([X.rotation().ToQuaternion().wxyz() for X in initial.X_WE])
        self._ee_q0 = self._ee_q0.reshape(-1, 4)
        self._num_ee = len(initial.X_WE)
        self._layout = ReferenceLayout(self._num_ee)
        self._weights = np.asarray(balance_weights, dtype=float).reshape(self._num_ee, 6)
        self._sched: dict[int, tuple] = {}
        # Orientation waypoints per end effector: (times, R at each waypoint (world,
        # relative to the initial: identity before the first), each segment's world
        # rotation vector phi with R_k+1 = exp(phi) R_k), only where one rotates.
        self._rot: dict[int, tuple[list[float], list[np.ndarray], list[np.ndarray]]] = {}
        # (end effector, Touchdown, contact normal in world) in schedule order; the state
        # holds each one's contact time (NaN until the load passes its force).
        self._touchdowns: list[tuple[int, typing.Any, np.ndarray]] = []
        for k, sched in enumerate(config.end_effectors):
            if sched.name not in ee_names:
                raise ConfigError(
                    f"'planner.end_effectors[{k}].name': unknown end effector "
                    f"'{sched.name}' ({', '.join(ee_names)})"
                )
            i = ee_names.index(sched.name)
            wt = np.array([w.time for w in sched.waypoints], float)
            wp = np.array([w.offset_W for w in sched.waypoints], float).reshape(-1, 3)
            ft = np.array([w.time for w in sched.wrenches], float)
            fp = np.array([w.F_W for w in sched.wrenches], float).reshape(-1, 6)
            self._sched[i] = (wt, wp, ft, fp, list(sched.assignment))
            if any(any(w.rotation_W) for w in sched.waypoints):
                self._rot[i] = _rotation_segments(sched.waypoints)
            # The contact normal at the start: the touch-downs approach along -z_E.
            normal = initial.X_WE[i].rotation().matrix()[:, 2]
            self._touchdowns += [(i, td, normal) for td in sched.touchdowns]
        # The hip's orientation waypoints (as the end effectors'), None without any.
        hw = config.hip_waypoints
        self._hip_rot = _rotation_segments(hw) if any(any(w.rotation_W) for w in hw) else None
        self._hip_R0 = RotationMatrix(Quaternion(np.asarray(initial.quat_WB, float)))
        self._ee_R0 = [RotationMatrix(X.rotation()) for X in initial.X_WE]
        wp = config.com_waypoints
        self._wp_times = np.array([w.time for w in wp], dtype=float)
        self._wp_points = np.array([w.offset_W for w in wp], dtype=float).reshape(-1, 3)
        axis = np.asarray(config.com_sine.axis, dtype=float)
        n = np.linalg.norm(axis)
        self._sine_axis = axis / n if n > 0 else axis
        self._static_split = config.desired_wrenches == "static"
        # Optional input ``com_offset`` (3) [m] added to the desired CoM (Meshcat sliders).
        self._offset_in = self.DeclareVectorInputPort("com_offset", 3) if com_offset_input else None
        self._loads_in = None
        self._td_none = np.full(len(self._touchdowns), np.nan)
        if self._touchdowns:
            self._loads_in = self.DeclareVectorInputPort("contact_loads", self._num_ee)
            self._td_state = self.DeclareDiscreteState(self._td_none.copy())
            # Since when each pending touch-down's load has been above its force (NaN: not).
            self._td_above = self.DeclareDiscreteState(self._td_none.copy())
            # When its load first passed a fifth of its force: the first touch, where the
            # surface is (NaN: not yet).
            self._td_first = self.DeclareDiscreteState(self._td_none.copy())
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update_touchdowns)
        # After the last scheduled event every output is constant: computed once then.
        self._static_from = self._last_event_time()
        self._static: dict[str, np.ndarray] = {}
        self._ref_key: bytes | None = None
        self._alpha_key: bytes | None = None  # contact_weights' cache (the assignment)
        self._alpha = np.zeros(0)
        self._ref_base = np.zeros(0)

        # An output that cannot change depends on nothing, so Drake computes it once per
        # context and never again (a Python callback less per tick): the reference when
        # the plan has no scheduled event (standing), the task assignment and the contact
        # weights when no assignment change is scheduled. Otherwise they follow the time.
        def deps(constant: bool) -> set:
            return {self.nothing_ticket() if constant else self.all_sources_ticket()}

        held = not any(changes for *_, changes in self._sched.values()) and not self._touchdowns
        self.DeclareVectorOutputPort(
            "reference",
            self._layout.size,
            self._calc_reference,
            prerequisites_of_calc=deps(self._static_from <= 0.0),
        )
        self.DeclareVectorOutputPort(
            "task_assignment", 6 * self._num_ee, self._calc_tasks, prerequisites_of_calc=deps(held)
        )
        self.DeclareVectorOutputPort(
            "contact_weights", self._num_ee, self._calc_alpha, prerequisites_of_calc=deps(held)
        )

    @property
    def layout(self) -> ReferenceLayout:
        return self._layout

    @property
    def has_touchdowns(self) -> bool:
        """Whether the ``contact_loads`` input exists (and must be connected)."""
        return bool(self._touchdowns)

    def touchdown_times(self, context: Context) -> np.ndarray:
        """Each touch-down's contact time [s] in schedule order (NaN: not yet)."""
        if not self._touchdowns:
            return self._td_none.copy()
        return context.get_discrete_state(self._td_state).get_value().copy()

    def _update_touchdowns(self, context: Context, discrete) -> None:
        """A pending touch-down is made once its end effector's measured load has stayed
        above its ``force`` for ``hold_time`` (an impact's spike, or the F/T's noise in
        the air, is shorter); the contact time is when the load first passed."""
        t = context.get_time()
        tc = context.get_discrete_state(self._td_state).get_value()
        above = context.get_discrete_state(self._td_above).get_value()
        first = context.get_discrete_state(self._td_first).get_value()
        loads = None
        new, new_above, new_first = tc.copy(), above.copy(), first.copy()
        for k, (i, td, _) in enumerate(self._touchdowns):
            if math.isnan(tc[k]) and t >= td.time:
                if loads is None:
                    loads = self._loads_in.Eval(context)
                if math.isnan(first[k]) and loads[i] > 0.2 * td.force:
                    new_first[k] = t
                if not loads[i] > td.force:
                    new_above[k] = math.nan
                    continue
                if math.isnan(above[k]):
                    new_above[k] = t
                if t - new_above[k] >= td.hold_time - 1e-9:
                    new[k] = new_above[k]
        if not np.array_equal(new, tc, equal_nan=True):
            discrete.get_mutable_vector(self._td_state).SetFromVector(new)
        if not np.array_equal(new_above, above, equal_nan=True):
            discrete.get_mutable_vector(self._td_above).SetFromVector(new_above)
        if not np.array_equal(new_first, first, equal_nan=True):
            discrete.get_mutable_vector(self._td_first).SetFromVector(new_first)

    def first_touch_times(self, context: Context) -> np.ndarray:
        """Each touch-down's first touch [s] (its load past a fifth of its force; NaN: not
        yet)."""
        if not self._touchdowns:
            return self._td_none.copy()
        return context.get_discrete_state(self._td_first).get_value().copy()

    def _td(self, context: Context) -> np.ndarray:
        """The touch-downs' contact times then their first touches (2 K), for the
        outputs."""
        if not self._touchdowns:
            return self._td_none
        return np.concatenate([self.touchdown_times(context), self.first_touch_times(context)])

    def _last_event_time(self) -> float:
        """The time after which no output changes (inf with the ``com_offset`` input or
        touch-downs, which wait for a measurement)."""
        if self._offset_in is not None or self._touchdowns:
            return math.inf
        times = [0.0, *self._wp_times, *(w.time for w in self._cfg.hip_waypoints)]
        s = self._cfg.com_sine
        if s.amplitude != 0.0:
            times.append(s.start_time + s.ramp_up + s.hold + s.ramp_down)
        for wt, _, ft, _, changes in self._sched.values():
            times += [*wt, *ft, *(c.time + max(c.duration, 0.0) for c in changes)]
        return float(max(times))

    def _constant(self, name: str, t: float, compute: Callable[[], np.ndarray]) -> np.ndarray:
        """``compute()``, kept once ``t`` is past the last scheduled event."""
        if t < self._static_from:
            return compute()
        hit = self._static.get(name)
        if hit is None:
            hit = self._static[name] = compute()
        return hit

    def com_reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired CoM position, velocity and acceleration [m, m/s, m/s^2] at ``t``."""
        p, v, a = waypoint_path(t, self._wp_times, self._wp_points, self._cfg.com_interpolation)
        s = self._cfg.com_sine
        y, yd, ydd = sine_with_envelope(
            t, s.amplitude, s.frequency, s.start_time, s.ramp_up, s.hold, s.ramp_down
        )
        ax = self._sine_axis
        return self._init.p_WC + p + y * ax, v + yd * ax, a + ydd * ax

    def weights(self, t: float, td: np.ndarray | None = None) -> np.ndarray:
        """Task assignment (Psi, 6) at ``t``: each change blends minimum-jerk (``td``:
        the touch-downs' contact times, NaN for those not made; default none made)."""
        td = self._td_none if td is None else td
        key = (t, td.tobytes())
        if key == self._w_cache_t:  # three outputs ask for the same time each tick
            return self._w_cache.copy()
        w = self._compute_weights(t, td)
        self._w_cache_t, self._w_cache = key, w
        return w.copy()

    def _compute_weights(self, t: float, td: np.ndarray) -> np.ndarray:
        w = self._weights.copy()
        made: dict[int, list[tuple[float, list[float], float]]] = {}
        for k, (i, cfg, _) in enumerate(self._touchdowns):
            if not math.isnan(td[k]):
                made.setdefault(i, []).append((float(td[k]), cfg.balance, cfg.duration))
        for i, (_, _, _, _, changes) in self._sched.items():
            events = sorted(
                [(c.time, c.balance, c.duration) for c in changes] + made.get(i, []),
                key=lambda e: e[0],
            )
            for start, balance, duration in events:
                if t <= start:
                    break
                h = min_jerk((t - start) / duration)[0] if duration > 0 else 1.0
                w[i] = w[i] + h * (np.asarray(balance, float) - w[i])
        return w

    def _calc_reference(self, context: Context, output: BasicVector) -> None:
        t = context.get_time()
        if self._offset_in is None:
            td = self._td(context)
            output.SetFromVector(self._constant("reference", t, lambda: self.reference(t, td)))
            return
        x = self.reference(t, self._td(context))
        r = self._layout.unpack(x)
        r["com_p"][:] += self._offset_in.Eval(context)
        output.SetFromVector(x)

    def reference(self, t: float, td: np.ndarray | None = None) -> np.ndarray:
        """The ``reference`` vector at ``t`` (without the ``com_offset`` input; ``td``
        as for :meth:`weights`)."""
        td = self._td_none if td is None else td
        w = self.weights(t, td)
        key = w.tobytes()
        if key != self._ref_key:  # the parts fixed while the assignment holds
            self._ref_key, self._ref_base = key, self._reference_base(w)
        x = self._ref_base.copy()
        x[0:3], x[3:6], x[6:9] = self.com_reference(t)
        if self._hip_rot is not None:
            R, omega, omega_dot = self._rotation(t, *self._hip_rot)
            r = self._layout.unpack(x)
            r["hip_q"][:] = (RotationMatrix(R) @ self._hip_R0).ToQuaternion().wxyz()
            r["hip_w"][:] = omega
            r["hip_wd"][:] = omega_dot
        if not (self._sched or self._static_split):
            return x
        r = self._layout.unpack(x)
        for i, (wt, wp, _, _, _) in self._sched.items():
            p, v, a = waypoint_path(t, wt, wp, "minimum_jerk")
            r["ee_p"][i] += p
            r["ee_v"][i] = v
            r["ee_a"][i] = a
        for i, rot in self._rot.items():
            R, omega, omega_dot = self._rotation(t, *rot)
            r["ee_q"][i] = (RotationMatrix(R) @ self._ee_R0[i]).ToQuaternion().wxyz()
            r["ee_w"][i] = omega
            r["ee_wd"][i] = omega_dot
        for k, (i, cfg, n) in enumerate(self._touchdowns):
            if t < cfg.time:
                continue
            pending = math.isnan(td[k])
            end = t if pending else float(td[k])
            d = min(cfg.speed * (end - cfg.time), cfg.max_distance)
            if pending:
                if d < cfg.max_distance:
                    r["ee_v"][i] -= cfg.speed * n
            else:
                # The approach pressed on past the surface to make the load: back to where
                # it first touched, minimum-jerk over the blend, while the load moves on.
                K = len(self._touchdowns)
                t_first = float(td[K + k]) if len(td) > K and not math.isnan(td[K + k]) else end
                d_first = min(cfg.speed * (t_first - cfg.time), cfg.max_distance)
                back = max(d - d_first, 0.0)
                h, hd, hdd = (
                    min_jerk((t - end) / cfg.duration) if cfg.duration > 0 else (1.0, 0.0, 0.0)
                )
                T = cfg.duration if cfg.duration > 0 else 1.0
                d -= h * back
                r["ee_v"][i] += hd / T * back * n
                r["ee_a"][i] += hdd / (T * T) * back * n
            r["ee_p"][i] -= d * n
        if self._static_split:
            full = np.clip(np.min(w, axis=1), 0.0, 1.0)
            r["F_d"][:, 0:3] = np.outer(
                static_split(full, r["ee_p"], r["com_p"]), self._init.mass * G0
            )
        for i, (_, _, ft, fp, _) in self._sched.items():
            if len(ft):
                F, _, _ = waypoint_path(t, ft, fp, "minimum_jerk")
                r["F_d"][i] += F
        return x

    @staticmethod
    def _rotation(
        t: float, times: list[float], Rs: list[np.ndarray], phis: list[np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The orientation waypoints' rotation (world, relative to the initial), angular
        velocity and acceleration [rad/s, rad/s^2] at ``t``: minimum-jerk along each
        segment's geodesic, R = exp(h phi) R_k, w = h' phi, wdot = h'' phi."""
        k = bisect.bisect_right(times, t)  # the waypoints at or before t
        if k == len(times):
            return Rs[-1], np.zeros(3), np.zeros(3)
        t0 = times[k - 1] if k > 0 else 0.0
        T = times[k] - t0
        if T <= 0.0:
            return Rs[k], np.zeros(3), np.zeros(3)
        h, dh, ddh = min_jerk((t - t0) / T)
        phi = phis[k]
        angle = float(np.linalg.norm(phi))
        if angle == 0.0:
            return Rs[k], np.zeros(3), np.zeros(3)
        R = RotationMatrix(AngleAxis(h * angle, phi / angle)).matrix() @ Rs[k]
        return R, dh / T * phi, ddh / (T * T) * phi

    def _reference_base(self, w: np.ndarray) -> np.ndarray:
        """The reference without the CoM motion and the scheduled end-effector motions:
        hip and end-effector poses held, and F_bal^d, m g0 split evenly over the end
        effectors that balance fully under the assignment ``w``."""
        x = self._layout.zeros()
        r = self._layout.unpack(x)
        r["hip_q"][:] = self._init.quat_WB
        full = np.clip(np.min(w, axis=1), 0.0, 1.0)  # how fully each one balances
        share = self._init.mass * G0 / max(float(full.sum()), 1e-9)
        r["ee_p"][:] = self._ee_p0
        r["ee_q"][:] = self._ee_q0
        r["F_d"][:, 0:3] = full[:, None] * share
        return x

    def _calc_tasks(self, context: Context, output: BasicVector) -> None:
        t = context.get_time()
        td = self._td(context)
        output.SetFromVector(self._constant("tasks", t, lambda: self.weights(t, td).reshape(-1)))

    def _calc_alpha(self, context: Context, output: BasicVector) -> None:
        t = context.get_time()
        td = self._td(context)
        output.SetFromVector(self._constant("alpha", t, lambda: self.contact_weights(t, td)))

    def contact_weights(self, t: float, td: np.ndarray | None = None) -> np.ndarray:
        """alpha_i at ``t``: equal over the fully balancing end effectors, else 0."""
        w = self.weights(t, td)
        key = w.tobytes()
        if key != self._alpha_key:  # they change only with the assignment
            full = np.clip(np.min(w, axis=1), 0.0, 1.0)
            total = full.sum()
            self._alpha_key, self._alpha = key, full / total if total > 0 else full
        return self._alpha.copy()
