"""Making and breaking contacts: a release, a swing and a touch-down completed by the
measured load (planner ``touchdowns``), the lever-rule desired wrench split, and the
closed-loop scenarios ``single_support`` and ``lift_foot_with_bar`` (estimator and
sensor noise in the loop).

Thresholds are the acceptance of the "making and breaking contacts" issue: CoM error
below 10 mm throughout and 2 mm at the end (the paper's standing errors are a few mm),
5 cm +- 5 mm clearance, a landing within 1 cm of the target and flat within 1 deg, a
load that overshoots its settled value by at most 20 %, and per-tick torque changes
below 2 N m during a transition (with noise-free sensors: the encoders' and the IMU's
noise alone move the torques by ~10 N m per tick at any time, transition or not).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import run_scenario

from toro_balance.config import ConfigError, PlannerConfig, load_scenario
from toro_balance.resources import scenario_path
from toro_balance.systems.planner import BalancePlanner, InitialPose, static_split

MG = 76.4 * 9.81  # TORO's weight [N] (models/toro/parameters.json)

QUIET = [
    "sensors.imu={orientation_noise_deg: 0, gyro_noise: 0, gyro_bias_walk: 0}",
    "sensors.encoders={position_noise: 0, velocity_noise: 0}",
    "sensors.ft={force_noise: 0, torque_noise: 0}",
]


def test_static_split_is_the_lever_rule_between_two_feet_and_sums_to_one():
    p = np.array([[0.0, -0.1, 0.0], [0.0, 0.1, 0.0], [0.3, 0.0, 0.7]])
    full = np.array([1.0, 1.0, 0.0])  # the hand is not balancing
    lam = static_split(full, p, np.array([0.0, -0.05, 0.9]))
    np.testing.assert_allclose(lam, [0.75, 0.25, 0.0])
    # Beyond a foot: all on it (clipped), never negative.
    np.testing.assert_allclose(static_split(full, p, np.array([0.0, -0.3, 0.9])), [1, 0, 0])
    # Three supports around the CoM: fractions >= 0 that reproduce its ground position.
    lam3 = static_split(np.ones(3), p, np.array([0.1, 0.0, 0.9]))
    assert lam3.sum() == pytest.approx(1.0) and (lam3 >= 0).all()
    np.testing.assert_allclose(lam3 @ p[:, :2], [0.1, 0.0], atol=1e-4)
    assert static_split(np.zeros(3), p, np.zeros(3)).sum() == 0.0


def _planner(touchdown: dict) -> tuple[BalancePlanner, object]:
    from pydrake.common.yaml import yaml_load_typed
    from pydrake.math import RigidTransform

    cfg = yaml_load_typed(
        schema=PlannerConfig,
        data="{end_effectors: [{name: foot, assignment: [{time: 0.0, balance: [0, 0, 0, 0, 0, 0], "
        "duration: 0.0}], touchdowns: [" + str(touchdown).replace("'", "") + "]}]}",
    )
    init = InitialPose(
        np.array([0.0, 0.0, 0.9]), np.array([1.0, 0, 0, 0]), [RigidTransform([0, 0, 0.01])], 70.0
    )
    planner = BalancePlanner(cfg, init, [[1.0] * 6], ["foot"], period=0.001)
    return planner, planner.CreateDefaultContext()


def _run_planner(planner, ctx, loads: dict[float, float], t_end: float) -> None:
    """Advance the planner's periodic update by hand with a load schedule (time -> N)."""
    from pydrake.systems.analysis import Simulator

    times = sorted(loads)
    port = planner.GetInputPort("contact_loads")
    sim = Simulator(planner, ctx)
    sim.Initialize()
    t = 0.0
    while t < t_end - 1e-12:
        now = [loads[k] for k in times if k <= t + 1e-12]
        port.FixValue(sim.get_mutable_context(), [now[-1] if now else 0.0])
        t = round(t + 0.001, 6)
        sim.AdvanceTo(t)


