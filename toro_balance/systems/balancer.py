"""MultiContactBalancer: the paper's controller as a Drake LeafSystem."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import (
    Context,
    DiagramBuilder,
    DiscreteValues,
    EventStatus,
    InputPort,
    OutputPort,
)

from ..balancing import BalancerAlgorithm, TickOutput
from ..config import BalancerConfig, ConfigError, PlannerConfig, validate_balancer
from ..core.contact import closest_point_in_polygon, newly_lost, support_polygon
from ..core.rotation import quats_to_matrices
from ..core.trajectory import min_jerk
from ..loading import robot_instance
from ..robot import RobotModel
from ..signals import DIAG, ReferenceLayout
from .leaf import SUCCEEDED, Leaf
from .planner import BalancePlanner, initial_pose_of

# Diagnostics indices, looked up once.
_QP_STATUS, _QP_ITER, _QP_TIME = (
    DIAG.index(n) for n in ("qp_status", "qp_iterations", "qp_solve_time_s")
)
_DC, _DI, _FALLBACK = (DIAG.index(n) for n in ("delta_c_norm", "delta_int_norm", "fallback"))
_SAFE, _SAT, _NAN = (DIAG.index(n) for n in ("safe_mode", "torque_saturated", "nan_input"))
_TICK, _FAILS, _CLAMPED = (
    DIAG.index(n) for n in ("tick_time_s", "qp_failures_total", "torque_clamped_total")
)
_LOST, _LOST_TOTAL, _REACQ_TOTAL = (
    DIAG.index(n) for n in ("contacts_lost", "contacts_lost_total", "contacts_reacquired_total")
)
# The re-acquisition state per end effector: press start, load above since, re-acquired
# at (NaN: none), anchor offset (3), reference return (3), assignment when re-acquired (6).
_RQ = 15
# The tick's results are written as one slice of the diagnostics: in this order.
_TICK_ROWS = (_QP_STATUS, _QP_ITER, _QP_TIME, _DC, _DI, _FALLBACK, _SAFE, _SAT)
assert _TICK_ROWS == tuple(range(_QP_STATUS, _SAT + 1)), "the diagnostics layout moved"


class MultiContactBalancer(Leaf):
    """Passivity-based multi-contact balancing (Henze, Roa, Ott 2016, sections 3, 4.1).

    A periodic discrete update at ``config.control_period`` computes the joint torques;
    the outputs are held between ticks, like the hardware's 1 kHz loop. The controller
    evaluates its own plant context (``plant`` is the controller's model, which may
    differ from the simulated one), filled from ``estimated_state``.

    Memory (warm start / last valid solution, blended task weights, failure counters)
    lives in the Context's discrete state.

    Safe behaviour: a failed QP reuses the last valid solution (``fallback`` flag); after
    ``max_failed_solves`` failures in a row, or at once on a non-finite input, the safe
    mode outputs the last valid torques decaying with ``safe_mode_decay`` plus joint
    damping (``safe_mode`` / ``nan_input`` flags); control resumes with the next valid
    tick. Outputs are never NaN.
    Torques are clamped to the actuator limits (``torque_saturated`` counts the joints);
    ``torque_limit_excess`` holds, per joint in the paper's order (``model.joint_names()``),
    the number of ticks whose commanded torque exceeded its limit before the clamp and
    the largest excess [N m] (n counts, then n excesses).
    Contact supervision (``contact_loss_distance`` > 0): a balancing contact whose frame
    leaves its reference by more than that is declared lost (latched, ``contacts_lost``):
    it blends to interaction within ``contact_loss_blend_time`` (its (28) weighted
    ``free_weight`` as it goes), its F^d is dropped, the QP keeps its wrench at the
    impedance's (as for the end effectors marked ``free``), and the CoM reference holds: at the planner's if the
    remaining feet's CoP rectangles carry it, else at the CoM's x-y moved into them shrunk
    by ``contact_loss_polygon_margin``. ``contact_lost`` outputs the flags (for the
    estimator).
    Re-acquisition (``contact_reacquire_force`` > 0, the optional input ``contact_loads``
    connected: the measured normal load per end effector [N], NaN where not measured): a
    lost contact back within ``contact_loss_distance`` of its contact surface (the plane
    through its reference position, normal to the reference orientation's z) and flat on
    it (``contact_reacquire_tilt``) has its reference pressed into the surface along that
    normal (``contact_reacquire_speed``, at most ``contact_reacquire_depth``) until its
    load has stayed above ``contact_reacquire_force`` for ``contact_reacquire_hold_time``;
    then its flag clears (the estimator captures its pose again), its reference returns
    to the landed position (kept from then on as an offset to the planner's), and its
    assignment and F^d blend back minimum-jerk over ``contact_reacquire_blend_time``, its
    load moving with the blend (``BalancerAlgorithm._stages``, as for a free end
    effector's touch-down).
    Once no contact is lost, the CoM reference returns from the hold point to the
    planner's over the same time.

    .. pydrake_system::

        name: MultiContactBalancer
        input_ports:
        - estimated_state
        - reference
        - task_assignment
        - contact_loads (optional)
        output_ports:
        - actuation
        - contact_wrench_command
        - diagnostics
        - contact_lost
        - torque_limit_excess
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        config: BalancerConfig,
        model_instance: ModelInstanceIndex | None = None,
    ) -> None:
        super().__init__()
        validate_balancer(config)
        try:
            self._model = RobotModel(
                plant, [e.frame for e in config.end_effectors], config.base_body, model_instance
            )
            self._alg = BalancerAlgorithm(self._model, config)
        except ValueError as e:
            raise ConfigError(f"balancer: {e}") from None  # (the key in quotes, if any)
        weight = self._model.mass * 9.81
        f_min_total = sum(e.f_min for e in config.end_effectors if min(e.balance) >= 1.0)
        if f_min_total >= weight:
            raise ConfigError(
                f"balancer: the balancing end effectors' f_min add up to {f_min_total:.0f} N, "
                f"not below the robot's weight {weight:.0f} N"
            )
        self._cfg = config
        n_ee = self._model.num_ee
        # The supports: end effectors that balance fully by default (the feet).
        self._support = np.array([min(e.balance) >= 1.0 for e in config.end_effectors])
        self._n_ee = n_ee
        self._layout = ReferenceLayout(n_ee)
        # Where the desired end-effector positions sit in the reference (x, y, z each).
        self._ee_p_rows = self._layout.ee_positions(np.arange(self._layout.size)).ravel()
        nx = plant.num_positions() + plant.num_velocities()
        self._nx = nx
        self._state_in = self.DeclareVectorInputPort("estimated_state", nx)
        self._ref_in = self.DeclareVectorInputPort("reference", self._layout.size)
        self._task_in = self.DeclareVectorInputPort("task_assignment", 6 * n_ee)
        # Optional: the measured normal load per end effector [N], for re-acquisition.
        self._loads_in = self.DeclareVectorInputPort("contact_loads", n_ee)
        nu = self._model.nu
        self._u = self.DeclareDiscreteState(nu)
        self._F = self.DeclareDiscreteState(6 * n_ee)
        self._diag = self.DeclareDiscreteState(DIAG.size)
        # memory: F_last_valid (6 Psi) | weights (6 Psi) | fail streak | initialized |
        # time the current fault began (-1: none) | last valid actuation (nu) |
        # CoM hold active | CoM hold point x, y
        self._L0 = 12 * n_ee + 3 + nu
        mem0 = np.zeros(self._L0 + 3)
        mem0[12 * n_ee + 2] = -1.0
        self._mem = self.DeclareDiscreteState(mem0)
        # The contact supervision's lost flags (1 per end effector, latched).
        self._lost = self.DeclareDiscreteState(n_ee)
        # Re-acquisition (_RQ per end effector), then the CoM hold's release time (NaN:
        # not released).
        rq0 = np.full(_RQ * n_ee + 1, np.nan)
        for i in range(n_ee):
            rq0[_RQ * i + 3 : _RQ * (i + 1)] = 0.0
        self._reacq = self.DeclareDiscreteState(rq0)
        self._cos_tilt = math.cos(math.radians(config.contact_reacquire_tilt))
        # Torque limits: per joint (paper order), the ticks whose commanded torque (35) +
        # (37) exceeded the limit before the clamp, and the largest excess [N m].
        self._excess = self.DeclareDiscreteState(2 * self._model.n)
        self._none_lost = np.zeros(n_ee, dtype=bool)  # (read only: no contact lost)
        self._none_lost.flags.writeable = False
        self.DeclareStateOutputPort("actuation", self._u)
        self.DeclareStateOutputPort("contact_wrench_command", self._F)
        self.DeclareStateOutputPort("diagnostics", self._diag)
        # The contact supervision's lost flags (1 per end effector), from the state only
        # (no feedthrough): the estimator sets their weights alpha_i to 0 (section 4.2:
        # "if one end effector is not in contact ... alpha_i = 0").
        self.DeclareStateOutputPort("contact_lost", self._lost)
        self.DeclareStateOutputPort("torque_limit_excess", self._excess)
        self.DeclarePeriodicDiscreteUpdateEvent(config.control_period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)

    @property
    def model(self) -> RobotModel:
        return self._model

    @property
    def config(self) -> BalancerConfig:
        return self._cfg

    @property
    def algorithm(self) -> BalancerAlgorithm:
        return self._alg

    def _safe_torques(self, x: np.ndarray, u_valid: np.ndarray, elapsed: float) -> np.ndarray:
        """Safe mode: last valid torques decaying with ``safe_mode_decay`` plus joint
        damping ``-safe_mode_damping qdot`` (where qdot is finite), clamped to the
        limits of (33) (``torque_limit_scale`` times the actuators')."""
        m = self._model
        qd = np.nan_to_num(x[m.nq + m.joint_v], nan=0.0, posinf=0.0, neginf=0.0)
        u = u_valid * np.exp(-elapsed / self._cfg.safe_mode_decay)
        u = u + m.actuation_from_joint_torques(-self._cfg.safe_mode_damping * qd)
        limit = m.u_limit * self._cfg.torque_limit_scale
        return np.clip(u, -limit, limit)

    def _safe_tick(
        self,
        context: Context,
        discrete: DiscreteValues,
        x: np.ndarray,
        u_valid: np.ndarray,
        t_fault: float,
        t0: float,
    ) -> EventStatus:
        """Safe output: the last valid torques, decaying, plus joint damping where the
        velocities are finite; flagged (``safe_mode``, QP skipped). The next valid input
        resumes control."""
        mem = discrete.get_mutable_vector(self._mem).get_mutable_value()
        diag = discrete.get_mutable_vector(self._diag).get_mutable_value()
        t = context.get_time()
        if t_fault < 0:
            t_fault = t
        u = self._safe_torques(x, u_valid, t - t_fault)
        diag[_QP_STATUS] = 2.0
        diag[_SAFE] = 1.0
        diag[_TICK] = time.perf_counter() - t0
        mem[12 * self._n_ee + 2] = t_fault
        discrete.get_mutable_vector(self._u).SetFromVector(u)
        return SUCCEEDED

    def _detect_lost(
        self, out: TickOutput, p_ref: np.ndarray, w_eff: np.ndarray, lost: np.ndarray
    ) -> np.ndarray | None:
        """Balancing contacts (normal DoF assigned > 0.5) whose frame left its reference
        position (``p_ref``, 3 Psi) by more than ``contact_loss_distance``; never the
        last support (:func:`core.contact.newly_lost`). None when no frame is that far."""
        limit = self._cfg.contact_loss_distance
        d = out.p_WE.ravel() - p_ref
        if d @ d <= limit * limit:  # the common case: every contact in place (the sum
            return None  # of the squared drifts bounds each one)
        d = d.reshape(-1, 3)
        drift2 = np.einsum("ij,ij->i", d, d)
        drift = np.sqrt(drift2)
        candidates = (w_eff[:, 2] > 0.5) & ~lost & (drift > limit)
        if not candidates.any():
            return None
        return newly_lost(candidates, drift, self._supports(out, w_eff, lost))

    @staticmethod
    def _supports(out: TickOutput, w_eff: np.ndarray, lost: np.ndarray) -> np.ndarray:
        """Balancing contacts, not lost, whose normal is vertical: those that can carry
        the robot's weight."""
        return (w_eff[:, 2] > 0.5) & ~lost & (out.R_WE[:, 2, 2] > 0.8)

    def _hold_point(
        self, out: TickOutput, w_eff: np.ndarray, lost: np.ndarray, com_ref: np.ndarray
    ) -> np.ndarray:
        """Where the CoM reference holds after a loss: the planner's CoM reference
        ``com_ref`` (x, y) if the remaining balancing contacts whose normal is vertical
        can carry it statically (it lies in the polygon of their CoP rectangles of (32),
        the CoP at the CoM's ground point); else the CoM's x-y moved into that polygon
        shrunk by ``contact_loss_polygon_margin``."""
        feet = np.flatnonzero(self._supports(out, w_eff, lost))
        if feet.size == 0:
            return out.p_WC[0:2].copy()
        specs = self._alg.specs
        args = (
            out.p_WE[feet],
            out.R_WE[feet],
            [specs[i].cop_x for i in feet],
            [specs[i].cop_y for i in feet],
        )
        ref = np.asarray(com_ref, dtype=np.float64)
        if np.array_equal(closest_point_in_polygon(ref, support_polygon(*args)), ref):
            return ref.copy()
        hull = support_polygon(*args, self._cfg.contact_loss_polygon_margin)
        return closest_point_in_polygon(out.p_WC[0:2], hull)

    def _assignment_in(self, w_raw: np.ndarray) -> np.ndarray:
        """The task assignment input (Psi, 6) clipped to [0, 1]."""
        return np.minimum(np.maximum(w_raw.reshape(self._n_ee, 6), 0.0), 1.0)

    @staticmethod
    def _normals(ee_q: np.ndarray) -> np.ndarray:
        """The z axes (Psi, 3) of the orientations ``ee_q`` (Psi, 4) (w, x, y, z)."""
        return quats_to_matrices(np.ascontiguousarray(ee_q))[:, :, 2]

    def _reacquire_reference(
        self,
        t: float,
        rq: np.ndarray,
        r: dict,
        w_eff: np.ndarray,
        w_raw: np.ndarray,
        lost: np.ndarray,
        hold: bool,
        hold_xy: tuple[float, float],
    ) -> tuple[np.ndarray, bool, np.ndarray | None]:
        """The re-acquisition's part of the reference, in place in ``r`` (the unpacked
        reference) and ``w_eff``: every anchor offset added, a pressing lost contact's
        reference moved into its surface, a re-acquired one's returning to where it
        landed with its assignment and F^d blending back, and the CoM hold released
        towards the planner's reference. Returns the anchored positions (Psi, 3), before
        the press and the return (what the contact supervision measures against),
        whether the CoM hold still holds, and the contacts blending back (None: none),
        which the QP treats as free end effectors blended towards balancing (their load
        moves with the blend, ``BalancerAlgorithm._stages``); ``rq`` records the blends
        that ended."""
        cfg = self._cfg
        T = cfg.contact_reacquire_blend_time
        p_anchor = r["ee_p"] + rq[: _RQ * self._n_ee].reshape(-1, _RQ)[:, 3:6]
        normals = None
        blending = None
        w_in = None
        for i in range(self._n_ee):
            b = _RQ * i
            t_press, t_back = rq[b], rq[b + 2]
            p = p_anchor[i]
            if lost[i] and not math.isnan(t_press):
                if normals is None:
                    normals = self._normals(r["ee_q"])
                d = cfg.contact_reacquire_speed * (t - t_press)
                if d < cfg.contact_reacquire_depth:
                    r["ee_v"][i] -= cfg.contact_reacquire_speed * normals[i]
                p = p - min(d, cfg.contact_reacquire_depth) * normals[i]
            elif not math.isnan(t_back):
                h, hd, hdd = min_jerk((t - t_back) / T)
                back = rq[b + 6 : b + 9]
                p = p + (1.0 - h) * back
                r["ee_v"][i] -= hd / T * back
                r["ee_a"][i] -= hdd / (T * T) * back
                w0 = rq[b + 9 : b + 15]
                if w_in is None:
                    w_in = self._assignment_in(w_raw)
                w_eff[i] = w0 + h * (w_in[i] - w0)
                r["F_d"][i] *= h
                if t - t_back >= T:
                    rq[b + 2] = math.nan  # the blend is over
                else:
                    if blending is None:
                        blending = np.zeros(self._n_ee, dtype=bool)
                    blending[i] = True
            r["ee_p"][i] = p
        if not hold:
            return p_anchor, False, blending
        t_rel = rq[-1]
        if not lost.any() and not math.isnan(t_rel):
            h, hd, hdd = min_jerk((t - t_rel) / T)
            gap = r["com_p"][0:2] - np.asarray(hold_xy)
            r["com_p"][0:2] -= (1.0 - h) * gap
            r["com_a"][0:2] = h * r["com_a"][0:2] + 2 * hd / T * r["com_v"][0:2] + hdd / T**2 * gap
            r["com_v"][0:2] = h * r["com_v"][0:2] + hd / T * gap
            if t - t_rel >= T:
                rq[-1] = math.nan
                hold = False
        else:
            r["com_p"][0:2] = hold_xy
            r["com_v"][:] = 0.0
            r["com_a"][:] = 0.0
        return p_anchor, hold, blending

    def _reacquire_check(
        self,
        context: Context,
        t: float,
        rq: np.ndarray,
        out: TickOutput,
        r: dict,
        p_anchor: np.ndarray,
        w_eff: np.ndarray,
        lost: np.ndarray,
    ) -> np.ndarray:
        """Lost contacts back on their surface start pressing, and those whose measured
        load has stayed above ``contact_reacquire_force`` for the hold time are
        re-acquired (the class docstring); ``rq`` updated in place. Returns the lost
        flags after it."""
        cfg = self._cfg
        loads = self._loads_in.Eval(context)
        normals = self._normals(r["ee_q"])
        lost = lost.copy()
        for i in np.flatnonzero(lost):
            b = _RQ * i
            f = float(loads[i])
            if not math.isfinite(f):
                continue  # not measured: never re-acquired
            n = normals[i]
            within = (
                abs(float(n @ (out.p_WE[i] - p_anchor[i]))) <= cfg.contact_loss_distance
                and float(n @ out.R_WE[i][:, 2]) >= self._cos_tilt
            )
            if within and math.isnan(rq[b]):
                rq[b] = t  # back on the surface: press
            if not (within and f > cfg.contact_reacquire_force):
                rq[b + 1] = math.nan
                continue
            if math.isnan(rq[b + 1]):
                rq[b + 1] = t
            if t - rq[b + 1] < cfg.contact_reacquire_hold_time - 1e-9:
                continue
            lost[i] = False
            p_now = r["ee_p"][i]  # the reference it is pressed to
            p_land = out.p_WE[i]
            rq[b : b + 3] = (math.nan, math.nan, t)
            rq[b + 3 : b + 6] += p_land - p_anchor[i]
            rq[b + 6 : b + 9] = p_now - p_land
            rq[b + 9 : b + 15] = w_eff[i]
        return lost

    def _update(self, context: Context, discrete: DiscreteValues) -> EventStatus:
        t0 = time.perf_counter()
        n_ee, L0 = self._n_ee, self._L0
        # Drake hands the update the current discrete state: the memory and the
        # diagnostics are updated in place (views), the other groups written when they
        # change.
        mem = discrete.get_mutable_vector(self._mem).get_mutable_value()
        diag = discrete.get_mutable_vector(self._diag).get_mutable_value()
        F_last = mem[0 : 6 * n_ee].copy()
        w_held = mem[6 * n_ee : 12 * n_ee]
        streak, init_flag, t_fault = mem[12 * n_ee : 12 * n_ee + 3].tolist()
        initialized = init_flag > 0.5
        u_valid = mem[12 * n_ee + 3 : L0].copy()
        hold_flag, hold_x, hold_y = mem[L0 : L0 + 3].tolist()
        hold = hold_flag > 0.5
        # The latched lost flags are read only when some are set: the diagnostics count
        # them (contacts_lost), and nothing else writes either.
        any_lost = diag[_LOST] > 0.5
        lost = (
            context.get_discrete_state(self._lost).get_value() > 0.5
            if any_lost
            else self._none_lost
        )

        x = self._state_in.Eval(context)  # evaluates the estimator (and the sensors)
        ref = self._ref_in.Eval(context)
        w_raw = self._task_in.Eval(context)
        # A held assignment is finite (it was checked when it arrived).
        held = initialized and w_raw.tobytes() == w_held.tobytes()
        finite = self._alg.inputs_finite(x, ref) and (held or math.isfinite(w_raw.sum()))
        diag[_NAN] = 0.0 if finite else 1.0
        if not finite:
            return self._safe_tick(context, discrete, x, u_valid, t_fault, t0)

        # Blend assignment changes continuously: at most dt / blend_time per tick. (The
        # common case, the assignment held and no contact lost, compares bytes once: a
        # held assignment is the same floats.)
        if not initialized:
            w_eff = self._assignment_in(w_raw)
        elif any_lost or not held:
            w_in = self._assignment_in(w_raw)
            T = self._cfg.assignment_blend_time
            step = np.full((n_ee, 1), self._cfg.control_period / T if T > 0 else 1.0)
            # Contact supervision: lost contacts blend to interaction within
            # contact_loss_blend_time.
            w_in[lost] = 0.0
            step[lost] = self._cfg.control_period / self._cfg.contact_loss_blend_time
            w_eff = w_held.reshape(n_ee, 6) + np.clip(w_in - w_held.reshape(n_ee, 6), -step, step)
        else:
            w_eff = w_held.reshape(n_ee, 6).copy()

        t = context.get_time()
        p_ref = ref[self._ee_p_rows]  # where the contact supervision measures from
        rq = None
        blending = None
        if any_lost or hold or diag[_REACQ_TOTAL] > 0:
            # ... their F^d is dropped, and the CoM reference holds at the hold point;
            # re-acquisition's presses, returns and blends.
            rq = context.get_discrete_state(self._reacq).get_value().copy()
            ref = ref.copy()
            r = self._layout.unpack(ref)
            r["F_d"][lost] = 0.0
            p_anchor, hold, blending = self._reacquire_reference(
                t, rq, r, w_eff, w_raw, lost, hold, (hold_x, hold_y)
            )
            p_ref = p_anchor.ravel()

        # A support released wholly to interaction (a lifted foot) touches nothing: like
        # a lost contact, the QP holds its wrench at its impedance's.
        released = self._support & (w_eff.max(axis=1) <= 1e-9)
        free = (lost | released) if released.any() else (lost if any_lost else None)
        if blending is not None:  # re-acquired contacts blending back
            free = blending if free is None else free | blending
        # Free end effectors not lost (the hands, re-acquired contacts blending back):
        # while their assignment is in between, their load moves in the QP's stages
        # (BalancerAlgorithm._stages). A lost contact is released by free_weight.
        blended = self._alg.free if blending is None else self._alg.free | blending
        if any_lost:
            blended = blended & ~lost
        try:
            out = self._alg.tick(
                x,
                ref,
                w_eff,
                F_last if initialized else None,
                F_last if initialized else None,
                free,
                blended,
            )
        except np.linalg.LinAlgError:
            # Finite inputs whose arithmetic overflows (a reference 1e300 m away): as a
            # non-finite input.
            diag[_NAN] = 1.0
            return self._safe_tick(context, discrete, x, u_valid, t_fault, t0)
        n_lost = int(np.count_nonzero(lost)) if any_lost else 0
        lost_before = lost
        newly = None
        if self._cfg.contact_loss_distance > 0 and initialized:
            newly = self._detect_lost(out, p_ref, w_eff, lost)
            if newly is not None and newly.any():
                lost = lost | newly
                n_lost = int(np.count_nonzero(lost))
                diag[_LOST_TOTAL] += float(np.count_nonzero(newly))
                discrete.get_mutable_vector(self._lost).SetFromVector(lost.astype(float))
                releasing = rq is not None and not math.isnan(rq[-1])
                if rq is not None:
                    for i in np.flatnonzero(newly):  # any press or blend of theirs ends
                        rq[_RQ * i : _RQ * i + 3] = math.nan
                    rq[-1] = math.nan
                if not hold or releasing:
                    hold_x, hold_y = self._hold_point(out, w_eff, lost, ref[0:2]).tolist()
                    hold = True
            else:
                newly = None
        if any_lost and self._cfg.contact_reacquire_force > 0 and self._loads_in.HasValue(context):
            kept = self._reacquire_check(context, t, rq, out, r, p_anchor, w_eff, lost_before)
            back = lost_before & ~kept
            if back.any():
                lost = kept if newly is None else kept | newly
                n_lost = int(np.count_nonzero(lost))
                diag[_REACQ_TOTAL] += float(np.count_nonzero(back))
                discrete.get_mutable_vector(self._lost).SetFromVector(lost.astype(float))
                if n_lost == 0:
                    # The CoM reference returns to the planner's from the hold point.
                    rq[-1] = t
        if rq is not None:
            discrete.get_mutable_vector(self._reacq).SetFromVector(rq)
        if out.qp_ok:
            streak = 0.0
            F_last = out.F_world
            u = out.u
            u_valid = out.u
            status = 0.0
            t_fault = -1.0
        else:
            streak += 1.0
            diag[_FAILS] += 1.0
            status = 1.0
            u = out.u  # computed from the last valid solution (fallback)
        safe = streak > self._cfg.max_failed_solves
        if safe:
            t = context.get_time()
            if t_fault < 0:
                t_fault = t
            u = self._safe_torques(x, u_valid, t - t_fault)
        diag[_QP_STATUS : _SAT + 1] = (  # (one slice: _TICK_ROWS)
            status,
            out.qp_iterations,
            out.qp_time_s,
            out.delta_c,
            out.delta_int,
            0.0 if out.qp_ok else 1.0,
            1.0 if safe else 0.0,
            out.saturated,
        )
        diag[_CLAMPED] += out.saturated
        diag[DIAG.WC : DIAG.WC + 6] = out.W_c
        diag[_LOST] = n_lost
        mem[0 : 6 * n_ee] = F_last
        w_held[:] = w_eff.ravel()
        mem[12 * n_ee : 12 * n_ee + 3] = (streak, 1.0, t_fault)
        mem[12 * n_ee + 3 : L0] = u_valid
        mem[L0 : L0 + 3] = (1.0 if hold else 0.0, hold_x, hold_y)
        # tick_time_s: this update (up to writing its state back) with the estimator and
        # the simulated sensors it evaluates.
        diag[_TICK] = time.perf_counter() - t0
        discrete.get_mutable_vector(self._u).SetFromVector(u)
        discrete.get_mutable_vector(self._F).SetFromVector(out.F_local)
        if out.saturated:
            excess = np.abs(out.tau_cmd) - self._alg.tau_max
            over = excess > 1e-9
            ex = discrete.get_mutable_vector(self._excess).get_mutable_value()
            nj = excess.size
            ex[:nj][over] += 1.0
            ex[nj:] = np.maximum(ex[nj:], np.where(over, excess, 0.0))
        return SUCCEEDED


@dataclass
class BalancerPorts:
    """What :func:`AddBalancingController` returns."""

    balancer: MultiContactBalancer
    planner: object | None
    estimated_state: InputPort
    reference: InputPort
    task_assignment: InputPort
    actuation: OutputPort
    contact_wrench_command: OutputPort
    diagnostics: OutputPort


def AddBalancingController(
    builder: DiagramBuilder,
    plant: MultibodyPlant,
    config: BalancerConfig,
    *,
    model_instance: ModelInstanceIndex | None = None,
    controller_plant: MultibodyPlant | None = None,
    planner: object | None = None,
    planner_config: PlannerConfig | None = None,
    connect_state: bool = True,
    connect_actuation: bool = True,
    name: str = "balancer",
) -> BalancerPorts:
    """Add a MultiContactBalancer for the robot ``model_instance`` of ``plant``.

    Wires ``plant``'s state of the robot into ``estimated_state`` (unless
    ``connect_state`` is False, e.g. when an estimator feeds it) and the balancer's
    ``actuation`` into the robot's actuation input. Without a ``planner`` it adds a
    BalancePlanner (``planner_config``, default: hold the plant's default configuration)
    and connects its ``reference`` and ``task_assignment``.

    Args:
        builder: the user's DiagramBuilder (``plant`` already added and finalized).
        plant: the simulated plant.
        config: the balancer configuration; its end effectors name frames of the robot.
        model_instance: the robot in ``plant`` (default: the plant's only robot).
        controller_plant: the controller's own model of the robot (a plant holding only
            the robot, finalized). Default: ``plant`` itself when it holds nothing else
            with degrees of freedom; required otherwise.
        planner: an existing system with ``reference`` and ``task_assignment`` outputs.
        name: the balancer's name in the diagram.

    Raises:
        ConfigError: with a message naming the problem (frames, plant layout, config).
    """

    if not plant.is_finalized():
        raise ConfigError("AddBalancingController: finalize the plant first")
    model_instance = robot_instance(plant, model_instance, "AddBalancingController")
    if controller_plant is None:
        if plant.num_velocities() != plant.num_velocities(model_instance):
            raise ConfigError(
                "AddBalancingController: the plant has degrees of freedom besides the robot's; "
                "pass controller_plant= (a plant holding only the robot)"
            )
        controller_plant = plant
        ctrl_instance: ModelInstanceIndex | None = model_instance
    else:
        ctrl_instance = None
        if controller_plant.num_velocities() != plant.num_velocities(model_instance):
            raise ConfigError(
                "AddBalancingController: controller_plant's DoFs differ from the robot's"
            )
    balancer = builder.AddNamedSystem(
        name, MultiContactBalancer(controller_plant, config, ctrl_instance)
    )
    if connect_state:
        builder.Connect(
            plant.get_state_output_port(model_instance), balancer.GetInputPort("estimated_state")
        )
    if connect_actuation:
        builder.Connect(
            balancer.GetOutputPort("actuation"), plant.get_actuation_input_port(model_instance)
        )
    if planner is None:
        init = initial_pose_of(
            controller_plant,
            ctrl_instance,
            [e.frame for e in config.end_effectors],
            config.base_body,
        )
        planner = builder.AddNamedSystem(
            f"{name}_planner",
            BalancePlanner(
                planner_config or PlannerConfig(),
                init,
                [e.balance for e in config.end_effectors],
                [e.name for e in config.end_effectors],
            ),
        )
    builder.Connect(planner.GetOutputPort("reference"), balancer.GetInputPort("reference"))
    builder.Connect(
        planner.GetOutputPort("task_assignment"), balancer.GetInputPort("task_assignment")
    )
    return BalancerPorts(
        balancer=balancer,
        planner=planner,
        estimated_state=balancer.GetInputPort("estimated_state"),
        reference=balancer.GetInputPort("reference"),
        task_assignment=balancer.GetInputPort("task_assignment"),
        actuation=balancer.GetOutputPort("actuation"),
        contact_wrench_command=balancer.GetOutputPort("contact_wrench_command"),
        diagnostics=balancer.GetOutputPort("diagnostics"),
    )
