"""Meshcat layers for the balancer: commanded wrench arrows, CoM, CoP, support polygon.

Each layer lives under its own Meshcat path, so it can be toggled in the viewer's
scene tree (Open Controls -> Scene -> toro_balance):

* ``/toro_balance/wrench_cmd/<ee>``: F^opt's force at each end effector (1 m per
  ``NEWTONS_PER_METER`` N, the measured forces' scale);
* ``/toro_balance/com`` (red) and ``/toro_balance/com_desired`` (green), and their
  ground projections ``com_ground`` / ``com_desired_ground``;
* ``/toro_balance/cop/<ee>``: the commanded CoP of each end effector with a normal force;
* ``/toro_balance/support_polygon``: the convex hull of the balancing feet's rectangles
  projected on the ground.

Measured contact forces are Drake's ContactVisualizer (:func:`add_robot_visualization`,
with the robot's visualizer), at the same scale: the robot's weight is 0.75 m of arrow
in all, less than its height. The camera starts at the robot's front left, 3 m from it.
Everything is also written into a Meshcat recording when one is running
(``time_in_recording``), so ``--html`` replays show it.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Cylinder, Meshcat, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Context, DiagramBuilder, EventStatus
from pydrake.visualization import ApplyVisualizationConfig, VisualizationConfig

from ..config import EndEffectorConfig
from ..core.contact import convex_hull_2d
from ..signals import ReferenceLayout
from .leaf import SUCCEEDED, Leaf

ROOT = "/toro_balance"
NEWTONS_PER_METER = 1000.0  # the scale of every force arrow [N/m]
FORCE_SCALE = 1.0 / NEWTONS_PER_METER  # [m/N]
NEWTON_METERS_PER_METER = 100.0  # the scale of the measured contact moments [N m/m]


def add_robot_visualization(
    builder: DiagramBuilder, plant: MultibodyPlant, meshcat: Meshcat, base_body: str
) -> None:
    """Drake's robot visualizers (``ApplyVisualizationConfig``) with the measured contact
    forces at ``NEWTONS_PER_METER``, and the camera at the robot's front left, 3 m from
    its base at the default pose, looking at it."""
    ApplyVisualizationConfig(VisualizationConfig(publish_contacts=False), builder, meshcat=meshcat)
    ContactVisualizer.AddToBuilder(
        builder,
        plant,
        meshcat,
        ContactVisualizerParams(
            newtons_per_meter=NEWTONS_PER_METER, newton_meters_per_meter=NEWTON_METERS_PER_METER
        ),
    )
    ctx = plant.CreateDefaultContext()
    p = plant.GetBodyByName(base_body).EvalPoseInWorld(ctx).translation()
    target = np.array([p[0], p[1], 0.8 * p[2]])
    # Front left: along +x (the robot's forward) and +y (its left), a little above.
    meshcat.SetCameraPose(target + np.array([2.1, 2.0, 0.6]), target)


class BalanceVisualizer(Leaf):
    """Publishes the balancer's layers to Meshcat at ``period``.

    .. pydrake_system::

        name: BalanceVisualizer
        input_ports:
        - robot_state
        - reference
        - contact_wrench_command
        - task_assignment
    """

    def __init__(
        self,
        meshcat: Meshcat,
        robot_plant: MultibodyPlant,
        end_effectors: list[EndEffectorConfig],
        period: float = 1.0 / 32.0,
    ) -> None:
        super().__init__()
        self._meshcat = meshcat
        self._plant = robot_plant
        self._ctx = robot_plant.CreateDefaultContext()
        self._ees = end_effectors
        self._frames = [robot_plant.GetFrameByName(e.frame) for e in end_effectors]
        n = len(end_effectors)
        self._layout = ReferenceLayout(n)
        nx = robot_plant.num_positions() + robot_plant.num_velocities()
        self._x = self.DeclareVectorInputPort("robot_state", nx)
        self._ref = self.DeclareVectorInputPort("reference", self._layout.size)
        self._F = self.DeclareVectorInputPort("contact_wrench_command", 6 * n)
        self._w = self.DeclareVectorInputPort("task_assignment", 6 * n)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._publish)
        self.DeclareInitializationPublishEvent(self._publish)
        self._setup()

    def _setup(self) -> None:
        m = self._meshcat
        m.SetObject(f"{ROOT}/com", Sphere(0.025), Rgba(0.9, 0.1, 0.1, 1.0))
        m.SetObject(f"{ROOT}/com_desired", Sphere(0.02), Rgba(0.1, 0.8, 0.2, 0.8))
        m.SetObject(f"{ROOT}/com_ground", Sphere(0.015), Rgba(0.9, 0.1, 0.1, 1.0))
        m.SetObject(f"{ROOT}/com_desired_ground", Sphere(0.012), Rgba(0.1, 0.8, 0.2, 0.8))
        for e in self._ees:
            # A unit-length cylinder along its z, scaled to the force's length.
            m.SetObject(
                f"{ROOT}/wrench_cmd/{e.name}/arrow", Cylinder(0.008, 1.0), Rgba(0.1, 0.3, 0.9, 0.9)
            )
            m.SetObject(f"{ROOT}/cop/{e.name}", Sphere(0.012), Rgba(1.0, 0.6, 0.0, 1.0))

    def _publish(self, context: Context) -> EventStatus:
        t = context.get_time()
        m = self._meshcat
        self._plant.SetPositionsAndVelocities(self._ctx, self._x.Eval(context))
        com = self._plant.CalcCenterOfMassPositionInWorld(self._ctx)
        r = self._layout.unpack(self._ref.Eval(context))
        des = r["com_p"]
        m.SetTransform(f"{ROOT}/com", RigidTransform(com), t)
        m.SetTransform(f"{ROOT}/com_desired", RigidTransform(des), t)
        m.SetTransform(f"{ROOT}/com_ground", RigidTransform([com[0], com[1], 0.002]), t)
        m.SetTransform(f"{ROOT}/com_desired_ground", RigidTransform([des[0], des[1], 0.002]), t)
        F = self._F.Eval(context).reshape(-1, 6)
        w = self._w.Eval(context).reshape(-1, 6)
        corners = []
        for i, (e, frame) in enumerate(zip(self._ees, self._frames, strict=True)):
            X = frame.CalcPoseInWorld(self._ctx)
            R = X.rotation().matrix()
            f_W = R @ F[i, 0:3]
            n = float(np.linalg.norm(f_W))
            path = f"{ROOT}/wrench_cmd/{e.name}"
            if n > 1e-3:
                z = f_W / n
                Rz = RotationMatrix.MakeFromOneVector(z, 2)
                length = n * FORCE_SCALE
                m.SetTransform(path, RigidTransform(Rz, X.translation()), t)
                m.SetTransform(f"{path}/arrow", RigidTransform([0, 0, 0.5 * length]), t)
                m.SetProperty(f"{path}/arrow", "scale", [1.0, 1.0, length], t)
            else:
                m.SetProperty(f"{path}/arrow", "scale", [1.0, 1.0, 1e-6], t)
            fz = F[i, 2]
            if fz > 1.0:
                p_local = np.array([-F[i, 4] / fz, F[i, 3] / fz, 0.0])
                m.SetTransform(f"{ROOT}/cop/{e.name}", RigidTransform(X @ p_local), t)
            if np.all(w[i] >= 0.999):  # fully balancing: part of the support polygon
                for cx in e.cop_x:
                    for cy in e.cop_y:
                        corners.append((X @ np.array([cx, cy, 0.0]))[0:2])
        if len(corners) >= 3:
            hull = convex_hull_2d(np.array(corners))
            loop = np.vstack((hull, hull[0:1]))
            verts = np.vstack((loop.T, np.full(len(loop), 0.003)))
            m.SetLine(f"{ROOT}/support_polygon", verts, 3.0, Rgba(1.0, 0.9, 0.1, 1.0))
        return SUCCEEDED


class MeshcatCommands(Leaf):
    """Interactive inputs from the Meshcat page: CoM offset sliders and a push button.

    Outputs ``com_offset`` (3) [m] (added to the planner's desired CoM) and
    ``applied_spatial_force`` (a push of the slider's impulse over 0.1 s at the pelvis,
    horizontal, in the slider's direction [deg] from +x, each time "Push" is clicked).
    """

    PUSH_DURATION = 0.1

    def __init__(self, meshcat: Meshcat, pelvis_index, period: float = 0.01) -> None:
        super().__init__()
        from pydrake.common.value import AbstractValue
        from pydrake.multibody.plant import ExternallyAppliedSpatialForce

        self._m = meshcat
        self._pelvis = pelvis_index
        for axis in "xyz":
            meshcat.AddSlider(f"CoM offset {axis} [m]", -0.15, 0.15, 0.005, 0.0)
        meshcat.AddSlider("push direction [deg]", -180.0, 180.0, 5.0, 90.0)
        meshcat.AddSlider("push impulse [N s]", 0.0, 40.0, 1.0, 10.0)
        meshcat.AddButton("Push")
        # [clicks seen, push start time, force x, force y]
        self._state = self.DeclareDiscreteState(np.array([0.0, -1.0, 0.0, 0.0]))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._poll)
        self.DeclareVectorOutputPort("com_offset", 3, self._offset)
        self._Force = ExternallyAppliedSpatialForce
        self.DeclareAbstractOutputPort(
            "applied_spatial_force",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._force,
        )

    def _poll(self, context: Context, state) -> None:
        s = context.get_discrete_state(self._state).get_value().copy()
        clicks = self._m.GetButtonClicks("Push")
        if clicks > s[0]:
            ang = np.radians(self._m.GetSliderValue("push direction [deg]"))
            f = self._m.GetSliderValue("push impulse [N s]") / self.PUSH_DURATION
            s[:] = [clicks, context.get_time(), f * np.cos(ang), f * np.sin(ang)]
        state.get_mutable_discrete_state(self._state).SetFromVector(s)

    def _offset(self, context: Context, output) -> None:
        output.SetFromVector([self._m.GetSliderValue(f"CoM offset {a} [m]") for a in "xyz"])

    def _force(self, context: Context, output) -> None:
        from pydrake.multibody.math import SpatialForce

        s = context.get_discrete_state(self._state).get_value()
        forces = []
        if s[1] >= 0 and s[1] <= context.get_time() < s[1] + self.PUSH_DURATION:
            F = self._Force()
            F.body_index = self._pelvis
            F.p_BoBq_B = np.zeros(3)
            F.F_Bq_W = SpatialForce(np.zeros(3), np.array([s[2], s[3], 0.0]))
            forces.append(F)
        output.set_value(forces)
