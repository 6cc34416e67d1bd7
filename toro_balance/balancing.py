"""One tick of the multi-contact balancer (sections 3 and 4.1), independent of Drake's
systems framework: ``systems/balancer.py`` wraps it in a LeafSystem.

Per tick, from the estimated state, the reference and the task assignment:

1. CoM/hip impedance F_c^imp (19) and end-effector impedances F_i^imp (20);
2. feed-forward Lambda vdot_d + mu v_d of (25)/(35) (``robot.RobotModel.feedforward``);
3. desired CoM wrench W_c = ff_1 + G~ ff_2 + (m g0, 0) - F_c^imp, the right side of (25);
4. null-space torque N tau_Null^imp of (37)-(39);
5. the QP (26)-(33), targets F_i^d + F_i^imp for every end effector (section 4.1: the
   TCP impedance is active for all end effectors), weighted per local DoF by the
   assignment w (Q_bal) and 1 - w (Q_int);
6. torques tau = J^T (ff_2 - F^opt) + N tau_Null^imp (35)/(37), clamped to the limits.

Drake computes the multibody quantities (``robot.RobotModel``), the compiled
``core.balance`` functions the arithmetic, and ``solvers.WrenchQpSolver`` the QP.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.tree import BodyIndex, SpatialInertia

from .config import BalancerConfig, EndEffectorConfig
from .core.balance import (
    all_finite,
    any_nonzero,
    balance_qp,
    balance_torques,
    qp_arrays,
    stage_qp,
)
from .core.contact import ROWS_PER_CONTACT
from .core.wrench_qp import ContactSpec, QpData, WrenchQpBuilder
from .gains import joint_inertias, null_gain_problem
from .robot import RobotModel
from .signals import DIAG, ReferenceLayout
from .solvers import WrenchQpSolver
from .supervision import ContactSupervisor, SupervisorState

G0 = np.array([0.0, 0.0, 9.81])


@dataclass(slots=True)
class TickOutput:
    """One tick's results. The arrays are the algorithm's workspace, overwritten by the
    next tick: copy what you keep."""

    u: np.ndarray  # actuation (plant actuator order) [N m]
    F_world: np.ndarray  # (6 Psi,) F^opt in world
    F_local: np.ndarray  # (6 Psi,) F^opt in the local contact frames
    W_c: np.ndarray  # (6,) desired CoM wrench of (25)
    qp_ok: bool
    qp_iterations: int
    qp_time_s: float
    delta_c: float
    delta_int: float
    saturated: int  # joints clamped at their limit this tick
    p_WC: np.ndarray  # (3,) CoM of the state the tick used
    p_WE: np.ndarray  # (Psi, 3) contact frame origins
    R_WE: np.ndarray  # (Psi, 3, 3) contact frame orientations
    tau_cmd: np.ndarray  # (n,) joint torques before the clamp (paper joint order) [N m]


# Diagnostics indices, looked up once.
_QP_STATUS, _SAT, _SAFE, _NAN = (
    DIAG.index(n) for n in ("qp_status", "torque_saturated", "safe_mode", "nan_input")
)
_FAILS, _CLAMPED = (DIAG.index(n) for n in ("qp_failures_total", "torque_clamped_total"))
_LOST, _LOST_TOTAL, _REACQ_TOTAL = (
    DIAG.index(n) for n in ("contacts_lost", "contacts_lost_total", "contacts_reacquired_total")
)
# The tick's results are written as one slice of the diagnostics: in this order.
_TICK_ROWS = ("qp_status", "qp_iterations", "qp_solve_time_s", "delta_c_norm")
_TICK_ROWS += ("delta_int_norm", "fallback", "safe_mode", "torque_saturated")
assert tuple(DIAG.index(n) for n in _TICK_ROWS) == tuple(range(_QP_STATUS, _SAT + 1))


@dataclass(slots=True)
class StepOutput:
    """What one controller step gives the balancer system to output."""

    u: np.ndarray  # actuation (plant actuator order) [N m]
    F_local: np.ndarray | None  # (6 Psi,) F^opt in the local frames; None: held (safe mode)
    lost_changed: bool  # the lost flags (SupervisorState.lost_flags) changed
    tick: TickOutput | None  # the tick's output (None in safe mode)


def apply_model_error(model: RobotModel, mass_scale: float, com_offset: np.ndarray) -> None:
    """Scale the controller model's masses and inertias and shift its base COM, in the
    model's own contexts (the simulated plant is untouched)."""
    for ctx in model.contexts():
        _scale_inertias(model, ctx, mass_scale, com_offset)
    model.refresh_inertias()


