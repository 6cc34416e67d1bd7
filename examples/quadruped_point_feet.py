"""A quadruped on four point contacts: Solo12 (2.5 kg, 12 joints) from the PyPI package
`example-robot-data`, the same balancer with `contact="point"` feet (friction pyramid
and f_min, no moment), sensors and estimator in the loop. It shifts its CoM 3 cm
forward within its support polygon.

A point contact's frame must have its z axis along the ground normal in the standing
posture: here the feet frames are the lower legs', which the posture holds vertical
(knee = -hip).

    pip install example-robot-data
    python examples/quadruped_point_feet.py
"""

from __future__ import annotations

import numpy as np
from pydrake.all import AddMultibodyPlant, DiagramBuilder, MultibodyPlantConfig, Simulator

import toro_balance as tb

LEGS = ("FL", "FR", "HL", "HR")
FEET = [tb.ContactSite(name=f"{leg}_foot", frame=f"{leg}_contact", body=f"{leg}_FOOT",
                       contact="point") for leg in LEGS]  # fmt: skip
POSTURE = {f"{leg}_{j}": s * a for leg in LEGS for s in ((1.0,) if leg[0] == "F" else (-1.0,))
           for j, a in (("HFE", 0.6), ("KFE", -0.6))}  # fmt: skip


def build(plan=None, estimator=True):
    """Solo12 on a floor with the balancer (and sensors and estimator); (diagram, plant)."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.001), builder)
    share = tb.example_robot_data()
    urdf = f"{share}/robots/solo_description/robots/solo12.urdf"
    robot = tb.load_robot(plant, urdf, FEET, packages={"example-robot-data": share})
    tb.add_ground(plant, tb.SceneConfig())
    plant.Finalize()
    tb.stand_on_ground(plant, robot.instance, "base_link", POSTURE, [f.frame for f in FEET])
    config = tb.derive_balancer_config(plant, "base_link", FEET)
    ports = tb.AddBalancingController(
        builder, plant, config, planner_config=plan, connect_state=not estimator
    )
    if estimator:
        joints = ports.balancer.model.joint_names()
        sensors = tb.AddSensors(builder, plant, robot.instance, joints, "base_link",
                                contact_frames=[f.frame for f in FEET])  # fmt: skip
        tb.AddBaseStateEstimator(builder, ports, sensors)
    return builder.Build(), plant


if __name__ == "__main__":
    shift = [tb.Waypoint(time=1.0), tb.Waypoint(time=3.0, offset_W=[0.03, 0.0, 0.0])]
    diagram, plant = build(tb.PlannerConfig(com_waypoints=shift))
    simulator = Simulator(diagram)
    context = plant.GetMyContextFromRoot(simulator.get_mutable_context())
    for t in np.arange(0.5, 5.01, 0.5):
        simulator.AdvanceTo(t)
        print(f"t {t:.1f} s  CoM {np.round(plant.CalcCenterOfMassPositionInWorld(context), 4)}")