def test_a_touchdown_approaches_then_completes_when_the_load_has_held_above_its_force():
    planner, ctx = _planner(
        {"time": 0.1, "speed": 0.02, "force": 15.0, "hold_time": 0.02, "duration": 0.5}
    )
    lay = planner.layout
    # A 10 ms spike of 40 N (an impact) does not count; the load held from 0.30 s does.
    _run_planner(planner, ctx, {0.0: 0.0, 0.2: 40.0, 0.21: 0.0, 0.25: 5.0, 0.30: 20.0}, 0.4)
    tc = planner.touchdown_times(ctx)
    assert tc[0] == pytest.approx(0.30, abs=1.5e-3)
    assert planner.first_touch_times(ctx)[0] == pytest.approx(0.20, abs=1.5e-3)
    # Before the contact: along -z at 2 cm/s from 0.1 s; the assignment held at 0.
    r = lay.unpack(planner.reference(0.2, np.array([np.nan, np.nan])))
    assert r["ee_p"][0][2] == pytest.approx(0.01 - 0.02 * 0.1)
    assert r["ee_v"][0][2] == pytest.approx(-0.02)
    td = np.concatenate([tc, planner.first_touch_times(ctx)])
    assert planner.weights(0.3, td)[0].max() == 0.0
    # After it: back to where it first touched, and balancing, over the 0.5 s blend.
    r = lay.unpack(planner.reference(0.9, td))
    assert r["ee_p"][0][2] == pytest.approx(0.01 - 0.02 * 0.1, abs=1e-3)
    np.testing.assert_allclose(planner.weights(0.9, td)[0], 1.0)
    assert 0.0 < planner.weights(0.55, td)[0][2] < 1.0


def test_a_touchdown_needs_a_measured_load():
    with pytest.raises(ConfigError, match="no F/T sensor measures r_hand's load"):
        from toro_balance.diagram import build_diagram

        build_diagram(
            load_scenario(
                scenario_path("stand"),
                ["planner.end_effectors=[{name: r_hand, touchdowns: [{time: 1.0}]}]"],
            )
        )


def _transitions(summary):
    tr = summary["contact_transitions"]
    release = [e for e in tr if e["kind"] == "release"]
    touch = [e for e in tr if e["kind"] == "touchdown"]
    assert len(release) == 1 and len(touch) == 1, tr
    return release[0], touch[0]


def _assert_contact_change(summary):
    assert not summary["fell"], summary["fall_reason"]
    assert summary["contacts_lost"] == 0 and summary["qp_failures"] == 0
    assert summary["com_error_max_m"] < 0.010
    assert summary["com_error_final_m"] < 0.002
    release, touch = _transitions(summary)
    assert release["load_after_N"] < 1.0  # lifted off once released
    assert touch["contact_s"] is not None
    assert abs(touch["clearance_m"] - 0.05) < 0.005
    assert touch["landed_error_m"] < 0.01 and touch["tilt_deg"] < 1.0
    assert touch["force_overshoot"] < 0.20
    # Both feet carry load at the end (each above its f_min of 50 N, less the noise).
    c = summary["contacts"]
    assert c["r_foot"]["fz_final"] > 45.0 and c["l_foot"]["fz_final"] > 45.0
    return touch


@pytest.mark.slow
def test_single_support_lifts_the_left_foot_and_puts_it_back():
    _, s = run_scenario("single_support")
    _assert_contact_change(s)


@pytest.mark.slow
def test_lift_foot_with_bar_places_the_foot_10_cm_forward():
    _, s = run_scenario("lift_foot_with_bar")
    _assert_contact_change(s)  # (landed_error_m: against the target 10 cm forward)
    # The hand on the bar keeps carrying load.
    assert s["contacts"]["r_hand"]["fz_final"] > 10.0


