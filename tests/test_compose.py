"""The balancer composed into a user's own diagram: a synthetic robot, any number of feet."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from toro_balance.config import ConfigError, Push
from toro_balance.diagram import add_toro
from toro_balance.systems.balancer import AddBalancingController
from toro_balance.testing.synthetic import (
    add_legged_robot,
    build_legged_diagram,
    legged_balancer_config,
)


def _legged(num_legs: int, push: Push | None = None):
    return build_legged_diagram(num_legs, [push] if push is not None else None)


@pytest.mark.parametrize("num_legs", [2, 4, 6])
def test_synthetic_robot_balances_through_AddBalancingController(num_legs):
    diagram, plant, ports = _legged(
        num_legs, Push(body="body", start_time=0.5, duration=0.1, force_W=[0, 40, 0])
    )
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    pctx = plant.GetMyContextFromRoot(ctx)
    c0 = plant.CalcCenterOfMassPositionInWorld(pctx)
    moved = 0.0
    for t in np.arange(0.6, 3.01, 0.1):
        sim.AdvanceTo(t)
        moved = max(moved, float(np.linalg.norm(plant.CalcCenterOfMassPositionInWorld(pctx) - c0)))
    err = np.linalg.norm(plant.CalcCenterOfMassPositionInWorld(pctx) - c0)
    m = plant.CalcTotalMass(pctx)
    F = ports.contact_wrench_command.Eval(ports.balancer.GetMyContextFromRoot(ctx)).reshape(
        num_legs, 6
    )
    assert moved > 2e-3  # the push (4 N s) did move it ...
    assert err < 2e-3  # ... and the CoM impedance brought it back within 2 mm
    assert F[:, 2].sum() == pytest.approx(m * 9.81, rel=0.01)  # the feet carry m g
    assert np.all(F[:, 2] >= 10.0 - 1e-6)  # f_min of every foot


def test_AddBalancingController_errors_name_the_problem():
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.001), builder)
    add_toro(plant)
    add_legged_robot(plant, 2)
    with pytest.raises(ConfigError, match="finalize the plant"):
        AddBalancingController(builder, plant, legged_balancer_config(2))
    plant.Finalize()
    with pytest.raises(ConfigError, match="model_instance"):
        AddBalancingController(builder, plant, legged_balancer_config(2))
    cfg = legged_balancer_config(2)
    cfg.end_effectors[0].frame = "no_such_frame"
    with pytest.raises(ConfigError, match="controller_plant"):
        AddBalancingController(
            builder, plant, cfg, model_instance=plant.GetModelInstanceByName("legged")
        )


@pytest.mark.slow
def test_compose_example_runs():
    p = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "compose_your_own.py"), "--duration", "1.5"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    assert "CoM offset" in p.stdout
