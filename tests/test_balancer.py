"""MultiContactBalancer: the system in isolation and TORO in closed loop.

Thresholds: the issue's acceptance numbers, derived from the paper (Table 1 gains,
section 5) and physics; each test says where its number comes from.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import run_scenario
from pydrake.systems.analysis import Simulator

from toro_balance.analysis import com_trajectory
from toro_balance.config import BalancerConfig, load_scenario, scenario_from_data
from toro_balance.diagram import build_diagram
from toro_balance.resources import scenario_path
from toro_balance.signals import DIAG

MG = 76.4 * 9.81


def _station(*overrides):
    return build_diagram(load_scenario(scenario_path("stand"), list(overrides)))


def test_ports_and_isolated_evaluation():
    st = _station()
    bal = st.balancer
    names_in = [bal.get_input_port(i).get_name() for i in range(bal.num_input_ports())]
    names_out = [bal.get_output_port(i).get_name() for i in range(bal.num_output_ports())]
    assert names_in == ["estimated_state", "reference", "task_assignment", "contact_loads"]
    assert names_out == [
        "actuation",
        "contact_wrench_command",
        "diagnostics",
        "contact_lost",
        "torque_limit_excess",
    ]
    assert bal.GetOutputPort("actuation").size() == 27
    assert bal.GetOutputPort("contact_wrench_command").size() == 24
    # FixValue every input and run the update once.
    ctx = bal.CreateDefaultContext()
    plant_ctx = st.plant.CreateDefaultContext()
    x = st.plant.GetPositionsAndVelocities(plant_ctx)
    planner_ctx = st.planner.CreateDefaultContext()
    bal.GetInputPort("estimated_state").FixValue(ctx, x)
    bal.GetInputPort("reference").FixValue(
        ctx, st.planner.GetOutputPort("reference").Eval(planner_ctx)
    )
    bal.GetInputPort("task_assignment").FixValue(
        ctx, st.planner.GetOutputPort("task_assignment").Eval(planner_ctx)
    )
    sim = Simulator(bal, ctx)
    sim.AdvanceTo(0.003)
    F = bal.GetOutputPort("contact_wrench_command").Eval(ctx).reshape(4, 6)
    # Standing at the reference: the feet carry m g, the hands (interaction) nothing.
    assert F[0, 2] + F[1, 2] == pytest.approx(MG, rel=1e-3)
    assert np.abs(F[2:]).max() < 1.0
    diag = bal.GetOutputPort("diagnostics").Eval(ctx)
    assert diag[DIAG.index("qp_status")] == 0.0
    # A NaN in the reference: safe mode holds the last valid torques, decaying with
    # safe_mode_decay (0.2 s), plus joint damping (zero here: the state is at rest).
    u_before = bal.GetOutputPort("actuation").Eval(ctx).copy()
    ref = st.planner.GetOutputPort("reference").Eval(planner_ctx).copy()
    ref[0] = np.nan
    bal.GetInputPort("reference").FixValue(ctx, ref)
    t_fault = ctx.get_time() + 0.001  # the first tick that sees the NaN
    sim.AdvanceTo(0.010)
    u_after = bal.GetOutputPort("actuation").Eval(ctx)
    assert np.all(np.isfinite(u_after))
    decay = np.exp(-(ctx.get_time() - t_fault) / 0.2)
    np.testing.assert_allclose(u_after, u_before * decay, rtol=0.02, atol=1e-6)
    d = bal.GetOutputPort("diagnostics").Eval(ctx)
    assert d[DIAG.index("nan_input")] == 1.0 and d[DIAG.index("safe_mode")] == 1.0
    # A valid input again resumes control at once.
    ref[0] = st.planner.GetOutputPort("reference").Eval(planner_ctx)[0]
    bal.GetInputPort("reference").FixValue(ctx, ref)
    sim.AdvanceTo(0.012)
    d = bal.GetOutputPort("diagnostics").Eval(ctx)
    assert d[DIAG.index("nan_input")] == 0.0 and d[DIAG.index("safe_mode")] == 0.0
    np.testing.assert_allclose(
        bal.GetOutputPort("actuation").Eval(ctx), u_before, rtol=1e-3, atol=1e-3
    )


@pytest.mark.slow
def test_stands_ten_seconds():
    result, s = run_scenario("stand", duration=10.0)
    assert s["fell"] is False
    # After settling: CoM error < 2 mm, hip error < 0.2 deg (issue acceptance; the
    # simulated robot has no joint friction, so it should beat the paper's 1-3 cm).
    assert s["com_error_max_m"] < 2e-3
    assert s["hip_error_max_deg"] < 0.2
    fz = s["contacts"]["r_foot"]["fz_final"] + s["contacts"]["l_foot"]["fz_final"]
    assert fz == pytest.approx(MG, rel=0.01)  # contact forces sum to m g within 1 %
    assert all(g["ticks"] == 0 for g in s["torque_limit_excess"].values())  # (33) held
    assert s["qp_failures"] == 0


def test_torques_beyond_the_limits_are_counted_before_the_clamp():
    """Limits at 5 % of the actuators' make standing infeasible: the QP (its rows (33))
    fails, the fallback's torques exceed the limits, and the summary counts those ticks
    per limb with the excess, although every applied torque is within the limits."""
    from toro_balance.analysis import simulate, summarize

    scale = 0.05
    sc = load_scenario(
        scenario_path("stand"),
        ["duration=0.5", f"controller.balancer.torque_limit_scale={scale}"],
    )
    st = build_diagram(sc)
    result = simulate(st, sc.duration)
    s = summarize(result)
    assert s["qp_failures"] > 0
    ex = s["torque_limit_excess"]
    assert set(ex) == {"r_foot", "l_foot", "r_hand", "l_hand", "other"}
    assert ex["r_foot"]["ticks"] > 0 and ex["l_foot"]["ticks"] > 0
    for leg in ("r_foot", "l_foot"):
        assert ex[leg]["max_excess_Nm"] > 0.0 and ex[leg]["joint"].startswith(leg[0] + "_")
    # What the balancer applied is clamped (the neck's columns are the plant's own servo).
    _, U = result.logs["actuation"]
    model = st.balancer.model
    mine = model.B_joint.T @ (~st.balancer.algorithm.servo).astype(float) > 0.5
    u_limit = model.u_limit * scale
    assert np.all(np.abs(U[:, mine]) <= u_limit[None, mine] + 1e-9)


@pytest.mark.slow
def test_raw_step_responds_like_the_designed_impedance():
    """A 5 cm step of the CoM setpoint along y: the CoM behaves like the mass-spring-
    damper m = 76.4 kg, K_c, D_c of the scenario (overshoot and period within 20 %)."""
    result, s = run_scenario(
        "stand",
        "planner.com_interpolation=step",
        "planner.com_waypoints=[{time: 0.5, offset_W: [0, 0.05, 0]}]",
        duration=4.0,
    )
    assert not s["fell"]
    t, com, des = com_trajectory(result)
    y = com[:, 1] - com[0, 1]
    m = 76.4
    K = result.station.scenario.controller.balancer.K_c[1]
    D = result.station.scenario.controller.balancer.D_c[1]
    wn = math.sqrt(K / m)
    zeta = D / (2 * math.sqrt(K * m))
    period = 2 * math.pi / (wn * math.sqrt(1 - zeta**2))
    overshoot = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    after = np.flatnonzero(t > 0.5)
    i_max = after[np.argmax(y[after])]
    later = np.flatnonzero(t > t[i_max])
    i_min = later[np.argmin(y[later][: int(0.5 * period / (t[1] - t[0]) * 1.5)])]
    measured_overshoot = (y[i_max] - 0.05) / 0.05
    measured_period = 2 * (t[i_min] - t[i_max])  # peak to the following trough
    assert measured_overshoot == pytest.approx(overshoot, rel=0.2)
    assert measured_period == pytest.approx(period, rel=0.2)


@pytest.mark.slow
def test_smooth_shift_with_feedforward_is_tracked_within_5mm():
    result, s = run_scenario(
        "stand",
        # a 1 s minimum-jerk shift, from t = 0.5 s to 1.5 s
        "planner.com_waypoints=[{time: 0.5, offset_W: [0, 0, 0]}, {time: 1.5, offset_W: [0, 0.05, 0]}]",
        "controller.balancer.feedforward=true",
        duration=3.0,
    )
    t, com, des = com_trajectory(result)
    err = np.linalg.norm(com - des, axis=1)
    assert err[t > 0.3].max() < 5e-3


@pytest.mark.slow
def test_lateral_push_is_survived_with_feet_flat():
    """20 N s at the pelvis from the side (about 60 % of the ankle-strategy capture-point
    bound: support edge ~0.15 m from the CoM, omega0 = sqrt(g / 0.96) -> ~36 N s)."""
    result, s = run_scenario(
        "stand",
        "disturbances.pushes=[{body: pelvis, start_time: 1.0, duration: 0.1, force_W: [0, 200, 0]}]",
        duration=4.5,
    )
    assert not s["fell"]
    st = result.station
    tc, Fc = result.logs["wrench_command"]
    cfg = st.scenario.controller.balancer
    for i, ee in enumerate(cfg.end_effectors[:2]):
        F = Fc[:, 6 * i : 6 * i + 6]
        px, py = -F[:, 4] / F[:, 2], F[:, 3] / F[:, 2]
        assert np.all(F[:, 2] >= ee.f_min - 1e-6)
        assert np.all((px >= ee.cop_x[0] - 1e-6) & (px <= ee.cop_x[1] + 1e-6))
        assert np.all((py >= ee.cop_y[0] - 1e-6) & (py <= ee.cop_y[1] + 1e-6))
    # No sole tilts more than 1 deg.
    plant, ctx = st.robot_plant, st.robot_plant.CreateDefaultContext()
    ts, xs = result.logs["state"]
    soles = [plant.GetFrameByName(f) for f in ("r_sole", "l_sole")]
    worst = 0.0
    for x in xs[::4]:
        plant.SetPositionsAndVelocities(ctx, x)
        for f in soles:
            z = f.CalcPoseInWorld(ctx).rotation().matrix()[:, 2]
            worst = max(worst, math.degrees(math.acos(min(1.0, z[2]))))
    assert worst < 1.0
    # The CoM returns within 5 mm of its setpoint within 3 s of the push.
    t, com, des = com_trajectory(result)
    err = np.linalg.norm(com - des, axis=1)
    assert err.max() > 0.01  # the push did move it
    assert err[t >= 4.0].max() < 5e-3


@pytest.mark.slow
def test_ankle_force_torque_equals_the_commanded_sole_wrench():
    """Static: the weld reaction at the ankle sensor equals the commanded sole wrench
    shifted to the sensor frame, plus the weight of the sole plate below it (2 %).
    Noise-free: the estimator is bypassed so the command is not dithered by sensor noise."""
    st = _station("duration=1.0", "estimator.enabled=false")
    sim = Simulator(st.diagram)
    sim.AdvanceTo(1.5)
    root = sim.get_context()
    plant = st.plant
    pctx = plant.GetMyContextFromRoot(root)
    reactions = plant.get_reaction_forces_output_port().Eval(pctx)
    F_cmd = st.balancer.GetOutputPort("contact_wrench_command").Eval(
        st.balancer.GetMyContextFromRoot(root)
    )
    for i, side in enumerate(("r", "l")):
        joint = plant.GetJointByName(f"{side}_ankle_ft_weld")
        R = reactions[int(joint.index())]  # on the plate, at the sensor frame, in it
        sensor = plant.GetFrameByName(f"{side}_ankle_ft")
        sole = plant.GetFrameByName(f"{side}_sole")
        X_SoS = sole.CalcPose(pctx, sensor)  # sole in sensor frame
        f_sole = F_cmd[6 * i : 6 * i + 3]
        t_sole = F_cmd[6 * i + 3 : 6 * i + 6]
        R_SS = X_SoS.rotation().matrix()
        f = R_SS @ f_sole
        tau = R_SS @ t_sole + np.cross(X_SoS.translation(), f)
        plate = plant.GetBodyByName(f"{side}_sole_plate")
        m = plate.default_mass()
        p_com = plate.default_com()  # in the plate frame == sensor frame
        g_S = sensor.CalcPoseInWorld(pctx).rotation().matrix().T @ np.array([0, 0, -9.81 * m])
        expected_f = -(f + g_S)
        expected_tau = -(tau + np.cross(p_com, g_S))
        got_f, got_tau = R.translational(), R.rotational()
        scale = np.linalg.norm(expected_f)
        assert np.linalg.norm(got_f - expected_f) < 0.02 * scale
        assert np.linalg.norm(got_tau - expected_tau) < 0.02 * scale * 0.1 + 0.02 * np.linalg.norm(
            expected_tau
        )


@pytest.mark.slow
def test_task_switch_is_blended_without_torque_jumps():
    """Moving the right hand from interaction to balancing (its local z) while it is in
    the air: the blend (0.5 s) bounds the torque change per 1 ms tick. (On the true
    state: with sensor noise the torques dither by several N m per tick anyway. Contact
    supervision off: a hand "balancing" in the air drifts off its reference and would
    rightly be declared lost, which test_faults covers.)"""
    st = _station(
        "duration=2.0", "estimator.enabled=false", "controller.balancer.contact_loss_distance=0"
    )
    sim = Simulator(st.diagram)
    root = sim.get_mutable_context()
    sim.AdvanceTo(0.5)
    u0 = st.balancer.GetOutputPort("actuation").Eval(st.balancer.GetMyContextFromRoot(root)).copy()
    # Freeze the planner's assignment output by fixing the balancer's input instead.
    weights = (
        st.planner.GetOutputPort("task_assignment")
        .Eval(st.planner.GetMyContextFromRoot(root))
        .copy()
    )
    weights[12:18] = [0, 0, 1, 0, 0, 0]
    bal_ctx = st.balancer.GetMyContextFromRoot(root)
    st.balancer.GetInputPort("task_assignment").FixValue(bal_ctx, weights)
    prev = u0
    worst = 0.0
    for k in range(1, 700):
        sim.AdvanceTo(0.5 + 0.001 * k)
        u = st.balancer.GetOutputPort("actuation").Eval(bal_ctx).copy()
        worst = max(worst, float(np.abs(u - prev).max()))
        prev = u
    # A hard switch would command the hand's 20 N minimum force at once through a
    # ~0.8 m lever arm: ~16 N m in one tick. Blended (f_min ramps over the blend's
    # second half, 250 ticks): ~0.06 N m per tick; bound 0.5 N m.
    assert worst < 0.5
    F = st.balancer.GetOutputPort("contact_wrench_command").Eval(bal_ctx)
    assert F[6 * 2 + 2] >= 20.0 - 1e-6  # the hand now balances: (30) holds, f_z >= f_min


def test_feedforward_switch_and_config_validation():
    cfg = scenario_from_data({}).controller.balancer  # TORO's settings
    assert cfg.feedforward is True and BalancerConfig().feedforward is True
    from toro_balance.config import ConfigError, validate_balancer

    cfg.end_effectors[0].f_min = -1.0
    with pytest.raises(ConfigError, match="f_min"):
        validate_balancer(cfg)