@pytest.mark.slow
def test_release_and_touchdown_are_smooth_in_the_torques():
    """Noise-free sensors, logged every tick (1 ms): the largest torque change from one
    tick to the next within the release's blend and the touch-down (from its approach to
    the end of its blend) is below 2 N m."""
    result, s = run_scenario("single_support", *QUIET, "analysis.log_period=0.001", duration=12.3)
    assert not s["fell"]
    release, touch = _transitions(s)
    ta, U = result.logs["actuation"]
    dU = np.abs(np.diff(np.asarray(U), axis=0)).max(axis=1)
    for t0, t1 in (
        (release["start_s"], release["end_s"] + 0.1),
        (touch["start_s"], touch["contact_s"] + 1.1),
    ):
        window = (ta[1:] >= t0) & (ta[1:] <= t1)
        assert window.sum() > 500
        assert dU[window].max() < 2.0, (t0, t1, dU[window].max())


def _events(summary, kind):
    return [e for e in summary["contact_transitions"] if e["kind"] == kind]


@pytest.mark.slow
def test_push_then_recover_reacquires_the_kicked_foot():
    """The left foot, lightly loaded (~80 N) with the CoM over the right foot, is kicked
    up (10 N s; 4.7 cm) at 4.0 s: the contact supervision declares it lost (2 cm off its
    reference), the balancer presses it back onto the floor and re-acquires it from the
    ankle F/T's load (above 15 N for 20 ms); both feet carry the weight at the end. The
    estimator's errors stay within the paper's 0.01 m / 0.25 deg (section 5) through the
    loss and the recapture of the foot's pose."""
    _, s = run_scenario("push_then_recover")
    assert not s["fell"], s["fall_reason"]
    assert s["qp_failures"] == 0
    assert s["contacts_lost"] == 1 and s["contacts_reacquired"] == 1
    (loss,), (back,) = _events(s, "loss"), _events(s, "reacquisition")
    assert loss["end_effector"] == back["end_effector"] == "l_foot"
    assert 4.0 < loss["time_s"] < 4.1 < back["time_s"]  # lost during the kick, back after
    assert back["tilt_deg"] < 1.0  # flat
    # Re-acquired, it carries the lever rule's share again (~80 N with the CoM over the
    # right foot), then half the weight once the CoM is back in the middle.
    assert back["settled_load_N"] > 45.0
    c = s["contacts"]
    assert c["l_foot"]["fz_final"] > 0.4 * MG and c["r_foot"]["fz_final"] > 0.4 * MG
    # The CoM within 10 mm of the planner's reference throughout (kick, loss, hold,
    # re-acquisition) and 2 mm at the end, as for a planned contact change.
    assert s["com_error_max_m"] < 0.010 and s["com_error_final_m"] < 0.002
    assert s["estimator_position_error_max_m"] < 0.01
    assert s["estimator_orientation_error_max_deg"] < 0.25


@pytest.mark.slow
def test_without_reacquisition_the_kicked_foot_stays_lost():
    """The mechanism above, switched off (``contact_reacquire_force=0``): the foot comes
    back down but stays lost (latched), its F^d dropped and its wrench held at the
    interaction impedance's, so it carries next to nothing while the right foot carries
    the robot."""
    _, s = run_scenario(
        "push_then_recover", "controller.balancer.contact_reacquire_force=0", duration=7.0
    )
    assert not s["fell"], s["fall_reason"]
    assert s["contacts_lost"] == 1 and s["contacts_reacquired"] == 0
    c = s["contacts"]
    assert abs(c["l_foot"]["fz_command_final"]) < 20.0
    assert c["r_foot"]["fz_final"] > 0.95 * MG


