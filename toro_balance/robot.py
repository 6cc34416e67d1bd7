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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, JointIndex, ModelInstanceIndex

from . import kernel
from .core.spatial import rotated_grasp_matrix, skew
from .kernel import DampedPinv


@dataclass
class TaskRows:
    """The task Jacobian's CoM rows (3, nv), the end-effector Jacobians (Drake's layout)
    and the mass matrix: what the feed-forward reads of a :class:`Kinematics`."""

    J_com: np.ndarray
    J_D: np.ndarray
    M_D: np.ndarray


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
        base_body: str = "pelvis",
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
        self.joint_v = np.array([i for i in range(self.nv) if i not in base_v])
        self.joint_q = np.array([i for i in range(self.nq) if i not in base_q])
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
        self._perm_ix = np.ix_(self.perm, self.perm)
        self._T_q = np.zeros((6 + self.n, self.n))
        self._T_q[6:] = np.eye(self.n)
        self._zero3 = np.zeros(3)
        # The joints' velocity columns: a slice when contiguous (cheaper than fancy indexing).
        jv = self.joint_v
        contiguous = bool(np.all(np.diff(jv) == 1))
        self._jv = slice(int(jv[0]), int(jv[-1]) + 1) if contiguous else jv
        self.mass = self.moving_mass()
        # The feed-forward's damped pseudo-inverse (36); in the compiled kernel when
        # use_kernel (the balancer sets it from BalancerConfig.kernel).
        self.use_kernel = True
        self._pinv: DampedPinv | None = None
        self._hip_rows = False  # whether its Jacobian holds the constant hip rows
        # The compiled joint-tree kinematics for the end effectors' poses and Jacobians,
        # writing into one set of buffers (attach_tree_kinematics); Drake's otherwise.
        self._tree: Any = None
        self._tree_b: dict[str, np.ndarray] | None = None
        self._tree_mass = False  # whether it computes the mass matrix too
        self._ctx_at_x = False  # whether ctx holds the last query_into's state
        # The state (bytes) at which the joint tree holds its kinematics (the feed-forward
        # then takes its bias terms from the tree); None: at none.
        self._tree_x: bytes | None = None
        # query_into's kernel program on the tree with M, reading the state from _qx.
        self._query_prog: kernel.Program | None = None
        self._qx = np.zeros(self.nq + self.nv)
        self._qs = qs

    def attach_tree_kinematics(self, b: dict[str, np.ndarray]) -> bool:
        """Let :meth:`query_into` compute the end-effector poses and Jacobians with the
        compiled joint-tree kinematics (``kernel.TreeKinematics``; tested against
        Drake's) when it fills these buffers (the kernel's workspace). False, and
        Drake's queries stay, without the kernel or for a tree it does not cover."""
        if not kernel.available():
            return False
        try:
            tree = self.tree_kinematics(mass_matrix=True)
        except ValueError:  # e.g. a joint the tree cannot carry off the frames' paths
            try:
                tree = self.tree_kinematics()
            except ValueError:
                return False
        vs = self.base.floating_velocities_start_in_v()
        tree.use_world_buffers(b["R_WE"], b["p_WE"], b["J_D"], vs)
        tree.use_com_buffers(b["M_D"], b["p_WC"], vs)
        self._tree_mass = tree.has_mass_matrix
        if self._tree_mass:
            tree.read_inertias(self.ctx)
            tree.use_mass_buffers(b["M_D"], vs)
            tree.use_bias_buffers(self.nv, vs)
            self._task_bias = np.zeros(6 + 6 * self.num_ee)
        self._tree, self._tree_b = tree, b
        # query_into runs query_steps itself (one definition of the sequence).
        steps = self.query_steps(self._qx, b)
        self._query_prog = kernel.Program(steps) if steps is not None else None
        return True

    def tree_kinematics(self, mass_matrix: bool = False) -> kernel.TreeKinematics:
        """The compiled joint-tree kinematics (``kernel.TreeKinematics``) of this model's
        end-effector frames below its base, its ``q`` and ``qd`` in the paper's joint
        order (``joint_q``, ``joint_v``). ValueError for a tree it does not cover."""
        return kernel.TreeKinematics(
            self.plant,
            self.base,
            self.frames,
            {int(i): k for k, i in enumerate(self.joint_q)},
            {int(i): k for k, i in enumerate(self.joint_v)},
            mass_matrix=mass_matrix,
        )

    def refresh_inertias(self) -> None:
        """After the bodies' inertias changed in the model's context: the compiled mass
        matrix reads them again, and the robot's mass is recomputed."""
        if self._tree is not None and self._tree_mass:
            self._tree.read_inertias(self.ctx)
        self.mass = self.moving_mass()

    def moving_mass(self) -> float:
        """The mass of the bodies moving with the floating base (the robot), from the mass
        matrix at the model's context: its (v_WB, v_WB) block is m I. Unlike the plant's
        total mass it leaves out bodies welded to the world (a user's table)."""
        i = self.base.floating_velocities_start_in_v() + 3
        return float(self.plant.CalcMassMatrix(self.ctx)[i, i])

    def com_from_mass_matrix(self, M: np.ndarray, p_WB: np.ndarray) -> np.ndarray:
        """The CoM of the bodies moving with the base, from the mass matrix ``M`` and the
        base position: with v's base block (w_WB, v_WB) in world, M's (v_WB, w_WB) block
        is -m [p_WC - p_WB]x (the kernel's ``tb_com_from_mass_matrix``, in numpy)."""
        vs = self.base.floating_velocities_start_in_v()
        S = M[vs + 3 : vs + 6, vs : vs + 3]
        m = np.trace(M[vs + 3 : vs + 6, vs + 3 : vs + 6]) / 3.0
        r = 0.5 * np.array([S[1, 2] - S[2, 1], S[2, 0] - S[0, 2], S[0, 1] - S[1, 0]]) / m
        return p_WB + r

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
        self._ctx_at_x = False  # (not necessarily the last query_into's state)

    def update(self, x: np.ndarray) -> Kinematics:
        """Compute all paper quantities at the plant state ``x`` (a copy of q, v).

        One pass of plant queries (pose, frame Jacobians, mass matrix), the rest batched
        in numpy. The CoM Jacobian is read off the mass matrix: the generalized momentum
        conjugate to the base's world-frame translational velocity is the total linear
        momentum, so ``M_D[v_WB rows] = m J_com`` (a test checks it against Drake's
        ``CalcJacobianCenterOfMassTranslationalVelocity``).
        """
        b = self.query_buffers()
        p_WB = self.query_into(x, b)
        v, p_WC, M_D, p_WE, J_D = b["v"], b["p_WC"], b["M_D"], b["p_WE"], b["J_D"]
        mass = self.mass
        J_com = M_D[self.v_idx] / mass
        k = len(self.frames)
        # Paper order: rows (v, w) per frame, columns nu = (v_WB, w_WB, qdot).
        J_rows = J_D[self._row_perm]
        Jn = J_rows[:, self.perm]
        V_WE = (J_rows @ v).reshape(k, 6)
        J_bc = J_com[:, self._jv]
        # Of Tbar^-1 (10) (``Kinematics.Tbar_inv``) only the joint columns
        # T_q = [-J_bc; 0; I] are needed for J (12) and M22 (11).
        T_q = self._T_q
        T_q[0:3] = -J_bc
        J = Jn[:, 6:] - Jn[:, 0:3] @ J_bc
        Mbar = M_D[self._perm_ix]
        M22 = T_q.T @ Mbar @ T_q
        return Kinematics(
            mass=mass,
            p_WB=p_WB,
            R_WB=b["R_WB"],
            w_WB=b["w_WB"],
            p_WC=p_WC,
            v_WC=J_com @ v,
            p_WE=p_WE,
            R_WE=b["R_WE"],
            V_WE=V_WE,
            G=rotated_grasp_matrix(p_WC, p_WE),
            J=J,
            J_bc=J_bc,
            M22=M22,
            q_joints=b["q_j"],
            v_joints=b["v_j"],
            J_D=J_D,
            J_com=J_com,
            M_D=M_D,
        )

    def query_buffers(self) -> dict[str, np.ndarray]:
        """Fresh arrays for :meth:`query_into` (the compiled kernel's workspace has the
        same names and shapes)."""
        k, nv, n = len(self.frames), self.nv, self.n
        shapes = {
            "v": (nv,),
            "R_WB": (3, 3),
            "p_WC": (3,),
            "M_D": (nv, nv),
            "p_WE": (k, 3),
            "R_WE": (k, 3, 3),
            "J_D": (6 * k, nv),  # rows (w, v) per frame, Drake's order
            "w_WB": (3,),
            "q_j": (n,),
            "v_j": (n,),
        }
        return {name: np.empty(shape) for name, shape in shapes.items()}

    def query_into(self, x: np.ndarray, b: dict[str, np.ndarray]) -> np.ndarray:
        """The plant queries at state ``x``, written into ``b`` (:meth:`query_buffers`, or
        the compiled kernel's ``kernel.TickWorkspace`` buffers): M_D, J_D, v, p_WC, p_WE,
        R_WE, R_WB, w_WB, q_j, v_j. Returns p_WB. :meth:`update` does the arithmetic on
        them in numpy, the kernel's stage 1 in C. Into the buffers attached with
        :meth:`attach_tree_kinematics` they come from the compiled joint tree, and the
        model's context is then not set (``feedforward`` sets it when it needs Drake)."""
        plant, ctx, W = self.plant, self.ctx, self.W
        tree = self._tree
        if tree is not None and b is self._tree_b and self._query_prog is not None:
            # The end effectors, M and the CoM from the joint tree: no Drake query, the
            # context not set (feedforward sets it when it asks Drake).
            self._qx[:] = x
            self._query_prog.run()
            self.queried_by_kernel(x)
            return tree.p_WB.copy()
        v = x[self.nq :]
        b["v"][:] = v
        if tree is not None and b is self._tree_b:
            # The end effectors from the joint tree, M from Drake (the tree does not
            # carry it), the CoM from M.
            qs = self._qs
            tree.q[:] = x[self.joint_q]
            tree.qd[:] = v[self.joint_v]
            tree.compute()
            tree.base[:] = x[qs : qs + 7]
            tree.world()  # into b["R_WE"], b["p_WE"], b["J_D"]
            b["R_WB"][:] = tree.R_WB
            plant.SetPositionsAndVelocities(ctx, x)
            b["M_D"][:] = plant.CalcMassMatrix(ctx)
            self._ctx_at_x = True
            tree.com()  # into b["p_WC"], from M_D
            self._tree_x = None
            b["w_WB"][:] = v[self.w_idx]
            b["q_j"][:] = tree.q
            b["v_j"][:] = tree.qd
            return tree.p_WB.copy()
        plant.SetPositionsAndVelocities(ctx, x)
        self._ctx_at_x = True
        X_WB = self.base.EvalPoseInWorld(ctx).GetAsMatrix34()
        b["R_WB"][:] = X_WB[:, 0:3]
        M = b["M_D"]
        M[:] = plant.CalcMassMatrix(ctx)
        b["p_WC"][:] = self.com_from_mass_matrix(M, X_WB[:, 3])
        J_D, zero = b["J_D"], self._zero3
        X = np.array([frame.CalcPoseInWorld(ctx).GetAsMatrix34() for frame in self.frames])
        b["R_WE"][:] = X[:, :, 0:3]
        b["p_WE"][:] = X[:, :, 3]
        for i, frame in enumerate(self.frames):
            J_D[6 * i : 6 * i + 6] = plant.CalcJacobianSpatialVelocity(
                ctx, JacobianWrtVariable.kV, frame, zero, W, W
            )
        b["w_WB"][:] = v[self.w_idx]
        b["q_j"][:] = x[self.joint_q]
        b["v_j"][:] = v[self.joint_v]
        return X_WB[:, 3].copy()

    def query_steps(self, x: np.ndarray, b: dict[str, np.ndarray]) -> list[kernel.Step] | None:
        """:meth:`query_into`'s compiled path as kernel program steps reading the state
        from the buffer ``x`` (nq + nv); None when :meth:`query_into` would ask Drake (no
        joint tree for ``b``, or one without the mass matrix). After running them, call
        :meth:`queried_by_kernel`."""
        tree = self._tree
        if tree is None or b is not self._tree_b or not self._tree_mass:
            return None
        v, qs = x[self.nq :], self._qs
        steps = [
            kernel.copy_step(v, b["v"]),
            kernel.gather_step(self.joint_q, x, tree.q),
            kernel.gather_step(self.joint_v, v, tree.qd),
            tree.compute_step(),
            kernel.copy_step(x[qs : qs + 7], tree.base),
            tree.world_step(),
            kernel.copy_step(tree.R_WB.ravel(), b["R_WB"].ravel()),
            tree.mass_step(),
            tree.com_step(),
            kernel.gather_step(self.w_idx, v, b["w_WB"]),
            kernel.copy_step(tree.q, b["q_j"]),
            kernel.copy_step(tree.qd, b["v_j"]),
        ]
        return steps

    def queried_by_kernel(self, x: np.ndarray) -> None:
        """The buffers were filled by :meth:`query_steps` at the state ``x`` (the model's
        context was not set to it)."""
        self._ctx_at_x = False
        self._tree_x = x.tobytes()

    def task_rows(self, b: dict[str, np.ndarray]) -> TaskRows:
        """What :meth:`feedforward` reads of a :class:`Kinematics`, from the kernel's
        buffers after stage 1 (views of J_D and M_D: use them before the next query)."""
        M_D = b["M_D"]
        return TaskRows(J_com=M_D[self.v_idx] / self.mass, J_D=b["J_D"], M_D=M_D)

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
        kin: Kinematics | TaskRows | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(ff_1, ff_2): the CoM rows (6,) and end-effector rows (6 Psi,) of
        Lambda vdot_d + mu v_d, used in (25)/(29) and (33)/(35).

        Args:
            x: plant state (q, v).
            v_task_d, vdot_task_d: desired task velocity / acceleration
                (xdot_c, w_c, v_1, ..., v_Psi) (6 + 6 Psi,), twists (linear, angular).
            rho: damping of the pseudo-inverse (36).
            coriolis: "polarization" or "bias_at_desired" (module docstring).
            kin: the result of ``update(x)`` (or of ``query_into`` + ``task_rows``) at
                this ``x``, to reuse its queries (the model's context is set to ``x``
                here when the compiled path did not set it and the joint tree does not
                hold x).
        """
        plant, ctx = self.plant, self.ctx
        if self._pinv is None or self._pinv.native != self.use_kernel:
            self._pinv = DampedPinv(6 + 6 * self.num_ee, self.nv, native=self.use_kernel)
            self._hip_rows = False
        P = self._pinv
        v = x[self.nq :].copy()
        # The joint tree holds its kinematics at x: its bias terms, no Drake context.
        on_tree = kin is not None and self._tree_x is not None and self._tree_x == x.tobytes()
        if kin is None:
            plant.SetPositionsAndVelocities(ctx, x)
            P.J[:] = self.task_jacobian()
            self._hip_rows = False
            M_D = None
        else:  # the same rows from update()'s queries at this x
            if not on_tree and not self._ctx_at_x:  # (the compiled path did not set it)
                plant.SetPositionsAndVelocities(ctx, x)
                self._ctx_at_x = True
            P.J[0:3] = kin.J_com
            if not self._hip_rows:  # w_c = w_WB: constant rows
                P.J[3:6] = 0.0
                P.J[3:6, self.w_idx] = np.eye(3)
                self._hip_rows = True
            P.J[6:] = kin.J_D[self._row_perm]
            M_D = kin.M_D
        P.factor(rho)  # calT^+ of (36), applied without forming it
        vD_d = P.apply(v_task_d)
        if on_tree:
            assert M_D is not None
            return self._feedforward_tree(P, v, vD_d, vdot_task_d, M_D, coriolis)
        vdD_d = P.apply(vdot_task_d - self.task_bias(vD_d))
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
        if M_D is None:
            M_D = plant.CalcMassMatrix(ctx)
        h = P.apply_t(M_D @ vdD_d + Cw)
        return h[0:6], h[6:]

    def _feedforward_tree(
        self,
        P: DampedPinv,
        v: np.ndarray,
        vD_d: np.ndarray,
        vdot_task_d: np.ndarray,
        M_D: np.ndarray,
        coriolis: str,
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`feedforward`'s rest with the bias terms of the compiled joint tree
        (``kernel.TreeKinematics.bias``, tested against Drake's): the task bias of
        :meth:`task_bias` and C(q, v) v at the velocities it needs."""
        tree, tb = self._tree, self._task_bias
        tree.bias_v[:] = vD_d
        tree.bias(frames=True)
        tb[0:3] = tree.bias_b[self.v_idx] / self.mass  # (w_c: no bias)
        A = tb[6:].reshape(self.num_ee, 6)
        A[:, 0:3] = tree.bias_A[:, 3:6]  # (v, w) per frame
        A[:, 3:6] = tree.bias_A[:, 0:3]
        vdD_d = P.apply(vdot_task_d - tb)
        if coriolis == "polarization":
            tree.bias_v[:] = v + vD_d
            tree.bias(frames=False)
            Cw = tree.bias_b.copy()
            tree.bias_v[:] = v - vD_d
            tree.bias(frames=False)
            Cw -= tree.bias_b
            Cw *= 0.25
        else:
            Cw = tree.bias_b.copy()  # at vD_d, from above
        h = P.apply_t(M_D @ vdD_d + Cw)
        return h[0:6], h[6:]

    def actuation_from_joint_torques(self, tau: np.ndarray) -> np.ndarray:
        """Actuator inputs u (plant actuation order) from joint torques (paper order)."""
        if self._u_rows is not None:
            return tau[self._u_rows]
        return self.B_joint.T @ tau
