"""ContactMonitor: measured end-effector wrenches and fall detection from contact results."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults, MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from ..core.spatial import cross


class ContactMonitor(LeafSystem):
    """Measures what the environment applies to the robot.

    Output ``contact_wrenches``: per end effector the measured wrench (f, tau) [N, N m]
    that the environment applies, expressed in and taken about the end effector's
    contact frame (the paper's local frames). Output ``illegal_contact``: 1 when a robot
    body other than the sole plates and hands touches anything outside the robot.

    .. pydrake_system::

        name: ContactMonitor
        input_ports:
        - plant_state
        - contact_results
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
    ) -> None:
        super().__init__()
        self._plant = plant
        self._ctx = plant.CreateDefaultContext()
        self._frames = [plant.GetFrameByName(f, robot) for f in ee_frames]
        self._ee_bodies = [f.body().index() for f in self._frames]
        self._robot_bodies = set(plant.GetBodyIndices(robot))
        self._allowed = {plant.GetBodyByName(b, robot).index() for b in allowed_bodies}
        self._state = self.DeclareVectorInputPort(
            "plant_state", plant.num_positions() + plant.num_velocities()
        )
        self._contacts = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults())
        )
        n = len(self._frames)
        self.DeclareVectorOutputPort("contact_wrenches", 6 * n, self._calc_wrenches)
        self.DeclareVectorOutputPort("illegal_contact", 1, self._calc_illegal)

    def _pairs(self, context: Context):
        results: ContactResults = self._contacts.Eval(context)
        for k in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(k)
            yield info.bodyA_index(), info.bodyB_index(), info.contact_force(), info.contact_point()

    def _calc_wrenches(self, context: Context, output: BasicVector) -> None:
        self._plant.SetPositionsAndVelocities(self._ctx, self._state.Eval(context))
        n = len(self._frames)
        F = np.zeros((n, 6))
        poses = [f.CalcPoseInWorld(self._ctx) for f in self._frames]
        for a, b, f_B_W, p_W in self._pairs(context):
            for i, body in enumerate(self._ee_bodies):
                if body == b and a not in self._robot_bodies:
                    f = f_B_W
                elif body == a and b not in self._robot_bodies:
                    f = -f_B_W
                else:
                    continue
                X = poses[i]
                R_EW = X.rotation().matrix().T
                F[i, 0:3] += R_EW @ f
                F[i, 3:6] += R_EW @ cross(p_W - X.translation(), f)
        output.SetFromVector(F.reshape(-1))

    def _calc_illegal(self, context: Context, output: BasicVector) -> None:
        bad = 0.0
        for a, b, _, _ in self._pairs(context):
            for mine, other in ((a, b), (b, a)):
                if mine in self._robot_bodies and other not in self._robot_bodies:
                    if mine not in self._allowed:
                        bad = 1.0
        output.SetFromVector([bad])
