"""A small synthetic floating-base robot built in code: a body on N six-joint legs.

Used to show that the balancer is not tied to TORO (tests, ``examples/``, and the
scaling benchmark over the number of balancing end effectors). Each leg has hip yaw,
hip roll, hip pitch, knee, ankle pitch and ankle roll joints, so the leg Jacobians are
square (the paper's Assumption 2), and a flat rectangular foot with a sole frame
``foot{k}_sole`` (z up, contact rectangle x in [-0.06, 0.06], y in [-0.04, 0.04] m, a
sphere at each corner).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.geometry import AddContactMaterial, Box, ProximityProperties, Sphere
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    JointIndex,
    ModelInstanceIndex,
    RevoluteJoint,
    SpatialInertia,
    UnitInertia,
)

from ..config import BalancerConfig, EndEffectorConfig

FOOT_X = (-0.06, 0.06)
FOOT_Y = (-0.04, 0.04)
THIGH = 0.25
SHANK = 0.25
ANKLE_HEIGHT = 0.06
KNEE_BEND = 0.6  # [rad] nominal knee flexion


def _box_inertia(mass: float, size: tuple[float, float, float]) -> SpatialInertia:
    return SpatialInertia(mass, np.zeros(3), UnitInertia.SolidBox(*size))


def _props(mu: float, stiffness: float) -> ProximityProperties:
    props = ProximityProperties()
    AddContactMaterial(
        dissipation=5.0,
        point_stiffness=stiffness,
        friction=CoulombFriction(mu, mu),
        properties=props,
    )
    props.AddProperty("material", "relaxation_time", 0.002)
    return props


def add_legged_robot(
    plant: MultibodyPlant, num_legs: int = 4, name: str = "legged", body_mass: float = 20.0
) -> ModelInstanceIndex:
    """Add the robot (before Finalize). Legs sit on a circle of radius 0.3 m."""
    if num_legs < 1:
        raise ValueError("num_legs must be >= 1")
    inst = plant.AddModelInstance(name)
    geometry = plant.geometry_source_is_registered()  # a plant without SceneGraph: no shapes
    body = plant.AddRigidBody("body", inst, _box_inertia(body_mass, (0.5, 0.4, 0.12)))
    if geometry:
        plant.RegisterVisualGeometry(
            body, RigidTransform(), Box(0.5, 0.4, 0.12), "body_visual", np.array([0.3, 0.4, 0.7, 1])
        )
    radius = 0.3
    link_mass = 1.0
    for k in range(num_legs):
        yaw = 2 * math.pi * (k + 0.5) / num_legs
        p = np.array([radius * math.cos(yaw), radius * math.sin(yaw), -0.06])
        parent_frame = plant.AddFrame(
            FixedOffsetFrame(f"hip{k}", body.body_frame(), RigidTransform(p), inst)
        )
        # Hip: yaw, roll, pitch intersect at the hip point; the pitch link is the thigh.
        prev = parent_frame
        for jn, axis in (("hip_yaw", [0, 0, 1]), ("hip_roll", [1, 0, 0])):
            link = plant.AddRigidBody(
                f"leg{k}_{jn}_link", inst, _box_inertia(0.3, (0.05, 0.05, 0.05))
            )
            plant.AddJoint(
                RevoluteJoint(f"leg{k}_{jn}", prev, link.body_frame(), np.array(axis, float))
            )
            prev = link.body_frame()
        thigh_inertia = UnitInertia.SolidBox(0.05, 0.05, THIGH).ShiftFromCenterOfMass(
            [0, 0, THIGH / 2]
        )
        thigh = plant.AddRigidBody(
            f"leg{k}_thigh", inst, SpatialInertia(link_mass, [0, 0, -THIGH / 2], thigh_inertia)
        )
        plant.AddJoint(
            RevoluteJoint(f"leg{k}_hip_pitch", prev, thigh.body_frame(), np.array([0.0, 1.0, 0.0]))
        )
        # thigh extends down THIGH from the hip; knee at its end
        shank = plant.AddRigidBody(
            f"leg{k}_shank",
            inst,
            SpatialInertia(
                link_mass,
                [0, 0, -SHANK / 2],
                UnitInertia.SolidBox(0.05, 0.05, SHANK).ShiftFromCenterOfMass([0, 0, SHANK / 2]),
            ),
        )
        knee_frame = plant.AddFrame(
            FixedOffsetFrame(
                f"leg{k}_knee_parent", thigh.body_frame(), RigidTransform([0, 0, -THIGH]), inst
            )
        )
        plant.AddJoint(
            RevoluteJoint(f"leg{k}_knee", knee_frame, shank.body_frame(), np.array([0.0, 1.0, 0.0]))
        )
        ankle_parent = plant.AddFrame(
            FixedOffsetFrame(
                f"leg{k}_ankle_parent", shank.body_frame(), RigidTransform([0, 0, -SHANK]), inst
            )
        )
        ankle_link = plant.AddRigidBody(
            f"leg{k}_ankle_link", inst, _box_inertia(0.2, (0.04, 0.04, 0.04))
        )
        plant.AddJoint(
            RevoluteJoint(
                f"leg{k}_ankle_pitch",
                ankle_parent,
                ankle_link.body_frame(),
                np.array([0.0, 1.0, 0.0]),
            )
        )
        foot = plant.AddRigidBody(
            f"leg{k}_foot",
            inst,
            SpatialInertia(
                0.5,
                [0, 0, -ANKLE_HEIGHT / 2],
                UnitInertia.SolidBox(0.12, 0.08, 0.02).ShiftFromCenterOfMass(
                    [0, 0, ANKLE_HEIGHT / 2]
                ),
            ),
        )
        plant.AddJoint(
            RevoluteJoint(
                f"leg{k}_ankle_roll",
                ankle_link.body_frame(),
                foot.body_frame(),
                np.array([1.0, 0.0, 0.0]),
            )
        )
        plant.AddFrame(
            FixedOffsetFrame(
                f"foot{k}_sole", foot.body_frame(), RigidTransform([0, 0, -ANKLE_HEIGHT]), inst
            )
        )
        if geometry:
            for link, z, size, gray in (
                (foot, -ANKLE_HEIGHT + 0.01, (0.12, 0.08, 0.02), 0.2),
                (shank, -SHANK / 2, (0.04, 0.04, SHANK), 0.8),
                (thigh, -THIGH / 2, (0.05, 0.05, THIGH), 0.8),
            ):
                plant.RegisterVisualGeometry(
                    link,
                    RigidTransform([0, 0, z]),
                    Box(*size),
                    f"{link.name()}_visual",
                    np.array([gray, gray, gray, 1.0]),
                )
        r = 0.005
        for cx in FOOT_X:
            for cy in FOOT_Y:
                if geometry:
                    plant.RegisterCollisionGeometry(
                        foot,
                        RigidTransform([cx, cy, -ANKLE_HEIGHT + r]),
                        Sphere(r),
                        f"foot{k}_corner_{cx}_{cy}",
                        _props(1.0, 1e6),
                    )
    for j in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(j))
        if joint.model_instance() == inst and joint.num_velocities() == 1:
            plant.AddJointActuator(f"{joint.name()}_motor", joint, 200.0)
    return inst


def nominal_posture(plant: MultibodyPlant, inst: ModelInstanceIndex, num_legs: int) -> None:
    """Default state: knees bent, soles flat on z = 0, body level above them."""
    for k in range(num_legs):
        plant.GetJointByName(f"leg{k}_hip_pitch", inst).set_default_angle(-KNEE_BEND / 2)
        plant.GetJointByName(f"leg{k}_knee", inst).set_default_angle(KNEE_BEND)
        plant.GetJointByName(f"leg{k}_ankle_pitch", inst).set_default_angle(-KNEE_BEND / 2)
    ctx = plant.CreateDefaultContext()
    body = plant.GetBodyByName("body", inst)
    z = min(
        plant.GetFrameByName(f"foot{k}_sole", inst).CalcPoseInWorld(ctx).translation()[2]
        for k in range(num_legs)
    )
    plant.SetDefaultFloatingBaseBodyPose(body, RigidTransform(RollPitchYaw(0, 0, 0), [0, 0, -z]))


def legged_balancer_config(num_legs: int) -> BalancerConfig:
    """Table 1 gains scaled to the robot; every foot balances."""
    ees = [
        EndEffectorConfig(
            name=f"foot{k}",
            frame=f"foot{k}_sole",
            cop_x=list(FOOT_X),
            cop_y=list(FOOT_Y),
            f_min=10.0,
        )
        for k in range(num_legs)
    ]
    return BalancerConfig(
        base_body="body",
        K_c=[800.0, 800.0, 1500.0],
        D_c=[150.0, 150.0, 100.0],  # damping ratio ~0.45 for 26-40 kg
        L_c=[150.0, 150.0, 100.0],
        B_c=[10.0, 10.0, 8.0],
        end_effectors=ees,
        servo_joints=[],
        K_null=5.0,
        D_null=0.5,
    )


def build_legged_diagram(num_legs: int = 4, pushes: list | None = None):
    """A complete diagram: the synthetic robot on a rigid floor, balanced through
    ``AddBalancingController`` alone, with optional scheduled pushes.

    Returns:
        (diagram, plant, BalancerPorts).
    """
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.framework import DiagramBuilder

    from ..config import SceneConfig
    from ..diagram import add_ground
    from ..systems.balancer import AddBalancingController
    from ..systems.disturbances import PushSchedule

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(
        MultibodyPlantConfig(
            time_step=0.001, discrete_contact_approximation="sap", contact_model="point"
        ),
        builder,
    )
    robot = add_legged_robot(plant, num_legs)
    add_ground(plant, SceneConfig())
    plant.Finalize()
    nominal_posture(plant, robot, num_legs)
    ports = AddBalancingController(builder, plant, legged_balancer_config(num_legs))
    if pushes:
        push = builder.AddSystem(PushSchedule(plant, pushes))
        builder.Connect(push.get_output_port(), plant.get_applied_spatial_force_input_port())
    return builder.Build(), plant, ports