def test_an_orientation_waypoint_is_minimum_jerk_along_the_geodesic():
    """A swing's orientation: R(t) = exp(h(s) phi) R_0 with h the minimum-jerk blend,
    its angular velocity h'(s)/T phi (checked against the finite difference of R)."""
    from pydrake.common.yaml import yaml_load_typed
    from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

    cfg = yaml_load_typed(
        schema=PlannerConfig,
        data="{end_effectors: [{name: foot, waypoints: [{time: 1.0, rotation_W: [0, 0, 0.5]}]}]}",
    )
    R0 = RotationMatrix(RollPitchYaw(0.1, 0.2, 0.3))
    init = InitialPose(
        np.array([0.0, 0.0, 0.9]), np.array([1.0, 0, 0, 0]), [RigidTransform(R0, [0, 0, 0])], 70.0
    )
    planner = BalancePlanner(cfg, init, [[0.0] * 6], ["foot"])
    lay = planner.layout

    def R_at(t):
        q = lay.unpack(planner.reference(t))["ee_q"][0]
        from pydrake.common.eigen_geometry import Quaternion

        return RotationMatrix(Quaternion(q)).matrix()

    Rz = RotationMatrix.MakeZRotation
    np.testing.assert_allclose(R_at(1.0), (Rz(0.5) @ R0).matrix(), atol=1e-12)
    np.testing.assert_allclose(R_at(0.5), (Rz(0.25) @ R0).matrix(), atol=1e-12)  # h(1/2) = 1/2
    np.testing.assert_allclose(R_at(0.0), R0.matrix(), atol=1e-12)
    r = lay.unpack(planner.reference(0.5))
    np.testing.assert_allclose(r["ee_w"][0], [0, 0, 1.875 * 0.5], atol=1e-12)  # h'(1/2) = 15/8
    # The angular velocity is the derivative of R: (dR/dt) R^T = [w]x.
    t, e = 0.3, 1e-6
    W = (R_at(t + e) - R_at(t - e)) / (2 * e) @ R_at(t).T
    w = lay.unpack(planner.reference(t))["ee_w"][0]
    np.testing.assert_allclose([W[2, 1], W[0, 2], W[1, 0]], w, atol=1e-6)
    assert lay.unpack(planner.reference(2.0))["ee_w"][0].tolist() == [0.0, 0.0, 0.0]


@pytest.mark.slow
def test_hand_on_bar_reaches_touches_down_and_leans_on_the_bar():
    """The right hand starts 5 cm short of the bar, approaches along its pad's normal,
    touches down once the (simulated tactile) pad has read 15 N for 20 ms, and balances
    in its local z force: then it carries at least 20 N (its f_min, Table 1) while the
    CoM shifts 0.10 m toward the bar, and the robot stands with the CoM on its
    reference (10 mm throughout, 2 mm at the end)."""
    result, s = run_scenario("hand_on_bar")
    assert not s["fell"], s["fall_reason"]
    assert s["qp_failures"] == 0 and s["contacts_lost"] == 0
    assert s["com_error_max_m"] < 0.010 and s["com_error_final_m"] < 0.002
    (touch,) = [e for e in s["contact_transitions"] if e["kind"] == "touchdown"]
    # It reached the bar: 5 cm at 5 cm/s from 1.0 s, then the load's build-up.
    assert 2.0 < touch["contact_s"] < 3.5
    # Landed where it aimed across the pad's normal (within 1 cm, as a placed foot), its
    # pad within 5 deg of the bar's face (the tilt up to which a contact counts as flat
    # on its surface, BalancerConfig.contact_reacquire_tilt; a 6 cm pad 5 deg off lifts
    # an edge 2.6 mm).
    assert touch["landed_error_m"] < 0.01 and touch["tilt_deg"] < 5.0
    # Its load never overshoots the settled value by more than 20 % (issue 25).
    assert touch["force_overshoot"] < 0.20
    # It carries the bar's share while the CoM shifts (5-8 s) and after.
    tw, W = result.logs["contact_wrenches"]
    hand = result.station.ee_names.index("r_hand")
    late = tw >= 6.0
    assert np.mean(W[late, 6 * hand + 2]) > 20.0
    assert s["contacts"]["r_hand"]["fz_final"] > 20.0


@pytest.mark.slow
def test_the_hands_touchdown_is_smooth_in_the_torques():
    """Noise-free sensors, logged every tick: from the approach's start through the end of
    the touch-down's blend the largest torque change from one tick to the next is below
    2 N m, as for a foot."""
    result, s = run_scenario("hand_on_bar", *QUIET, "analysis.log_period=0.001", duration=4.0)
    assert not s["fell"]
    (touch,) = [e for e in s["contact_transitions"] if e["kind"] == "touchdown"]
    ta, U = result.logs["actuation"]
    dU = np.abs(np.diff(np.asarray(U), axis=0)).max(axis=1)
    window = (ta[1:] >= touch["start_s"]) & (ta[1:] <= touch["contact_s"] + 1.1)
    assert window.sum() > 2000
    assert dU[window].max() < 2.0, dU[window].max()


