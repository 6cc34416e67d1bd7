"""ContactMonitor: measured end-effector wrenches and fall detection from contact results."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ContactResults, MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from ..core.spatial import cross

_YZX, _ZXY = [1, 2, 0], [2, 0, 1]  # (a x b) = a_yzx b_zxy - a_zxy b_yzx


class ContactMonitor(LeafSystem):
    """Measures what the environment applies to the robot.

    Output ``contact_wrenches``: per end effector the measured wrench (f, tau) [N, N m]
    that the environment applies, expressed in and taken about the end effector's
    contact frame (the paper's local frames). Output ``illegal_contact``: 1 when a robot
    body other than the sole plates and hands touches anything outside the robot.

    End effectors listed in ``grasped`` hold an object through a constraint (the box's
    weld), which contact results do not report. Their wrench is read as a wrist
    force/torque sensor would: from the reaction of the joint that welds the end
    effector's body to the arm (input ``reaction_forces``, declared only then), minus
    the body's own weight, quasi-statically (the body's inertia is neglected).

    .. pydrake_system::

        name: ContactMonitor
        input_ports:
        - plant_state
        - contact_results
        - reaction_forces (only with grasped end effectors)
        output_ports:
        - contact_wrenches
        - illegal_contact
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        robot: ModelInstanceIndex,
        ee_frames: list[str],
        allowed_bodies: list[str],
        grasped: list[int] | None = None,
    ) -> None:
        super().__init__()
        self._plant = plant
        self._ctx = plant.CreateDefaultContext()
        self._frames = [plant.GetFrameByName(f, robot) for f in ee_frames]
        # Body indices as ints (comparing and hashing pydrake's BodyIndex costs more).
        self._ee_bodies = [int(f.body().index()) for f in self._frames]
        self._robot_bodies = {int(b) for b in plant.GetBodyIndices(robot)}
        self._allowed = {int(plant.GetBodyByName(b, robot).index()) for b in allowed_bodies}
        self._state = self.DeclareVectorInputPort(
            "plant_state", plant.num_positions() + plant.num_velocities()
        )
        self._contacts = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults())
        )
        # Grasped end effectors: (index, the joint whose child is the end effector's body,
        # that body's weight [N] and COM in its frame; constant).
        self._grasps = []
        g = plant.gravity_field().gravity_vector()
        for i in grasped or []:
            body = self._frames[i].body()
            joints = [
                plant.get_joint(j)
                for j in plant.GetJointIndices(robot)
                if plant.get_joint(j).child_body().index() == body.index()
            ]
            if len(joints) != 1:
                raise ValueError(f"ContactMonitor: no joint carries '{body.name()}'")
            M = body.CalcSpatialInertiaInBodyFrame(self._ctx)
            self._grasps.append((i, joints[0], body, M.get_mass() * g, M.get_com()))
        if self._grasps:
            self._reactions = self.DeclareAbstractInputPort(
                "reaction_forces", AbstractValue.Make([SpatialForce()])
            )
        n = len(self._frames)
        self.DeclareVectorOutputPort("contact_wrenches", 6 * n, self._calc_wrenches)
        self.DeclareVectorOutputPort("illegal_contact", 1, self._calc_illegal)

    @property
    def grasped(self) -> list[int]:
        """Indices of the end effectors measured through their weld's reaction."""
        return [grasp[0] for grasp in self._grasps]

    def _bodies(self, context: Context):
        """(info, body A, body B) per point contact, the indices as ints."""
        results: ContactResults = self._contacts.Eval(context)
        for k in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(k)
            yield info, int(info.bodyA_index()), int(info.bodyB_index())

    def _calc_wrenches(self, context: Context, output: BasicVector) -> None:
        self._plant.SetPositionsAndVelocities(self._ctx, self._state.Eval(context))
        n = len(self._frames)
        F = np.zeros((n, 6))
        # Per end effector, the environment's forces on its body summed in world (f) and
        # their moments about the world origin (p x f); taken to the contact frame once.
        rows, forces, points = [], [], []
        robot = self._robot_bodies
        for info, a, b in self._bodies(context):
            if (a in robot) == (b in robot):
                continue  # the robot on itself, or the environment on itself
            for i, body in enumerate(self._ee_bodies):
                if body == b:
                    rows.append(i)
                    forces.append(info.contact_force())
                elif body == a:
                    rows.append(i)
                    forces.append(-info.contact_force())
                else:
                    continue
                points.append(info.contact_point())
        poses = [f.CalcPoseInWorld(self._ctx) for f in self._frames]
        if rows:
            fs, ps = np.array(forces), np.array(points)
            # Sums per end effector through a selection matrix, the moments p x f by
            # columns (np.add.at and np.cross cost more for a handful of rows).
            S = np.zeros((n, len(rows)))
            S[rows, np.arange(len(rows))] = 1.0
            f_W = S @ fs
            m_W = S @ (ps[:, _YZX] * fs[:, _ZXY] - ps[:, _ZXY] * fs[:, _YZX])
            for i in set(rows):
                X = poses[i]
                R_EW = X.rotation().matrix().T
                F[i, 0:3] = R_EW @ f_W[i]
                F[i, 3:6] = R_EW @ (m_W[i] - cross(X.translation(), f_W[i]))
        if self._grasps:
            reactions = self._reactions.Eval(context)
            for i, joint, body, f_g, p_BCm in self._grasps:
                # On the body: the arm's reaction (at and in the joint's child frame Jc)
                # and gravity; the grasp supplies the rest of a static balance.
                X_WJ = joint.frame_on_child().CalcPoseInWorld(self._ctx)
                R_WJ = X_WJ.rotation().matrix()
                Fj = reactions[int(joint.index())]
                f_arm = R_WJ @ Fj.translational()
                p_cm = body.EvalPoseInWorld(self._ctx) @ p_BCm
                X = poses[i]
                p_E = X.translation()
                f = -(f_arm + f_g)
                tau = -(
                    R_WJ @ Fj.rotational()
                    + cross(X_WJ.translation() - p_E, f_arm)
                    + cross(p_cm - p_E, f_g)
                )
                R_EW = X.rotation().matrix().T
                F[i, 0:3] += R_EW @ f
                F[i, 3:6] += R_EW @ tau
        output.SetFromVector(F.reshape(-1))

    def _calc_illegal(self, context: Context, output: BasicVector) -> None:
        bad = 0.0
        for _, a, b in self._bodies(context):
            for mine, other in ((a, b), (b, a)):
                if mine in self._robot_bodies and other not in self._robot_bodies:
                    if mine not in self._allowed:
                        bad = 1.0
        output.SetFromVector([bad])
