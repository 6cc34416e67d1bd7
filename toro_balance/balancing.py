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
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.tree import BodyIndex, SpatialInertia

from . import kernel as native
from .config import BalancerConfig
from .core.contact import ROWS_PER_CONTACT
from .core.impedance import impedance_wrenches
from .core.rotation import quat_to_matrix, quats_to_matrices
from .core.torque import null_space_pd, null_space_torque
from .core.wrench_qp import (
    ContactSpec,
    QpData,
    WrenchQpBuilder,
    pinned_values,
    residuals,
    shift_point,
)
from .robot import RobotModel
from .signals import ReferenceLayout
from .solvers import WrenchQpSolver

G0 = np.array([0.0, 0.0, 9.81])


@dataclass
class TickOutput:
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
    # sum over the frames of |p_WE - p_E^d|^2 [m^2] (the compiled kernel's; None: not
    # computed, the contact supervision computes it)
    drift2: float | None = None


def apply_model_error(model: RobotModel, mass_scale: float, com_offset: np.ndarray) -> None:
    """Scale the controller model's masses and inertias and shift its base COM, in the
    model's own context (the simulated plant is untouched)."""
    plant, ctx = model.plant, model.ctx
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
    model.refresh_inertias()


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
        self.specs = [
            ContactSpec(
                f_min=e.f_min,
                mu=e.mu,
                cop_x=(e.cop_x[0] + cfg.cop_margin, e.cop_x[1] - cfg.cop_margin),
                cop_y=(e.cop_y[0] + cfg.cop_margin, e.cop_y[1] - cfg.cop_margin),
                Q_bal=np.asarray(e.Q_bal, float),
                Q_int=np.asarray(e.Q_int, float),
                torsion=e.torsional_friction,
            )
            for e in ees
        ]
        self.K = np.array([e.K for e in ees], dtype=float).reshape(-1, 3)
        self.D = np.array([e.D for e in ees], dtype=float).reshape(-1, 3)
        self.L = np.array([e.L for e in ees], dtype=float).reshape(-1, 3)
        self.B = np.array([e.B for e in ees], dtype=float).reshape(-1, 3)
        self.K_c = np.asarray(cfg.K_c, float)
        self.D_c = np.asarray(cfg.D_c, float)
        self.L_c = np.asarray(cfg.L_c, float)
        self.B_c = np.asarray(cfg.B_c, float)
        self.Q_c = np.asarray(cfg.Q_c, float)
        self.servo = np.zeros(model.n, dtype=bool)
        for name in cfg.servo_joints:
            self.servo[model.joint_index(name)] = True
        self.tau_max = model.tau_limit * cfg.torque_limit_scale
        self.tau_max_rows = np.where(self.servo, np.inf, self.tau_max)
        self.q0 = model.q_default.copy()
        self.K_null = np.full(model.n, cfg.K_null)
        self.D_null = np.full(model.n, cfg.D_null)
        n_rows = ROWS_PER_CONTACT * model.num_ee + int(np.sum(np.isfinite(self.tau_max_rows)))
        self.solver = WrenchQpSolver(cfg.qp_solver, 6 * model.num_ee, n_rows)
        self.qp_builder = WrenchQpBuilder(
            self.specs, cfg.relax_force, cfg.relax_torque, cfg.free_weight
        )
        # End effectors pushing on nothing fixed in the impedance task (``free``).
        self.free = np.array([e.free for e in ees], dtype=bool)
        self._mg = np.concatenate((model.mass * G0, np.zeros(3)))
        self._Kc, self._Dc = self.K_c[None], self.D_c[None]
        self._Lc, self._Bc = self.L_c[None], self.B_c[None]
        self._ee_q_key: bytes | None = None
        self._R_des = np.zeros((model.num_ee, 3, 3))
        # Benchmark instrumentation (scratch, overwritten each tick): seconds per stage,
        # and an optional list that collects every QP (``toro-balance bench``).
        self.timing = {
            "plant_queries": 0.0,
            "qp_assembly": 0.0,
            "qp_solve": 0.0,
            "torque_mapping": 0.0,
        }
        self.qp_recorder: list | None = None
        # The compiled kernel (``kernel``): "native" or "numpy", per ``cfg.kernel``.
        self.kernel = "numpy"
        self._ws: native.TickWorkspace | None = None
        # Kernel programs (one call each): the plant queries on the joint tree with stage
        # 1 (``_front``, reading the state from ``_x``), and stage 2 with the native QP
        # solve and the torque mapping (``_back``). None where Python runs those steps.
        self._front: native.Program | None = None
        self._back: native.Program | None = None
        self._x = np.zeros(model.nq + model.nv)
        self._finite: native.Program | None = None  # the check of inputs_finite
        self._task_motion_rows: tuple[np.ndarray, np.ndarray] | None = None
        self._dense: native.DenseQp | None = None
        self._ws_weights: object = None  # the assignment's weights last copied into it
        self._ws_ff = False  # whether its feed-forward buffers hold nonzero values
        if cfg.kernel != "numpy" and native.available():
            self._ws = self._make_workspace()
            self.kernel = "native"
            model.attach_tree_kinematics(self._ws.b)
            self._make_programs()
        elif cfg.kernel == "native":
            raise ValueError(f"'kernel': 'native' was asked for, but {native.status()}")
        model.use_kernel = self.kernel == "native"

    def inputs_finite(self, x: np.ndarray, ref: np.ndarray) -> bool:
        """No NaN or inf in the state ``x`` and the reference ``ref`` (in the kernel when
        there is one: the entries checked one by one, cheaper than numpy's reductions)."""
        prog = self._finite
        if prog is None:
            # a non-finite entry makes the sum non-finite (and sums beyond 1e308 count too)
            return math.isfinite(x.sum() + ref.sum())
        self._x[:] = x
        self._ref[:] = ref
        return prog.run() == prog.size

    def _make_programs(self) -> None:
        ws = self._ws
        assert ws is not None
        b = ws.b
        self._ref = np.zeros_like(b["ref"])
        self._finite = native.Program([native.finite_step(self._x), native.finite_step(self._ref)])
        front = self.model.query_steps(self._x, b)
        if front is not None:
            self._front = native.Program([*front, ws.step("stage1")])
        self._dense = self.solver.native_qp(*self._qp_arrays())
        if self._dense is not None:
            self._back = native.Program(
                [
                    ws.step("stage2"),
                    self._dense.step(),
                    native.add_finite_step(self._dense.x, b["x_shift"], b["F"]),
                    ws.step("post"),
                ]
            )

    def _make_workspace(self) -> native.TickWorkspace:
        m = self.model
        keep = np.isfinite(self.tau_max_rows) & (self.tau_max_rows > 0)
        ws = native.TickWorkspace(
            m.nv,
            m.n,
            m.num_ee,
            int(m.base.floating_velocities_start_in_v()),
            m.joint_v,
            keep,
            self.servo,
            m.mass,
            self.cfg.null_space_damping,
        )
        ws.set(
            K_c=self.K_c,
            D_c=self.D_c,
            L_c=self.L_c,
            B_c=self.B_c,
            K=self.K,
            D=self.D,
            L=self.L,
            B=self.B,
            Q_c=self.Q_c,
            C=self.qp_builder.C,
            mg=self._mg,
            q0=self.q0,
            K_null=self.K_null,
            D_null=self.D_null,
            tau_max=self.tau_max,
            tau_max_rows=np.where(np.isfinite(self.tau_max_rows), self.tau_max_rows, 0.0),
        )
        return ws

    def tick(
        self,
        x: np.ndarray,
        ref: np.ndarray,
        weights: np.ndarray,
        F_warm: np.ndarray | None,
        F_fallback: np.ndarray | None,
        lost: np.ndarray | None = None,
    ) -> TickOutput:
        """Compute the actuation for state ``x``, reference vector ``ref`` and the
        (already blended) assignment ``weights`` (Psi, 6).

        ``F_fallback``: the wrench used if the QP fails (last valid solution).
        ``lost``: (Psi,) contacts known to touch nothing any more; like the free end
        effectors, the QP keeps their wrench at the impedance's (weight free_weight).
        Runs the compiled kernel when there is one (``self.kernel``), else numpy.
        """
        if self._ws is not None:
            out = self._tick_native(x, ref, weights, F_warm, F_fallback, lost)
            if out is not None:
                return out
        return self.tick_numpy(x, ref, weights, F_warm, F_fallback, lost)

    def _free(self, lost: np.ndarray | None) -> np.ndarray:
        """The end effectors whose (28) the QP keeps: the free ones and the lost."""
        return self.free if lost is None else self.free | lost

    def tick_numpy(
        self,
        x: np.ndarray,
        ref: np.ndarray,
        weights: np.ndarray,
        F_warm: np.ndarray | None,
        F_fallback: np.ndarray | None,
        lost: np.ndarray | None = None,
    ) -> TickOutput:
        """:meth:`tick` in numpy: the reference implementation of the equations."""
        m, cfg = self.model, self.cfg
        t0 = time.perf_counter()
        k = m.update(x)
        r = self.layout.unpack(ref)
        n_ee = m.num_ee

        # (19): CoM translation in world axes, hip rotation about the desired hip frame.
        R_c_des = quat_to_matrix(r["hip_q"])
        F_c_imp = impedance_wrenches(
            k.p_WC[None],
            r["com_p"][None],
            k.v_WC[None],
            r["com_v"][None],
            k.R_WB[None],
            R_c_des[None],
            k.w_WB[None],
            r["hip_w"][None],
            self._Kc,
            self._Dc,
            self._Lc,
            self._Bc,
            translation_in_world=True,
        )[0]
        # (20) for every end effector (section 4.1), plus the desired wrench F^d.
        key = r["ee_q"].tobytes()
        if key != self._ee_q_key:  # the desired orientations rarely change: cache
            self._ee_q_key, self._R_des = key, quats_to_matrices(r["ee_q"])
        targets = r["F_d"] + impedance_wrenches(
            k.p_WE,
            r["ee_p"],
            k.V_WE[:, 0:3],
            r["ee_v"],
            k.R_WE,
            self._R_des,
            k.V_WE[:, 3:6],
            r["ee_w"],
            self.K,
            self.D,
            self.L,
            self.B,
        )

        if cfg.feedforward:
            v_d, a_d = self._desired_task_motion(ref)
            if np.any(v_d) or np.any(a_d):
                ff1, ff2 = m.feedforward(
                    x, v_d, a_d, cfg.pinv_damping, cfg.coriolis_feedforward, kin=k
                )
            else:  # regulation: Lambda 0 + mu 0 = 0
                ff1, ff2 = np.zeros(6), np.zeros(6 * n_ee)
        else:
            ff1, ff2 = np.zeros(6), np.zeros(6 * n_ee)

        t1 = time.perf_counter()
        W_c = ff1 + k.G @ ff2 + self._mg - F_c_imp

        # (37)-(39): null-space posture control about the nominal posture.
        tau_null = null_space_torque(
            k.J,
            k.M22,
            null_space_pd(k.q_joints, self.q0, k.v_joints, self.K_null, self.D_null),
            cfg.null_space_damping,
        )

        qp = self.qp_builder.build(
            k.G,
            W_c,
            self.Q_c,
            k.R_WE,
            weights,
            targets,
            targets,
            J=k.J,
            ff=ff2,
            tau_offset=tau_null,
            tau_max=self.tau_max_rows,
            free=self._free(lost),
        )
        if self.qp_recorder is not None:
            self.qp_recorder.append(qp)
        t2 = time.perf_counter()
        sol = self.solver.solve(qp, F_warm)
        t3 = time.perf_counter()
        if sol.success:
            F = sol.x
        else:
            F = F_fallback if F_fallback is not None else np.zeros(6 * n_ee)

        tau = k.J.T @ (ff2 - F) + tau_null  # (35) + (37)
        tau[self.servo] = 0.0
        clamped = np.minimum(np.maximum(tau, -self.tau_max), self.tau_max)
        saturated = int(np.sum(np.abs(clamped - tau) > 1e-9))
        dc, di = residuals(k.G, W_c, F, k.R_WE, weights, targets)
        RT = np.swapaxes(k.R_WE, 1, 2)
        F_local = (RT[:, None] @ F.reshape(n_ee, 2, 3, 1)).reshape(-1)
        t4 = time.perf_counter()
        self.timing.update(
            plant_queries=t1 - t0, qp_assembly=t2 - t1, qp_solve=t3 - t2, torque_mapping=t4 - t3
        )
        return TickOutput(
            u=m.actuation_from_joint_torques(clamped),
            F_world=F,
            F_local=F_local,
            W_c=W_c,
            qp_ok=sol.success,
            qp_iterations=sol.iterations,
            qp_time_s=sol.solve_time_s,
            delta_c=dc,
            delta_int=di,
            saturated=saturated,
            p_WC=k.p_WC,
            p_WE=k.p_WE,
            R_WE=k.R_WE,
        )

    def _desired_task_motion(self, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(v_d, vdot_d) of the tasks (xdot_c, w_c, v_1, ..., v_Psi) from the reference,
        twists (linear, angular), for the feed-forward of (25)/(35)."""
        if self._task_motion_rows is None:  # where they sit in the reference (once)
            r = self.layout.unpack(np.arange(self.layout.size, dtype=float))
            rows = (
                np.concatenate((r[v], r[w], np.hstack((r[ev], r[ew])).ravel()))
                for v, w, ev, ew in (
                    ("com_v", "hip_w", "ee_v", "ee_w"),
                    ("com_a", "hip_wd", "ee_a", "ee_wd"),
                )
            )
            self._task_motion_rows = tuple(a.astype(np.intp) for a in rows)
        v_rows, a_rows = self._task_motion_rows
        return ref[v_rows], ref[a_rows]

    def _tick_native(
        self,
        x: np.ndarray,
        ref: np.ndarray,
        weights: np.ndarray,
        F_warm: np.ndarray | None,
        F_fallback: np.ndarray | None,
        lost: np.ndarray | None = None,
    ) -> TickOutput | None:
        """:meth:`tick_numpy`'s steps with the arithmetic in the compiled kernel; the
        feed-forward (when the reference moves), and the plant queries and the QP solve
        where the kernel does not run them, stay in Python. None if M22 or Lambda is not
        positive definite (numpy then)."""
        m, cfg, ws = self.model, self.cfg, self._ws
        assert ws is not None
        b = ws.b
        t0 = time.perf_counter()
        front = self._front
        if front is not None:
            self._x[:] = x
            b["ref"][:] = ref
            front.run()
            m.queried_by_kernel(x)
            moving = front.status[-1] != 0
        else:
            m.query_into(x, b)
            b["ref"][:] = ref
            moving = ws.stage1()
        if cfg.feedforward and moving:
            v_d, a_d = self._desired_task_motion(ref)
            b["ff1"][:], b["ff2"][:] = m.feedforward(
                x, v_d, a_d, cfg.pinv_damping, cfg.coriolis_feedforward, kin=m.task_rows(b)
            )
            self._ws_ff = True
        elif self._ws_ff:  # regulation: Lambda 0 + mu 0 = 0
            b["ff1"][:] = 0.0
            b["ff2"][:] = 0.0
            self._ws_ff = False
        t1 = time.perf_counter()
        free = self._free(lost)
        w = self.qp_builder.weights(weights, free)  # cached while they hold
        if w is not self._ws_weights:
            b["qb"][:], b["qi"][:], b["ub_c"][:] = w
            b["w"][:] = weights
            self._ws_weights = w
        back = self._back
        if back is not None:
            # stage 2, the QP, F = y + x_shift (finite) and the torque mapping, in one call
            ta = time.perf_counter()
            ran = back.run()
            tb = time.perf_counter()
            if back.status[0] != 0:
                return None
            if self.qp_recorder is not None:  # (post leaves the QP's buffers as they were)
                self.qp_recorder.append(self._qp_copy(free))
            sec = back.seconds
            dense = self._dense
            assert dense is not None
            if ran == back.size:
                ok, iters, t_qp = True, dense.iterations, float(sec[1] + sec[2])
                t2, t3 = tb - t_qp - float(sec[3]), tb - float(sec[3])
            else:  # the compiled solver failed: DAQP on the same QP, or the fallback
                t2 = ta + float(sec[0])
                sol = self.solver.native_result(
                    dense.status, dense.iterations, b["x_shift"], t2, self._qp_arrays()
                )
                ok, iters, t_qp = sol.success, sol.iterations, sol.solve_time_s
                b["F"][:] = sol.x if ok else self._fallback_wrench(F_fallback)
                t3 = time.perf_counter()
                ws.post()
        else:
            if not ws.stage2():
                return None
            if self.qp_recorder is not None:
                self.qp_recorder.append(self._qp_copy(free))
            t2 = time.perf_counter()
            sol = self.solver.solve_arrays(
                *self._qp_arrays(), b["x_shift"], F_warm, lambda: self._qp_copy(free)
            )
            t3 = time.perf_counter()
            ok, iters, t_qp = sol.success, sol.iterations, sol.solve_time_s
            b["F"][:] = sol.x if ok else self._fallback_wrench(F_fallback)
            ws.post()
        dc, di, saturated, drift2 = b["res"].tolist()
        t4 = time.perf_counter()
        self.timing.update(
            plant_queries=t1 - t0, qp_assembly=t2 - t1, qp_solve=t3 - t2, torque_mapping=t4 - t3
        )
        return TickOutput(
            u=m.actuation_from_joint_torques(b["tau"]),
            F_world=b["F"].copy(),
            F_local=b["F_local"].copy(),
            W_c=b["W_c"].copy(),
            qp_ok=ok,
            qp_iterations=iters,
            qp_time_s=t_qp,
            delta_c=dc,
            delta_int=di,
            saturated=int(saturated),
            p_WC=b["p_WC"].copy(),
            p_WE=b["p_WE"].copy(),
            R_WE=b["R_WE"].copy(),
            drift2=drift2,
        )

    def _fallback_wrench(self, F_fallback: np.ndarray | None) -> np.ndarray:
        """The wrench used when the QP failed: the last valid one, else zero."""
        return F_fallback if F_fallback is not None else np.zeros(6 * self.model.num_ee)

    def _qp_arrays(self) -> tuple[np.ndarray, ...]:
        """The kernel's shifted QP (H, g_s, A, lo, hi)."""
        assert self._ws is not None
        b = self._ws.b
        return b["H"], b["g_s"], b["A"], b["lo"], b["hi"]

    def _qp_copy(self, free: np.ndarray) -> QpData:
        """The kernel's QP (26)-(33) as a :class:`QpData` (copies)."""
        assert self._ws is not None
        b = self._ws.b
        nc = ROWS_PER_CONTACT * self.model.num_ee
        pinned = pinned_values(b["w"], free, b["targets"])
        return QpData(
            H=b["H"].copy(),
            g=b["g"].copy(),
            A=b["A"].copy(),
            lb=b["lb"].copy(),
            ub=b["ub"].copy(),
            blocks={"contact": slice(0, nc), "torque": slice(nc, b["A"].shape[0])},
            x_shift=b["x_shift"].copy()
            if pinned is None
            else shift_point(b["G"], b["W_c"], pinned),
            pinned=pinned,
        )