def test_hand_on_bars_reach_ends_in_redundancy_rights_arm():
    """``hand_on_bar``'s right arm puts its pad 5 cm short of where ``redundancy_right``'s
    puts it, along the pad's normal (the bar lies 5 cm beyond it), with the same
    orientation: the reach ends in the arm whose elbow has room to fold."""
    from pydrake.multibody.plant import MultibodyPlant

    from toro_balance.diagram import add_toro

    plant = MultibodyPlant(0.0)
    robot = add_toro(plant)
    plant.Finalize()
    poses = []
    for name in ("redundancy_right", "hand_on_bar"):
        ctx = plant.CreateDefaultContext()
        for joint, q in load_scenario(scenario_path(name)).posture.joints.items():
            plant.GetJointByName(joint, robot).set_angle(ctx, q)
        pelvis = plant.GetBodyByName("pelvis", robot).body_frame()
        poses.append(
            plant.CalcRelativeTransform(ctx, pelvis, plant.GetFrameByName("r_hand_contact", robot))
        )
    rr, hb = poses
    n = rr.rotation().matrix()[:, 2]  # the pad's normal, away from the bar
    np.testing.assert_allclose(hb.translation(), rr.translation() + 0.05 * n, atol=1e-3)
    angle = (rr.rotation().inverse() @ hb.rotation()).ToAngleAxis().angle()
    assert angle < np.radians(0.1)
    assert load_scenario(scenario_path("hand_on_bar")).scene.support_bar.gap == 0.05


@pytest.mark.slow
def test_reacquisition_is_smooth_in_the_torques():
    """Noise-free sensors, logged every tick: from the re-acquisition through the end of
    its 1 s blend (the CoM hold released over the same second) the largest torque change
    from one tick to the next is below 2 N m, as for a planned touch-down."""
    result, s = run_scenario("push_then_recover", *QUIET, "analysis.log_period=0.001", duration=6.5)
    assert not s["fell"]
    (back,) = _events(s, "reacquisition")
    ta, U = result.logs["actuation"]
    dU = np.abs(np.diff(np.asarray(U), axis=0)).max(axis=1)
    window = (ta[1:] >= back["time_s"] - 0.005) & (ta[1:] <= back["time_s"] + 1.1)
    assert window.sum() > 1000
    assert dU[window].max() < 2.0, dU[window].max()


def test_hip_waypoints_turn_the_hip_reference():
    """planner.hip_waypoints: the hip reference follows the same geodesic minimum-jerk
    path as an end effector's orientation."""
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.common.yaml import yaml_load_typed
    from pydrake.math import RigidTransform, RotationMatrix

    cfg = yaml_load_typed(
        schema=PlannerConfig, data="{hip_waypoints: [{time: 2.0, rotation_W: [0, 0.1, 0]}]}"
    )
    init = InitialPose(
        np.array([0.0, 0.0, 0.9]), np.array([1.0, 0, 0, 0]), [RigidTransform()], 70.0
    )
    planner = BalancePlanner(cfg, init, [[1.0] * 6], ["foot"])
    r = planner.layout.unpack(planner.reference(1.0))
    R = RotationMatrix(Quaternion(r["hip_q"])).matrix()
    np.testing.assert_allclose(R, RotationMatrix.MakeYRotation(0.05).matrix(), atol=1e-12)
    np.testing.assert_allclose(r["hip_w"], [0, 1.875 * 0.1 / 2.0, 0], atol=1e-12)
    r = planner.layout.unpack(planner.reference(3.0))
    np.testing.assert_allclose(
        RotationMatrix(Quaternion(r["hip_q"])).matrix(),
        RotationMatrix.MakeYRotation(0.1).matrix(),
        atol=1e-12,
    )
    assert r["hip_w"].tolist() == [0.0, 0.0, 0.0]