def _scale_inertias(
    model: RobotModel, ctx: object, mass_scale: float, com_offset: np.ndarray
) -> None:
    plant = model.plant
    for i in range(plant.num_bodies()):
        body = plant.get_body(BodyIndex(i))
        if body.index() == plant.world_body().index():
            continue
        M = body.default_spatial_inertia()
        com = M.get_com() + (com_offset if body.index() == model.base.index() else 0.0)
        G = M.get_unit_inertia()
        Mnew = SpatialInertia(M.get_mass() * mass_scale, M.get_com(), G)
        if body.index() == model.base.index():
            # Move the COM keeping the rotational inertia about it.
            G_c = G.ShiftToCenterOfMass(M.get_com())
            Mnew = SpatialInertia(M.get_mass() * mass_scale, com, G_c.ShiftFromCenterOfMass(-com))
        body.SetSpatialInertiaInBodyFrame(ctx, Mnew)


class BalancerAlgorithm:
    """The controller's math for one robot model and configuration."""

    def __init__(self, model: RobotModel, cfg: BalancerConfig) -> None:
        if len(cfg.end_effectors) != model.num_ee:
            raise ValueError("one EndEffectorConfig per end-effector frame is needed")
        self.model = model
        self.cfg = cfg
        if cfg.model_mass_scale != 1.0 or any(cfg.model_com_offset):
            apply_model_error(model, cfg.model_mass_scale, np.asarray(cfg.model_com_offset, float))
        self.layout = ReferenceLayout(model.num_ee)
        ees = cfg.end_effectors
        self.specs = [self._contact_spec(e, cfg.cop_margin) for e in ees]
        # (20)'s gains per end effector, rows K, D, Sigma, B; (19)'s the same.
        self.ee_gains = np.ascontiguousarray(
            [[e.K, e.D, e.L, e.B] for e in ees], dtype=np.float64
        ).reshape(-1, 4, 3)
        self.com_gains = np.ascontiguousarray([cfg.K_c, cfg.D_c, cfg.L_c, cfg.B_c], dtype=float)
        self.Q_c = np.asarray(cfg.Q_c, float)
        self.servo = np.zeros(model.n, dtype=bool)
        for name in cfg.servo_joints:
            self.servo[model.joint_index(name)] = True
        self.tau_max = model.tau_limit * cfg.torque_limit_scale
        self.tau_max_rows = np.where(self.servo, np.inf, self.tau_max)
        self.torque_rows = np.flatnonzero(
            np.isfinite(self.tau_max_rows) & (self.tau_max_rows > 0)
        ).astype(np.intp)
        self.q0 = model.q_default.copy()
        unactuated = np.flatnonzero(~model.B_joint.any(axis=1) & ~self.servo)
        if unactuated.size:
            names = model.joint_names()
            raise ValueError(
                "joints without an actuator (the balancer's torques for them would be "
                f"dropped): {', '.join(names[j] for j in unactuated)}; add JointActuators "
                "or list them in servo_joints"
            )
        self.K_null, self.D_null = self._null_gains(model, cfg, self.servo)
        # Contact rows (30)-(32), torque rows (33), and the 6 rows of (29).
        n_rows = ROWS_PER_CONTACT * model.num_ee + self.torque_rows.size + 6
        self.solver = WrenchQpSolver(cfg.qp_solver, 6 * model.num_ee, n_rows)
        self._stage_solvers: list[WrenchQpSolver] = []  # (_staged_tick's other stages)
        self.qp_builder = WrenchQpBuilder(
            self.specs, cfg.relax_force, cfg.relax_torque, cfg.free_weight
        )
        # End effectors pushing on nothing fixed in the impedance task (``free``).
        self.free = np.array([e.free for e in ees], dtype=bool)
        self._mg = np.concatenate((model.mass * G0, np.zeros(3)))
        self._zero_ff = (np.zeros(6), np.zeros(6 * model.num_ee))
        self._zero_F = np.zeros(6 * model.num_ee)
        nc = ROWS_PER_CONTACT * model.num_ee
        self._blocks = {
            "contact": slice(0, nc),
            "torque": slice(nc, n_rows - 6),
            "com": slice(n_rows - 6, n_rows),
        }
        # Where the desired task velocities and accelerations sit in the reference.
        r = self.layout.unpack(np.arange(self.layout.size, dtype=float))
        self._v_rows, self._a_rows = (
            np.concatenate((r[v], r[w], np.hstack((r[ev], r[ew])).ravel())).astype(np.intp)
            for v, w, ev, ew in (
                ("com_v", "hip_w", "ee_v", "ee_w"),
                ("com_a", "hip_wd", "ee_a", "ee_wd"),
            )
        )

        # The supports: end effectors that balance fully by default (the feet).
        self.support = np.array([min(e.balance) >= 1.0 for e in ees])
        self.supervisor = ContactSupervisor(
            cfg,
            self.specs,
            self.support,
            model.nq + model.joint_v,
            model.u_limit,
            model.actuation_from_joint_torques,
        )
        self._ee_p_rows = self.layout.ee_positions(np.arange(self.layout.size)).ravel()
        # The tick's workspace: Drake's quantities at the estimated state (query), the
        # tick's quantities of balance_qp, its QP, the torque mapping's results.
        k, n, nv = model.num_ee, model.n, model.nv
        self._ws_query = (
            np.zeros((nv, nv)), np.zeros((6 * k, nv)), np.zeros(3), np.zeros((3, 3)),
            np.zeros((k, 3)), np.zeros((k, 3, 3)),
        )  # fmt: skip
        self._ws_tick = (
            np.zeros(3), np.zeros((6 * k, n)), np.zeros((6, 6 * k)), np.zeros(6),
            np.zeros((k, 6)), np.zeros(n),
        )  # fmt: skip
        self._ws_qp = qp_arrays(k, self.torque_rows.size)
        self._qp = self._qp_data(self._ws_qp)  # (the back ends' view of it)
        self._ws_stage_qp: list = []  # (the other stages' QPs, _solve_stages: arrays, view)
        self._ws_torques = (np.zeros(6 * k), np.zeros(n), np.zeros(n), np.zeros(6 * k))
        self._compile()

    def new_state(self) -> SupervisorState:
        """The controller's memory before its first step."""
        return SupervisorState(self.model.num_ee, self.model.nu, self.model.n)

    def step(
        self,
        s: SupervisorState,
        t: float,
        x: np.ndarray,
        ref: np.ndarray,
        w_raw: np.ndarray,
        loads: Callable[[], np.ndarray | None],
        diag: np.ndarray,
    ) -> StepOutput:
        """One controller step at time ``t``: the contact supervision around the tick
        (``supervision``), the fallback and the safe mode, with the memory ``s``
        updated in place and the diagnostics ``diag`` (``signals.DIAG``) written.

        Args:
            s: the memory (:meth:`new_state` before the first step).
            x, ref, w_raw: the estimated state, the reference vector and the task
                assignment input (6 Psi,).
            loads: returns the measured normal loads (Psi,) [N] (NaN: not measured), or
                None when none are measured; called only while a contact is lost.
        """
        sup, cfg = self.supervisor, self.cfg
        initialized = s.initialized
        any_lost = bool(s.lost_flags.any())
        lost = s.lost if any_lost else sup.none_lost
        # A held assignment is finite (it was checked when it arrived).
        held = initialized and w_raw.tobytes() == s.weights.tobytes()
        finite = self.inputs_finite(x, ref) and (held or math.isfinite(w_raw.sum()))
        diag[_NAN] = 0.0 if finite else 1.0
        if not finite:
            return self._safe_step(s, t, x, diag)
        w_eff = sup.blend_assignment(s, w_raw, held)
        p_ref = ref[self._ee_p_rows]  # where the contact supervision measures from
        r = p_anchor = blending = None
        undo = None
        if s.reacquiring:
            # Lost contacts' F^d dropped, the CoM reference held at the hold point;
            # re-acquisition's presses, returns and blends.
            undo = (s.hold, s.hold_release_t, s.reacquired_at.copy())  # (see below)
            ref = ref.copy()
            r = self.layout.unpack(ref)
            r["F_d"][lost] = 0.0
            p_anchor, blending = sup.reacquire_reference(s, t, r, w_eff, w_raw)
            p_ref = p_anchor.ravel()
        # A support released wholly to interaction (a lifted foot) touches nothing: like
        # a lost contact, the QP holds its wrench at its impedance's.
        released = self.support & (w_eff.max(axis=1) <= 1e-9)
        free = (lost | released) if released.any() else (lost if any_lost else None)
        if blending is not None:  # re-acquired contacts blending back
            free = blending if free is None else free | blending
        # Free end effectors not lost (the hands, re-acquired contacts blending back):
        # while their assignment is in between, their load moves in the QP's stages
        # (_stages). A lost contact is released by free_weight.
        blended = self.free if blending is None else self.free | blending
        if any_lost:
            blended = blended & ~lost
        F_last = s.F_last if initialized else None
        try:
            out = self.tick(x, ref, w_eff, F_last, F_last, free, blended)
        except np.linalg.LinAlgError:
            # Finite inputs whose arithmetic overflows (a reference 1e300 m away): as a
            # non-finite input (the reference's changes to the memory undone).
            if undo is not None:
                s.hold, s.hold_release_t = undo[0], undo[1]
                s.reacquired_at[:] = undo[2]
            diag[_NAN] = 1.0
            return self._safe_step(s, t, x, diag)
        n_lost = int(np.count_nonzero(lost)) if any_lost else 0
        lost_before = lost
        newly = None
        lost_changed = False
        if cfg.contact_loss_distance > 0 and initialized:
            newly = sup.detect_lost(out.p_WE, out.R_WE, p_ref, w_eff, lost)
            if newly is not None and newly.any():
                lost = lost | newly
                n_lost = int(np.count_nonzero(lost))
                s.contacts_lost_total += int(np.count_nonzero(newly))
                lost_changed = True
                releasing = not math.isnan(s.hold_release_t)
                # Any press or blend of theirs ends, and the CoM hold's release.
                s.press_start[newly] = math.nan
                s.load_since[newly] = math.nan
                s.reacquired_at[newly] = math.nan
                s.hold_release_t = math.nan
                if not s.hold or releasing:
                    s.hold_xy[:] = sup.hold_point(
                        out.p_WC, out.p_WE, out.R_WE, w_eff, lost, ref[0:2]
                    )
                    s.hold = True
            else:
                newly = None
        if any_lost and cfg.contact_reacquire_force > 0:
            f = loads()
            if f is not None:
                kept = sup.reacquire_check(
                    s, t, f, out.p_WE, out.R_WE, r, p_anchor, w_eff, lost_before
                )
                back = lost_before & ~kept
                if back.any():
                    lost = kept if newly is None else kept | newly
                    n_lost = int(np.count_nonzero(lost))
                    s.contacts_reacquired_total += int(np.count_nonzero(back))
                    lost_changed = True
                    if n_lost == 0:
                        s.hold_release_t = t  # the CoM reference returns from the hold
        if lost_changed:
            s.lost_flags[:] = lost
        if out.qp_ok:
            s.fail_streak = 0
            s.F_last[:] = out.F_world
            u = out.u
            s.u_valid[:] = out.u
            status = 0.0
            s.t_fault = -1.0
        else:
            s.fail_streak += 1
            s.qp_failures_total += 1
            status = 1.0
            u = out.u  # computed from the last valid solution (fallback)
        safe = s.fail_streak > cfg.max_failed_solves
        if safe:
            if s.t_fault < 0:
                s.t_fault = t
            u = sup.safe_torques(x, s.u_valid, t - s.t_fault)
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
        s.torque_clamped_total += out.saturated
        diag[_FAILS] = s.qp_failures_total
        diag[_CLAMPED] = s.torque_clamped_total
        diag[DIAG.WC : DIAG.WC + 6] = out.W_c
        diag[_LOST] = n_lost
        diag[_LOST_TOTAL] = s.contacts_lost_total
        diag[_REACQ_TOTAL] = s.contacts_reacquired_total
        s.weights[:] = w_eff.ravel()
        s.initialized = True
        return StepOutput(u, out.F_local, lost_changed, out)

    def _safe_step(
        self, s: SupervisorState, t: float, x: np.ndarray, diag: np.ndarray
    ) -> StepOutput:
        """Safe output: the last valid torques, decaying, plus joint damping where the
        velocities are finite; flagged (``safe_mode``, QP skipped). The next valid input
        resumes control."""
        if s.t_fault < 0:
            s.t_fault = t
        u = self.supervisor.safe_torques(x, s.u_valid, t - s.t_fault)
        diag[_QP_STATUS] = 2.0
        diag[_SAFE] = 1.0
        return StepOutput(u, None, False, None)

    @staticmethod
    def _contact_spec(e: EndEffectorConfig, cop_margin: float) -> ContactSpec:
        """The QP's contact model of one end effector: its rectangle shrunk by
        ``cop_margin`` on each side, or for a point contact the rectangle shrunk to the
        frame origin (no moment)."""
        if e.contact == "point":
            cop_x, cop_y = (0.0, 0.0), (0.0, 0.0)
        else:
            cop_x = (e.cop_x[0] + cop_margin, e.cop_x[1] - cop_margin)
            cop_y = (e.cop_y[0] + cop_margin, e.cop_y[1] - cop_margin)
        return ContactSpec(
            f_min=e.f_min,
            mu=e.mu,
            cop_x=cop_x,
            cop_y=cop_y,
            Q_bal=np.asarray(e.Q_bal, float),
            Q_int=np.asarray(e.Q_int, float),
            torsion=e.torsional_friction or e.contact == "point",
        )

    @staticmethod
    def _null_gains(
        model: RobotModel, cfg: BalancerConfig, servo: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(39)'s diagonal gains per joint (paper joint order): ``K_null`` / ``D_null``,
        replaced by ``K_null_joints`` / ``D_null_joints`` where they name the joint.

        Raises:
            ValueError: a named joint that the robot does not have, or a joint whose pair
                is unstable at ``control_period`` (``gains.py``), naming the joint, the
                value and the limit. Servo joints (zero torque from the balancer) are
                not checked.
        """
        names = model.joint_names()
        K = np.full(model.n, float(cfg.K_null))
        D = np.full(model.n, float(cfg.D_null))
        for key, gains in (("K_null_joints", K), ("D_null_joints", D)):
            for joint, value in getattr(cfg, key).items():
                if joint not in names:
                    raise ValueError(f"'{key}.{joint}': the robot has no joint '{joint}'")
                gains[names.index(joint)] = float(value)
        inertia = joint_inertias(model.plant.CalcMassMatrix(model.ctx), model.joint_v)
        dt = cfg.control_period
        for j in np.flatnonzero(~servo):
            problem = null_gain_problem(float(K[j]), float(D[j]), float(inertia[j]), dt)
            if problem:
                which = problem.split()[0]  # "K_null" or "D_null": the gain at fault
                key = (
                    f"{which}_joints.{names[j]}"
                    if names[j] in getattr(cfg, f"{which}_joints")
                    else which
                )
                raise ValueError(
                    f"'{key}': null-space gains of joint '{names[j]}' (inertia "
                    f"{inertia[j]:.3g} kg m^2, control period {dt:g} s): {problem}; set "
                    "K_null_joints / D_null_joints for it"
                )
        return K, D

    def _compile(self) -> None:
        """Compile (or load from numba's cache) the tick's functions for this model's
        array types now, at build time, rather than in the first control tick: one tick
        at the model's default state with a slowly moving CoM reference (which runs the
        feed-forward), after which the QP back end and the weights' cache start afresh."""
        m = self.model
        x = m.plant.GetPositionsAndVelocities(m.ctx)
        ref = self.layout.zeros()
        r = self.layout.unpack(ref)
        r["com_p"][:] = m.update(x).p_WC
        r["com_v"][0] = 1e-3
        self.inputs_finite(x, ref)
        self.tick(x, ref, np.ones((m.num_ee, 6)), None, None)
        self.solver = WrenchQpSolver(self.cfg.qp_solver, self.solver.num_vars, self.solver.num_rows)
        self.qp_builder._w_key = None

    @staticmethod
    def inputs_finite(x: np.ndarray, ref: np.ndarray) -> bool:
        """No NaN or inf in the state ``x`` and the reference ``ref``."""
        return all_finite(x, ref)

    def _free(self, lost: np.ndarray | None) -> np.ndarray:
        """The end effectors whose (28) the QP keeps: the free ones and the lost."""
        return self.free if lost is None else self.free | lost

    def tick(
        self,
        x: np.ndarray,
        ref: np.ndarray,
        weights: np.ndarray,
        F_warm: np.ndarray | None,
        F_fallback: np.ndarray | None,
        lost: np.ndarray | None = None,
        blended: np.ndarray | None = None,
    ) -> TickOutput:
        """Compute the actuation for state ``x``, reference vector ``ref`` and the
        (already blended) assignment ``weights`` (Psi, 6).

        ``F_warm``: a warm start for the iterative QP back ends (the last solution).
        ``F_fallback``: the wrench used if the QP fails (last valid solution).
        ``lost``: (Psi,) contacts known to touch nothing any more; like the free end
        effectors, the QP keeps their wrench at the impedance's (weight free_weight).
        ``blended``: (Psi,) free end effectors (not lost) whose load may move between
        the impedance task and balancing (a touch-down, a re-acquisition, a release):
        while their assignment is in between, the QP is solved in :meth:`_stages`.
        """
        m, cfg = self.model, self.cfg
        M_D, J_D, p_WB, R_WB, p_WE, R_WE = m.query(x, self._ws_query)
        n_ee = m.num_ee
        ff1, ff2 = self._zero_ff
        if cfg.feedforward:
            # (regulation: Lambda 0 + mu 0 = 0)
            if any_nonzero(ref, self._v_rows) or any_nonzero(ref, self._a_rows):
                ff1, ff2 = m.feedforward(
                    x,
                    ref[self._v_rows],
                    ref[self._a_rows],
                    cfg.pinv_damping,
                    cfg.coriolis_feedforward,
                    (M_D, J_D),
                )
        w = np.ascontiguousarray(weights, dtype=np.float64).reshape(n_ee, 6)
        free = self._free(lost)
        stages = self._stages(w, free, blended)
        w0 = w if stages is None else stages[0][1]  # (stage 0: the blended ones pinned)
        qb, qi, ub_c = self.qp_builder.weights(w0, free)
        balance_qp(
            M_D, J_D, x, p_WB, R_WB, p_WE, R_WE, m.mass, m._vs, m.joint_q, m.joint_v, ref, w0,
            qb, qi, ub_c, free, self.com_gains, self.ee_gains, self.Q_c, self._mg, self.q0,
            self.K_null, self.D_null, float(cfg.null_space_damping), self.qp_builder.C,
            self.tau_max_rows, self.torque_rows, ff1, ff2, self._ws_tick, self._ws_qp,
        )  # fmt: skip
        p_WC, J, G, W_c, targets, tau_null = self._ws_tick
        qp = self._qp
        x_shift = qp.x_shift
        if stages is None:
            sol = self.solver.solve(qp, F_warm)
            y, ok, iterations, solve_time = sol.y, sol.success, sol.iterations, sol.solve_time_s
        else:
            y, ok, iterations, solve_time = self._solve_stages(
                stages, qp, free, G, W_c, R_WE, targets, J, ff2, tau_null, F_warm
            )
            x_shift = np.zeros(6 * n_ee)
        return self._output(
            y, x_shift, ok, iterations, solve_time, F_fallback, J, ff2, tau_null, G, W_c,
            R_WE, w, targets, p_WC, p_WE,
        )  # fmt: skip

    def _qp_data(self, arrays: tuple) -> QpData:
        """The QP of one tick (or stage) for the back ends (``core.balance.QpArrays``),
        its pinned wrenches already decoupled (``core.balance.stage_qp``)."""
        H, g, A, lb, ub, x_shift, _, g_s, lo, hi = arrays
        return QpData(
            H=H,
            g=g,
            A=A,
            lb=lb,
            ub=ub,
            blocks=self._blocks,
            num_wrench=self.solver.num_vars,
            x_shift=x_shift,
            pinned=None,
            dense=(g_s, lo, hi),
        )

    def _solve_stages(
        self, stages, qp0, free, G, W_c, R_WE, targets, J, ff2, tau_null, F_warm
    ) -> tuple[np.ndarray, bool, int, float]:
        """The wrenches (6 Psi,) combined over :meth:`_stages` (stage 0's QP ``qp0`` built
        by the tick, the others by ``core.balance.stage_qp`` from its quantities; the last,
        all balancing, solved by the tick's own solver so that its warm start carries on
        after the blend), whether every stage solved, their iterations and solve time."""
        nF = self.solver.num_vars
        F = np.zeros(nF)
        ok, iterations, solve_time = True, 0, 0.0
        last = len(stages) - 1
        while len(self._stage_solvers) < last:
            self._stage_solvers.append(WrenchQpSolver(self.cfg.qp_solver, nF, self.solver.num_rows))
            arrays = qp_arrays(self.model.num_ee, self.torque_rows.size)
            self._ws_stage_qp.append((arrays, self._qp_data(arrays)))
        for j, (coef, w_j) in enumerate(stages):
            if coef <= 0.0:
                continue
            qp = qp0
            if j > 0:
                qb, qi, ub_c = self.qp_builder.weights(w_j, free)
                arrays, qp = self._ws_stage_qp[j - 1]
                stage_qp(
                    G, W_c, self.Q_c, R_WE, w_j, qb, qi, ub_c, free, self.qp_builder.C,
                    targets, J, ff2, tau_null, self.tau_max_rows, self.torque_rows, arrays,
                )  # fmt: skip
            solver = self.solver if j == last else self._stage_solvers[j]
            sol = solver.solve(qp, F_warm)
            ok = ok and sol.success
            iterations += sol.iterations
            solve_time += sol.solve_time_s
            F += coef * (sol.y[:nF] + qp.x_shift[:nF])
        return F, ok, iterations, solve_time

    def _output(
        self, y, x_shift, ok, iterations, solve_time, F_fallback, J, ff2, tau_null, G, W_c,
        R_WE, w, targets, p_WC, p_WE,
    ) -> TickOutput:  # fmt: skip
        """The torque mapping (35) + (37) of the wrenches ``y + x_shift`` (or of
        ``F_fallback`` if the QP failed), as the tick's output."""
        saturated, dc, di = balance_torques(
            y, x_shift, ok, self._zero_F if F_fallback is None else F_fallback, J, ff2,
            tau_null, self.servo, self.tau_max, G, W_c, R_WE, w, targets, self._ws_torques,
        )  # fmt: skip
        F, tau_cmd, tau, F_local = self._ws_torques
        return TickOutput(
            u=self.model.actuation_from_joint_torques(tau),
            F_world=F,
            F_local=F_local,
            W_c=W_c,
            qp_ok=ok,
            qp_iterations=iterations,
            qp_time_s=solve_time,
            delta_c=dc,
            delta_int=di,
            saturated=saturated,
            p_WC=p_WC,
            p_WE=p_WE,
            R_WE=R_WE,
            tau_cmd=tau_cmd,
        )

    @staticmethod
    def _stages(
        w: np.ndarray, free: np.ndarray, blended: np.ndarray | None
    ) -> list[tuple[float, np.ndarray]] | None:
        """The load transfer of free end effectors between the impedance task and
        balancing.

        A free end effector wholly in the impedance task is held at its impedance's wrench
        (pinned); with its assignment at its target it is a balancing contact. Blending the
        QP's weights between the two moves the load late and fast: the (28) weight must
        stay above Q_c while the CoM wrench (29) may not take the end effector, and it
        falls below the other contacts' (27) weights only near the end (docs/results.md,
        "Making and breaking contacts"). Instead, with the blended end effectors' progress
        s_1 >= ... >= s_k (each one's largest assignment weight), the QP is solved for
        k + 1 stages, stage j with the first j balancing (their assignment at its target,
        w_i / s_i) and the others pinned (w_i = 0), and the wrenches are combined with the
        coefficients 1 - s_1, s_1 - s_2, ..., s_k (non-negative, summing to 1). Each
        stage satisfies the contact model (30)-(32), the torque limits (33) and the rows
        of (29) for its assignment, so the combination satisfies them for the blended
        bounds (f_min in proportion), and the load moves with the progress: from the
        pinned wrench at s = 0 to the balancing one at s = 1, continuous in between (where
        two progresses cross, the stage that changes has coefficient zero).

        Returns:
            [(coefficient, stage assignment), ...], pinned first, all balancing last; None
            when no free end effector is in between (0 < s < 1).
        """
        if blended is None:
            return None
        s = w.max(axis=1)
        between = blended & free & (s > 0.0) & (s < 1.0)
        if not between.any():
            return None
        idx = np.flatnonzero(between)
        idx = idx[np.argsort(-s[idx], kind="stable")]
        w_j = w.copy()
        w_j[idx] = 0.0
        stages = [(1.0 - s[idx[0]], w_j.copy())]
        for k, i in enumerate(idx):
            w_j[i] = w[i] / s[i]
            stages.append((s[i] - (s[idx[k + 1]] if k + 1 < idx.size else 0.0), w_j.copy()))
        return stages
