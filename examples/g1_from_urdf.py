"""Your own robot from a URDF: the Unitree G1 (29 joints, 33 kg) that the PyPI package
`example-robot-data` ships, balanced with gains derived from its model, with simulated
sensors and the base-state estimator in the loop. It stands, then shifts its CoM 3 cm
to the left.

    pip install example-robot-data
    python examples/g1_from_urdf.py [--meshcat] [--true-state]

``--true-state`` feeds the balancer the simulator's state (no sensors, no estimator):
the balancer alone on your robot.
"""

from __future__ import annotations

import sys

import numpy as np
from pydrake.all import AddMultibodyPlant, DiagramBuilder, MultibodyPlantConfig, Simulator

import toro_balance as tb

SOLES = [
    tb.ContactSite(
        name=f"{s}_foot",
        frame=f"{s}_sole",
        body=f"{s}_ankle_roll_link",
        offset=[0, 0, -0.035],
        cop_x=[-0.05, 0.12],
        cop_y=[-0.025, 0.025],
    )
    for s in ("left", "right")
]  # fmt: skip (the URDF's four sole spheres per foot, r 5 mm, at z -0.03)
POSTURE = {f"{s}_{j}": a for s in ("left", "right") for j, a in
           (("hip_pitch_joint", -0.3), ("knee_joint", 0.6), ("ankle_pitch_joint", -0.3),
            ("elbow_joint", 0.8))}  # fmt: skip


def build(plan=None, pushes=(), estimator=True, meshcat=None, **balancer_overrides):
    """The G1 on a floor with the balancer (and sensors and estimator); (diagram, plant)."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.001), builder)
    share = tb.example_robot_data()
    urdf = f"{share}/robots/g1_description/urdf/g1_29dof_rev_1_0.urdf"
    robot = tb.load_robot(plant, urdf, SOLES, packages={"example-robot-data": share})
    tb.add_ground(plant, tb.SceneConfig())
    plant.Finalize()
    tb.stand_on_ground(plant, robot.instance, "pelvis", POSTURE, [c.frame for c in SOLES])
    config = tb.derive_balancer_config(plant, "pelvis", SOLES)
    for key, value in balancer_overrides.items():
        setattr(config, key, value)
    ports = tb.AddBalancingController(
        builder, plant, config, planner_config=plan, connect_state=not estimator
    )
    if estimator:
        joints = ports.balancer.model.joint_names()
        sensors = tb.AddSensors(builder, plant, robot.instance, joints, "imu_in_pelvis",
                                contact_frames=[c.frame for c in SOLES])  # fmt: skip
        tb.AddBaseStateEstimator(builder, ports, sensors)
    if pushes:
        push = builder.AddSystem(tb.PushSchedule(plant, list(pushes)))
        builder.Connect(push.get_output_port(), plant.get_applied_spatial_force_input_port())
    if meshcat is not None:
        from pydrake.visualization import AddDefaultVisualization

        AddDefaultVisualization(builder, meshcat=meshcat)
    return builder.Build(), plant


if __name__ == "__main__":
    from pydrake.geometry import StartMeshcat

    shift = [tb.Waypoint(time=1.0), tb.Waypoint(time=3.0, offset_W=[0.0, 0.03, 0.0])]
    diagram, plant = build(tb.PlannerConfig(com_waypoints=shift), estimator="--true-state" not in sys.argv,
                           meshcat=StartMeshcat() if "--meshcat" in sys.argv else None)  # fmt: skip
    simulator = Simulator(diagram)
    context = plant.GetMyContextFromRoot(simulator.get_mutable_context())
    for t in np.arange(0.5, 5.01, 0.5):
        simulator.AdvanceTo(t)
        print(f"t {t:.1f} s  CoM {np.round(plant.CalcCenterOfMassPositionInWorld(context), 4)}")