def test_rotating_waypoints_keep_the_static_split_of_the_assignment():
    """A rotating swing and hip with ``desired_wrenches: static``: F^d still follows the
    lever rule of the assignment (the rotations' angular velocities must not stand in
    for the task weights)."""
    from pydrake.common.yaml import yaml_load_typed
    from pydrake.math import RigidTransform

    cfg = yaml_load_typed(
        schema=PlannerConfig,
        data="{desired_wrenches: static, hip_waypoints: [{time: 1.0, rotation_W: [0, 0.1, 0]}],"
        " end_effectors: [{name: r, waypoints: [{time: 1.0, rotation_W: [0, 0, 0.2]}]}]}",
    )
    init = InitialPose(
        np.array([0.0, -0.05, 0.9]),
        np.array([1.0, 0, 0, 0]),
        [RigidTransform([0, -0.1, 0]), RigidTransform([0, 0.1, 0])],
        70.0,
    )
    planner = BalancePlanner(cfg, init, [[1.0] * 6, [1.0] * 6], ["r", "l"])
    r = planner.layout.unpack(planner.reference(0.5))
    np.testing.assert_allclose(r["F_d"][:, 2], [0.75 * 70 * 9.81, 0.25 * 70 * 9.81])
    assert r["ee_w"][0][2] > 0.0 and r["hip_w"][1] > 0.0  # both turning at 0.5 s


def test_a_free_end_effectors_load_moves_with_its_blend():
    """A free end effector between the impedance task and balancing (the hand of
    ``hand_on_bar`` touching down on the bar): the QP is solved pinned and balancing and
    the wrenches combined with the blend's progress s (``BalancerAlgorithm._stages``),
    so at one state its load is s times the balancing one. Blending the QP's weights
    instead keeps it pinned through half the blend and moves a third of it in the last
    tenth (here: 0 N at s = 0.5, 18 N at 0.9, 27.4 N at 1)."""
    from toro_balance.balancing import BalancerAlgorithm
    from toro_balance.diagram import build_diagram

    station = build_diagram(load_scenario(scenario_path("hand_on_bar")))
    alg = station.balancer.algorithm
    m = alg.model
    x = m.plant.GetPositionsAndVelocities(m.ctx)
    ref = station.planner.reference(0.5)
    # The CoM reference 2 cm away from the bar: the hand's push is worth using.
    alg.layout.unpack(ref)["com_p"][1] += 0.02
    i = station.ee_names.index("r_hand")
    n = len(station.ee_names)

    def hand_load(s, staged=True):
        w = np.zeros((n, 6))
        w[[station.ee_names.index("r_foot"), station.ee_names.index("l_foot")]] = 1.0
        w[i, 2] = s  # the touch-down's balance: [0, 0, 1, 0, 0, 0]
        out = alg.tick(x, ref, w, None, None, None, alg.free if staged else None)
        assert out.qp_ok and out.delta_c < 1e-3
        return out.F_local.reshape(n, 6)[i, 2]

    full = hand_load(1.0)
    assert full > 25.0  # above f_min = 20 N: the QP uses the hand's lever
    assert hand_load(0.0) == pytest.approx(0.0, abs=1e-6)
    for s in (0.1, 0.25, 0.5, 0.75, 0.9, 0.99):
        assert hand_load(s) == pytest.approx(s * full, rel=1e-6)
    assert hand_load(0.5, staged=False) < 0.01 * full
    assert hand_load(0.9, staged=False) < 0.7 * full
    # The stages: their coefficients are non-negative and sum to 1, the pinned first.
    w = np.zeros((n, 6))
    w[i, 2], w[-1, 2] = 0.3, 0.6
    both = np.zeros(n, dtype=bool)
    both[[i, n - 1]] = True
    stages = BalancerAlgorithm._stages(w, both, both)
    assert [c for c, _ in stages] == pytest.approx([0.4, 0.3, 0.3])
    assert not stages[0][1][[i, n - 1]].any()
    assert stages[1][1][n - 1, 2] == 1.0 and not stages[1][1][i].any()
    assert stages[2][1][i, 2] == 1.0 and stages[2][1][n - 1, 2] == 1.0
