"""From a MultibodyPlant to the paper's quantities in CoM coordinates (10)-(12).

Derivation sheet: ``shared/notes/drake-mapping.md``. Drake orders the floating base's
velocities ``v_D = [w_WB; v_WB; qdot]`` and its Jacobian rows ``[w; v]``; the paper uses
``nu = [xdot_b; w_b; qdot]`` (``nu = P v_D``) and twists/wrenches ``(linear, angular)``.
This module is the one place where those orderings meet.

Quantities (all in world):

* ``Tbar`` of (10): ``(xdot_c, w_c, qdot) = Tbar nu``, its first block row is
  ``J_com P^T = [I, -x_bc^, J_bc]``.
* ``J_i`` of (12)/Appendix B: the joint columns of ``S Jbar_D_i P^T Tbar^-1``; the first
  six columns are ``G~_i^T`` (the rotated grasp block (6) transposed).
* ``M`` of (11): ``Tbar^-T (P M_D P^T) Tbar^-1`` with blocks ``m I`` and ``M22``.
* feed-forward of (25)/(35): ``Lambda vdot_d + mu v_d = calT^-T [M_D vdot_D_d + C_D v_D_d]``
  with ``calT = T Tbar P`` mapping ``v_D`` to the task velocities ``(v_c; v_1..v_Psi)``,
  ``v_D_d = calT^+ v_d`` and ``vdot_D_d = calT^+ (vdot_d - calTdot v_D_d)``, ``calT^+`` the
  damped pseudo-inverse (36). ``C_D(q, v) v_D_d`` is evaluated either exactly, by
  polarization of Drake's bias term ``b(v) = C(q, v) v`` (the Christoffel form is
  symmetric, so ``C(q, v) w = (b(v + w) - b(v - w)) / 4``), or approximately as
  ``b(v_D_d) = C(q, v_D_d) v_D_d`` (``coriolis_feedforward``).

Drake computes the multibody quantities (poses, Jacobians, mass matrix, bias terms) on
the model's own context; ``core.balance.com_coordinates`` turns them into the paper's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, JointIndex, ModelInstanceIndex

from .core.balance import base_to_world, base_to_world_into, com_coordinates, com_from_mass_matrix
from .core.spatial import skew
from .core.torque import damped_pinv


@dataclass
class Kinematics:
    """The robot's state in the paper's terms, at one (q, v)."""

    mass: float
    p_WB: np.ndarray
    R_WB: np.ndarray
    w_WB: np.ndarray
    p_WC: np.ndarray
    v_WC: np.ndarray
    p_WE: np.ndarray  # (Psi, 3)
    R_WE: np.ndarray  # (Psi, 3, 3)
    V_WE: np.ndarray  # (Psi, 6) twists (xdot, w)
    G: np.ndarray  # (6, 6 Psi) rotated grasp matrix (7)
    J: np.ndarray  # (6 Psi, n) Jacobian in CoM coordinates (12)
    J_bc: np.ndarray  # (3, n) joint columns of the CoM Jacobian
    M22: np.ndarray  # (n, n) joint block of M (11)
    q_joints: np.ndarray  # (n,)
    v_joints: np.ndarray  # (n,)
    J_D: np.ndarray  # (6 Psi, nv) frame Jacobians, Drake's row (w, v) and column order
    J_com: np.ndarray  # (3, nv) CoM Jacobian, Drake's column order
    M_D: np.ndarray  # (nv, nv) mass matrix, Drake's order

    @property
    def Tbar_inv(self) -> np.ndarray:
        """Tbar^-1 = [[I, (x_c - x_b)^, -J_bc], [0, I, 0], [0, 0, I]] of (10), (6 + n)^2
        (built on demand: the tick needs only its joint columns)."""
        n = self.J_bc.shape[1]
        T = np.eye(6 + n)
        T[0:3, 3:6] = skew(self.p_WC - self.p_WB)
        T[0:3, 6:] = -self.J_bc
        return T


class RobotModel:
    """Paper quantities from a MultibodyPlant with one floating base.

    The model owns its own plant context; ``update(x)`` fills it from a full plant
    state ``x = [q; v]``. Frames and indices are looked up once here, never per tick.

    The tick's multibody quantities come from one kinematics pass per set of joint
    positions (:meth:`joint_kinematics`, on a second context with the base at the
    identity pose), rotated to the base's pose in compiled code
    (``core.balance.base_to_world``): an estimator sharing the model
    (``BaseStateEstimator(model=...)``) and the balancer then ask Drake once per tick.

    Args:
        plant: a finalized plant holding the robot (and only the robot's DoFs).
        ee_frames: names of the end-effector contact frames (local frames T~_i).
        base_body: the floating base body (the paper's hip, frame B).
        model_instance: where to look the names up (default: any instance).
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        ee_frames: list[str],
        base_body: str,
        model_instance: ModelInstanceIndex | None = None,
    ) -> None:
        if not plant.is_finalized():
            raise ValueError("RobotModel needs a finalized MultibodyPlant")
        self.plant = plant
        self.ctx = plant.CreateDefaultContext()
        args = () if model_instance is None else (model_instance,)
        if not plant.HasBodyNamed(base_body, *args):
            raise ValueError(f"the plant has no base body named '{base_body}'")
        self.base = plant.GetBodyByName(base_body, *args)
        if not self.base.is_floating_base_body():
            raise ValueError(f"base body '{base_body}' is not a floating base")
        for f in ee_frames:
            if not plant.HasFrameNamed(f, *args):
                raise ValueError(f"the plant has no frame named '{f}'")
        self.frames = [plant.GetFrameByName(f, *args) for f in ee_frames]
        self.W = plant.world_frame()
        self.nq, self.nv = plant.num_positions(), plant.num_velocities()
        vs = self.base.floating_velocities_start_in_v()
        qs = self.base.floating_positions_start()
        base_v = list(range(vs, vs + 6))
        base_q = list(range(qs, qs + 7))
        self.joint_v = np.array([i for i in range(self.nv) if i not in base_v], dtype=np.intp)
        self.joint_q = np.array([i for i in range(self.nq) if i not in base_q], dtype=np.intp)
        if len(self.joint_v) != len(self.joint_q):
            raise ValueError("every joint besides the floating base must be 1-DoF")
        self.n = len(self.joint_v)
        # nu = v_D[perm]: (v_WB, w_WB, qdot)
        self.perm = np.concatenate(([vs + 3, vs + 4, vs + 5, vs, vs + 1, vs + 2], self.joint_v))
        self.w_idx = np.arange(vs, vs + 3)
        self.v_idx = np.arange(vs + 3, vs + 6)
        B = plant.MakeActuationMatrix()  # (nv, nu): generalized force = B u
        self.B_joint = B[self.joint_v, :]  # joint torques (paper order) = B_joint u
        if np.linalg.matrix_rank(self.B_joint) != B.shape[1]:
            raise ValueError("actuators must act on distinct 1-DoF joints")
        self.nu = B.shape[1]
        # u = B_joint^T tau for actuated joints (B_joint is a selection matrix: then the
        # product is an index, u = tau[u_rows]).
        sel = (self.B_joint == 0.0) | (self.B_joint == 1.0)
        ones = (self.B_joint == 1.0).sum(axis=0)
        self._u_rows = np.argmax(self.B_joint, axis=0) if sel.all() and (ones == 1).all() else None
        limits = np.full(self.nu, np.inf)
        for k, idx in enumerate(plant.GetJointActuatorIndices()):
            e = plant.get_joint_actuator(idx).effort_limit()
            limits[k] = e if np.isfinite(e) and e > 0 else np.inf
        self.u_limit = limits
        # Joint torque limits tau_max of (33) in paper joint order (inf: no limit row).
        self.tau_limit = np.full(self.n, np.inf)
        for j in range(self.n):
            cols = np.flatnonzero(self.B_joint[j])
            if cols.size:
                self.tau_limit[j] = limits[cols[0]]
        self.q_default = plant.GetDefaultPositions()[self.joint_q].copy()
        # Scratch and index arrays for update() (built once, no per-tick lookups).
        k = len(self.frames)
        self._row_perm = np.concatenate(
            [[6 * i + 3, 6 * i + 4, 6 * i + 5, 6 * i, 6 * i + 1, 6 * i + 2] for i in range(k)]
        ).astype(int)
        self._zero3 = np.zeros(3)
        self.mass = self.moving_mass()
        self._vs = vs
        # The hip rows of the task Jacobian calT (w_c = w_WB: constant).
        self._Jw = np.zeros((3, self.nv))
        self._Jw[:, self.w_idx] = np.eye(3)
        # The kinematics pass: a context with the base at the identity pose (its
        # velocities zero), the positions' template, the base's rows of q, and the last
        # pass (joint positions' bytes, result).
        self._ctx0 = plant.CreateDefaultContext()
        self._q0 = plant.GetPositions(self._ctx0).copy()
        self._q0[qs : qs + 7] = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._base_q = slice(qs, qs + 7)
        self._pass: tuple[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
        # Further frames the pass computes (track_frame: a sensor's), and their last
        # poses (m, 3, 4) and Jacobians (6 m, nv).
        self._tracked: list = []
        self._tracked_last: tuple[np.ndarray, np.ndarray] = (
            np.zeros((0, 3, 4)),
            np.zeros((0, self.nv)),
        )

    def contexts(self) -> tuple:
        """The model's plant contexts (the state's and the kinematics pass's): a change of
        the bodies' parameters goes into both (then :meth:`refresh_inertias`)."""
        return (self.ctx, self._ctx0)

    def refresh_inertias(self) -> None:
        """After the bodies' inertias changed in the model's contexts: the robot's mass is
        recomputed and the kinematics pass forgotten."""
        self.mass = self.moving_mass()
        self._pass = None

    def moving_mass(self) -> float:
        """The mass of the bodies moving with the floating base (the robot), from the mass
        matrix at the model's context: its (v_WB, v_WB) block is m I. Unlike the plant's
        total mass it leaves out bodies welded to the world (a user's table)."""
        i = self.base.floating_velocities_start_in_v() + 3
        return float(self.plant.CalcMassMatrix(self.ctx)[i, i])

    def com_from_mass_matrix(self, M: np.ndarray, p_WB: np.ndarray) -> np.ndarray:
        """The CoM of the bodies moving with the base, from the mass matrix ``M`` and the
        base position (``core.balance.com_from_mass_matrix``)."""
        return com_from_mass_matrix(M, np.asarray(p_WB, dtype=float), self._vs)

    @property
    def num_ee(self) -> int:
        return len(self.frames)

    def joint_names(self) -> list[str]:
        """Names of the 1-DoF joints in the paper's joint order."""
        by_v = {}
        for i in range(self.plant.num_joints()):
            j = self.plant.get_joint(JointIndex(i))
            if j.num_velocities() == 1:
                by_v[j.velocity_start()] = j.name()
        return [by_v[int(v)] for v in self.joint_v]

    def joint_index(self, name: str) -> int:
        """Index of a 1-DoF joint in the paper's joint order (q, qdot, tau)."""
        if not self.plant.HasJointNamed(name):
            raise ValueError(f"the plant has no joint named '{name}'")
        vs = self.plant.GetJointByName(name).velocity_start()
        hits = np.flatnonzero(self.joint_v == vs)
        if hits.size != 1:
            raise ValueError(f"joint '{name}' is not a 1-DoF joint of the robot")
        return int(hits[0])

    def set_state(self, x: np.ndarray) -> None:
        self.plant.SetPositionsAndVelocities(self.ctx, x)

    def track_frame(self, name: str) -> int:
        """Have the kinematics pass also compute the frame ``name``'s pose and Jacobian
        (a sensor mounted behind joints, :meth:`tracked_kinematics`); returns its index
        there."""
        frame = self.plant.GetFrameByName(name)
        for i, f in enumerate(self._tracked):
            if f.index() == frame.index():
                return i
        self._tracked.append(frame)
        self._pass = None
        return len(self._tracked) - 1

    def tracked_kinematics(self, q_joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The tracked frames' poses (m, 3, 4) and spatial velocity Jacobians (6 m, nv)
        (rows (w, v) per frame) with the base at the identity pose and the joints at
        ``q_joints``, from the same pass as :meth:`joint_kinematics`."""
        self.joint_kinematics(q_joints)
        return self._tracked_last

    def joint_kinematics(self, q_joints: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Drake's mass matrix (nv, nv), the contact frames' spatial velocity Jacobians
        (6 Psi, nv) (rows (w, v) per frame, about the frame origin) and the frames' poses
        (Psi, 3, 4) with the base at the identity pose and the joints at ``q_joints``
        (paper order): the base-frame quantities, which depend on the joint positions
        only. One Drake pass per distinct ``q_joints``: the last pass is kept and
        returned again for the same positions (do not modify the arrays)."""
        key = q_joints.tobytes()
        last = self._pass
        if last is not None and last[0] == key:
            return last[1]
        result = self._drake_pass(q_joints)
        self._pass = (key, result)
        return result

    def _drake_pass(self, q_joints: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The Drake calls of :meth:`joint_kinematics` (the tracked frames' too)."""
        plant, ctx, W = self.plant, self._ctx0, self.W
        q = self._q0.copy()
        q[self.joint_q] = q_joints
        plant.SetPositions(ctx, q)
        M = plant.CalcMassMatrix(ctx)
        X = np.array([frame.CalcPoseInWorld(ctx).GetAsMatrix34() for frame in self.frames])
        J = np.empty((6 * len(self.frames), self.nv))
        zero = self._zero3
        for i, frame in enumerate(self.frames):
            J[6 * i : 6 * i + 6] = plant.CalcJacobianSpatialVelocity(
                ctx, JacobianWrtVariable.kV, frame, zero, W, W
            )
        if self._tracked:
            X_t = np.array([f.CalcPoseInWorld(ctx).GetAsMatrix34() for f in self._tracked])
            J_t = np.vstack(
                [
                    plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, f, zero, W, W)
                    for f in self._tracked
                ]
            )
            self._tracked_last = (X_t, J_t)
        return M, J, X

    def query(
        self, x: np.ndarray, out: tuple | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Drake's multibody quantities at the plant state ``x`` (q, v): (M_D (nv, nv),
        J_D (6 Psi, nv) the contact frames' spatial velocity Jacobians in world (rows (w,
        v) per frame), p_WB, R_WB, p_WE (Psi, 3), R_WE (Psi, 3, 3)), from
        :meth:`joint_kinematics` at x's joint positions and x's base pose
        (``core.balance.base_to_world``), written into ``out`` (those six arrays) when
        given, else new arrays. The model's context is not touched."""
        M_B, J_B, X_BE = self.joint_kinematics(x[self.joint_q])
        if out is None:
            return base_to_world(M_B, J_B, X_BE, x[self._base_q], self._vs)
        base_to_world_into(M_B, J_B, X_BE, x[self._base_q], self._vs, *out)
        return out

    def update(self, x: np.ndarray) -> Kinematics:
        """All paper quantities at the plant state ``x`` (q, v): :meth:`query`, then
        ``core.balance.com_coordinates``; the model's context is left at ``x``."""
        M_D, J_D, p_WB, R_WB, p_WE, R_WE = self.query(x)
        self.plant.SetPositionsAndVelocities(self.ctx, x)
        v = x[self.nq :]
        J_com, p_WC, v_WC, V_WE, J, M22, G, J_bc = com_coordinates(
            M_D, J_D, v, p_WB, p_WE, self.mass, self._vs, self.joint_v
        )
        return Kinematics(
            mass=self.mass,
            p_WB=p_WB,
            R_WB=R_WB,
            w_WB=v[self.w_idx],
            p_WC=p_WC,
            v_WC=v_WC,
            p_WE=p_WE,
            R_WE=R_WE,
            V_WE=V_WE,
            G=G,
            J=J,
            J_bc=J_bc,
            M22=M22,
            q_joints=x[self.joint_q],
            v_joints=v[self.joint_v],
            J_D=J_D,
            J_com=J_com,
            M_D=M_D,
        )

    # ------------------------------------------------------------------ extras for tests
    def mass_matrix_com_coordinates(self, x: np.ndarray) -> np.ndarray:
        """M of (11) at ``x`` (for checks)."""
        k = self.update(x)
        self.plant.SetPositionsAndVelocities(self.ctx, x)
        M_D = self.plant.CalcMassMatrix(self.ctx)
        Mbar = M_D[np.ix_(self.perm, self.perm)]
        return k.Tbar_inv.T @ Mbar @ k.Tbar_inv

    def gravity_com_coordinates(self, x: np.ndarray) -> np.ndarray:
        """Tbar^-T gbar with gbar = -P tau_g; equals (m g0, 0, 0) by (11)."""
        k = self.update(x)
        tau_g = self.plant.CalcGravityGeneralizedForces(self.ctx)
        return k.Tbar_inv.T @ (-tau_g[self.perm])

    # ------------------------------------------------------------------ feed-forward
    def task_jacobian(self) -> np.ndarray:
        """calT (6 + 6 Psi, nv): v_D -> (xdot_c, w_c, v_1, ..., v_Psi) at the current context."""
        plant, ctx, W = self.plant, self.ctx, self.W
        rows = [
            plant.CalcJacobianCenterOfMassTranslationalVelocity(ctx, JacobianWrtVariable.kV, W, W)
        ]
        Jw = np.zeros((3, self.nv))
        Jw[:, self.w_idx] = np.eye(3)
        rows.append(Jw)
        for frame in self.frames:
            Jd = plant.CalcJacobianSpatialVelocity(
                ctx, JacobianWrtVariable.kV, frame, np.zeros(3), W, W
            )
            rows.append(Jd[3:6])
            rows.append(Jd[0:3])
        return np.vstack(rows)

    def task_bias(self, v_D: np.ndarray) -> np.ndarray:
        """calTdot v_D: the task accelerations' bias at velocity ``v_D`` (context's q).

        The CoM's comes from the bias term, as J_com comes from the mass matrix: the base
        translation's rows of the equations of motion are Newton's law for the whole
        robot, M_D[v_WB] vdot + b(v)[v_WB] = m a_com, so m Jdot_com v = b(v)[v_WB]
        (b = C(q, v) v; a test checks it against Drake's
        ``CalcBiasCenterOfMassTranslationalAcceleration``, ~8x slower here).
        """
        plant, ctx, W = self.plant, self.ctx, self.W
        plant.SetVelocities(ctx, v_D)
        out = [plant.CalcBiasTerm(ctx)[self.v_idx] / self.mass]
        out.append(np.zeros(3))  # w_c = w_WB is a generalized velocity: no bias
        for frame in self.frames:
            A = plant.CalcBiasSpatialAcceleration(
                ctx, JacobianWrtVariable.kV, frame, np.zeros(3), W, W
            )
            out.append(A.translational())
            out.append(A.rotational())
        return np.concatenate(out)

    def feedforward(
        self,
        x: np.ndarray,
        v_task_d: np.ndarray,
        vdot_task_d: np.ndarray,
        rho: float,
        coriolis: str = "polarization",
        queried: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(ff_1, ff_2): the CoM rows (6,) and end-effector rows (6 Psi,) of
        Lambda vdot_d + mu v_d, used in (25)/(29) and (33)/(35).

        Args:
            x: plant state (q, v).
            v_task_d, vdot_task_d: desired task velocity / acceleration
                (xdot_c, w_c, v_1, ..., v_Psi) (6 + 6 Psi,), twists (linear, angular).
            rho: damping of the pseudo-inverse (36).
            coriolis: "polarization" or "bias_at_desired" (module docstring).
            queried: (M_D, J_D) of :meth:`query` at this ``x``, to reuse them; queried
                here when None. The model's context is left at ``x``.
        """
        plant, ctx = self.plant, self.ctx
        M_D, J_D = self.query(x)[0:2] if queried is None else queried
        plant.SetPositionsAndVelocities(ctx, x)
        v = x[self.nq :].copy()
        # calT: rows (xdot_c, w_c, v_1, w_1, ...); J_com is M_D's v_WB rows over m.
        calT = np.vstack((M_D[self.v_idx] / self.mass, self._Jw, J_D[self._row_perm]))
        P = damped_pinv(calT, rho)  # calT^+ of (36)
        vD_d = P @ v_task_d
        vdD_d = P @ (vdot_task_d - self.task_bias(vD_d))
        if coriolis == "polarization":
            plant.SetVelocities(ctx, v + vD_d)
            b_plus = plant.CalcBiasTerm(ctx)
            plant.SetVelocities(ctx, v - vD_d)
            b_minus = plant.CalcBiasTerm(ctx)
            Cw = 0.25 * (b_plus - b_minus)
        else:
            plant.SetVelocities(ctx, vD_d)
            Cw = plant.CalcBiasTerm(ctx)
        plant.SetVelocities(ctx, v)
        h = P.T @ (M_D @ vdD_d + Cw)
        return h[0:6], h[6:]

    def actuation_from_joint_torques(self, tau: np.ndarray) -> np.ndarray:
        """Actuator inputs u (plant actuation order) from joint torques (paper order)."""
        if self._u_rows is not None:
            return tau[self._u_rows]
        return self.B_joint.T @ tau
