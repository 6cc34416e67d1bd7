"""Injected faults: the robot stays up or degrades as documented."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import run_scenario
from pydrake.systems.analysis import Simulator

from toro_balance.analysis import com_trajectory
from toro_balance.config import load_scenario
from toro_balance.diagram import build_diagram
from toro_balance.resources import scenario_path
from toro_balance.signals import DIAG

MG = 76.4 * 9.81


@pytest.mark.slow
def test_imu_yaw_drift_2deg_per_s_for_a_minute():
    """60 s at 2 deg/s: the IMU's orientation turns 120 deg about the world's vertical.
    The estimate takes the yaw from the feet and only the tilt (R^T e_z) and the
    body-frame rate from the IMU, so it stays within the paper's 0.01 m / 0.25 deg
    (section 4.2) throughout."""
    _, s = run_scenario("stand", f"sensors.imu.yaw_drift_rate={math.radians(2.0)}", duration=60.0)
    assert not s["fell"]
    assert s["estimator_orientation_error_max_deg"] < 0.25
    assert s["estimator_position_error_max_m"] < 0.01


@pytest.mark.slow
def test_three_times_nominal_sensor_noise():
    _, s = run_scenario(
        "stand",
        "sensors.imu.orientation_noise_deg=0.15",
        "sensors.imu.gyro_noise=0.006",
        "sensors.encoders.position_noise=6e-5",
        "sensors.encoders.velocity_noise=6e-3",
        duration=5.0,
    )
    assert not s["fell"]
    assert s["com_error_max_m"] < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("scale", [0.9, 1.1])
def test_controller_mass_off_by_ten_percent(scale):
    """The gravity term m g0 of (25) is off by 0.1 m g: statically the CoM spring takes
    it up, a vertical error of about 0.1 m g / K_c,z (= 25 mm with Table 1's 3000 N/m).
    First-order estimate (the legs' kinematics change with the height): within 35 %."""
    result, s = run_scenario("stand", f"controller.balancer.model_mass_scale={scale}", duration=5.0)
    assert not s["fell"]
    t, com, des = com_trajectory(result)
    dz = (com - des)[t >= 4.0, 2].mean()
    expected = (scale - 1.0) * MG / 3000.0  # too heavy a model pushes the CoM up
    assert dz == pytest.approx(expected, rel=0.35)


@pytest.mark.slow
def test_controller_com_off_by_2cm():
    _, s = run_scenario(
        "stand", "controller.balancer.model_com_offset=[0.02, 0.0, 0.0]", duration=5.0
    )
    assert not s["fell"]
    assert s["hip_error_max_deg"] < 5.0


@pytest.mark.slow
def test_ground_friction_below_the_controllers_assumption():
    """Ground friction 0.3 while the controller's pyramid assumes 0.4, and a 10 N s push."""
    _, s = run_scenario(
        "stand",
        "scene.ground_friction=0.3",
        "disturbances.pushes=[{body: pelvis, start_time: 1.0, duration: 0.1, force_W: [0, 100, 0]}]",
        duration=4.0,
    )
    assert not s["fell"]


@pytest.mark.slow
def test_one_foot_on_a_2cm_step():
    """diagrams/step.yaml: the left sole starts 2 cm up, on the block, both soles flat;
    the CoM goes 0.06 m over the stepped foot and back. Thresholds: the tracking bound
    of the flat-ground shift (a 5 mm budget, cf. the 1.6 mm of test_balancer), and each
    foot keeps more than f_min = 50 N (Table 1) in the measured wrench."""
    result, s = run_scenario("step")
    assert not s["fell"]
    st = result.station
    plant = st.robot_plant
    ts, xs = result.logs["state"]
    ctx = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(ctx, xs[-1])
    z = {
        f: plant.GetFrameByName(f).CalcPoseInWorld(ctx).translation()[2]
        for f in ("l_sole", "r_sole")
    }
    assert z["l_sole"] == pytest.approx(0.02, abs=2e-3)  # on the step (sinks < 2 mm)
    assert z["r_sole"] == pytest.approx(0.0, abs=2e-3)
    assert s["com_error_max_m"] < 0.005
    for foot in ("l_foot", "r_foot"):
        assert s["contacts"][foot]["fz_min"] > 50.0
    # The weight moved over the stepped foot and back.
    assert s["contacts"]["l_foot"]["fz_max"] > 0.7 * MG


@pytest.mark.slow
@pytest.mark.parametrize("supervised", [True, False])
def test_right_hand_loses_the_bar_during_redundancy_right(supervised):
    """The bar gives way at 2.0 s, mid-shift (CoM at y = -0.065 m, moving right at
    0.08 m/s; its capture point still inside the right foot). Supervised (default), the
    balancer declares the hand lost once it is 2 cm off its contact, blends it to
    interaction in 50 ms, drops its F^d and holds the CoM where it is, inside the feet's
    support polygon: the robot stays up, on its feet. Unsupervised, the QP keeps
    commanding the vanished hand force and the CoM keeps going for y = -0.17 m, beyond
    the right foot: the robot falls (documented degradation)."""
    overrides = ["scene.support_bar.release_time=2.0"]
    if not supervised:
        overrides.append("controller.balancer.contact_loss_distance=0")
    result, s = run_scenario("redundancy_right", *overrides, duration=5.0)
    if not supervised:
        assert s["fell"]
        return
    assert not s["fell"]
    assert s["contacts_lost"] == 1
    # The feet carry the whole weight again (the hand no longer pushes), within 2 %.
    fz = s["contacts"]["r_foot"]["fz_final"] + s["contacts"]["l_foot"]["fz_final"]
    assert fz == pytest.approx(MG, rel=0.02)
    tw, W = result.logs["wrench_command"]
    assert abs(np.mean(W[tw >= 4.5, 6 * 2 + 2])) < 5.0  # the hand commands ~nothing
    # The CoM settles inside the support polygon (feet at y = +-0.113 m, half width
    # 0.045 m) and stays still: |y| well inside the right foot's outer edge.
    t, com, _ = com_trajectory(result)
    late = t >= 4.0
    assert com[late, 1].min() > -0.158 + 0.03
    assert np.ptp(com[late, 1]) < 0.01


def test_nan_injected_into_a_running_diagram():
    """NaN in the reference for 20 ms of a running diagram: safe mode, finite torques,
    control resumes and the robot stays up."""
    st = build_diagram(
        load_scenario(scenario_path("stand"), ["duration=2.0", "estimator.enabled=false"])
    )
    sim = Simulator(st.diagram)
    root = sim.get_mutable_context()
    sim.AdvanceTo(0.5)
    bctx = st.balancer.GetMyContextFromRoot(root)
    pctx = st.planner.GetMyContextFromRoot(root)
    good = st.planner.GetOutputPort("reference").Eval(pctx).copy()
    bad = good.copy()
    bad[3] = np.nan
    st.balancer.GetInputPort("reference").FixValue(bctx, bad)
    sim.AdvanceTo(0.52)
    d = st.balancer.GetOutputPort("diagnostics").Eval(bctx)
    assert d[DIAG.index("safe_mode")] == 1.0 and d[DIAG.index("nan_input")] == 1.0
    assert np.all(np.isfinite(st.balancer.GetOutputPort("actuation").Eval(bctx)))
    st.balancer.GetInputPort("reference").FixValue(bctx, good)
    sim.AdvanceTo(2.0)
    d = st.balancer.GetOutputPort("diagnostics").Eval(bctx)
    assert d[DIAG.index("safe_mode")] == 0.0
    pelvis = st.plant.GetBodyByName("pelvis").EvalPoseInWorld(st.plant.GetMyContextFromRoot(root))
    assert pelvis.translation()[2] > 0.9 * st.X_WP0.translation()[2]


@pytest.mark.slow
def test_same_scenario_and_seed_give_the_same_summary():
    timing = ("real_time_factor", "controller_tick_us")
    runs = [
        run_scenario(
            "stand",
            "disturbances.pushes=[{body: pelvis, start_time: 0.5, duration: 0.1, force_W: [0, 50, 0]}]",
            duration=1.5,
        )[1]
        for _ in range(2)
    ]
    for s in runs:
        for k in timing:
            s.pop(k)
    assert runs[0] == runs[1]
