"""Compose the balancer into your own Drake diagram, with your own plant and robot.

Builds a plant holding a small synthetic robot (a body on four six-joint legs, built in
code), adds a floor, and lets `AddBalancingController` wire the balancer to it. Then it
pushes the body sideways and prints how the CoM recovers.

    python examples/compose_your_own.py [--legs 4] [--meshcat]
"""

from __future__ import annotations

import argparse

import numpy as np
from pydrake.all import (
    AddMultibodyPlant,
    DiagramBuilder,
    MultibodyPlantConfig,
    Simulator,
)

from toro_balance.config import Push, SceneConfig
from toro_balance.diagram import add_ground
from toro_balance.systems.balancer import AddBalancingController
from toro_balance.systems.disturbances import PushSchedule
from toro_balance.testing.synthetic import add_legged_robot, legged_balancer_config, nominal_posture


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--legs", type=int, default=4)
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--meshcat", action="store_true")
    args = ap.parse_args()

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(
            time_step=0.001, discrete_contact_approximation="sap", contact_model="point"
        ),
        builder,
    )
    robot = add_legged_robot(plant, args.legs)  # <- your own robot goes here
    add_ground(plant, SceneConfig())
    plant.Finalize()
    nominal_posture(plant, robot, args.legs)

    config = legged_balancer_config(args.legs)  # end effectors = your contact frames
    ports = AddBalancingController(builder, plant, config)  # default planner: hold still

    push = builder.AddSystem(
        PushSchedule(plant, [Push(body="body", start_time=1.0, duration=0.1, force_W=[0, 60, 0])])
    )
    builder.Connect(push.get_output_port(), plant.get_applied_spatial_force_input_port())
    if args.meshcat:
        from pydrake.all import AddDefaultVisualization, StartMeshcat

        AddDefaultVisualization(builder, meshcat=StartMeshcat())
    diagram = builder.Build()

    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    plant_ctx = plant.GetMyContextFromRoot(ctx)
    c0 = plant.CalcCenterOfMassPositionInWorld(plant_ctx)
    if args.meshcat:
        sim.set_target_realtime_rate(1.0)
    for t in np.arange(0.5, args.duration + 1e-9, 0.5):
        sim.AdvanceTo(t)
        dc = plant.CalcCenterOfMassPositionInWorld(plant_ctx) - c0
        F = ports.contact_wrench_command.Eval(ports.balancer.GetMyContextFromRoot(ctx)).reshape(
            -1, 6
        )
        print(
            f"t = {t:3.1f} s  CoM offset {np.round(dc * 1e3, 1)} mm  foot f_z {np.round(F[:, 2], 0)} N"
        )


if __name__ == "__main__":
    main()
