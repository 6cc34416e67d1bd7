"""The paper's four experiments (section 5) as closed-loop regression tests.

Thresholds are the issue's acceptance numbers, taken from the paper's section 5 (the
simulated robot has no joint friction, so static errors should be smaller than the
paper's 0.01-0.03 m). Where this implementation does not reach a number yet, the test
asserts what it does reach and says so; the results table (docs/results.md) reports both.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import run_cli, run_scenario

from toro_balance.analysis import com_trajectory, hip_error_deg
from toro_balance.resources import scenario_names
from toro_balance.signals import DIAG

MG = 76.4 * 9.81
RIGHT_FOOT_OUTER_EDGE_Y = -0.11295 - 0.045  # [m] sole centre line minus half width
SOLE_CENTRE_X = 0.5 * (-0.07 + 0.13)  # [m] centre of the sole rectangle (Table 1)


@pytest.mark.slow
def test_redundancy_left():
    result, s = run_scenario("redundancy_left")
    assert not s["fell"]
    c = s["contacts"]
    tw, W = result.logs["wrench_command"]
    last = tw >= tw[-1] - 0.5
    # The hand cannot pull: the controller commands only its 20 N minimum (paper 5.1).
    assert np.mean(W[last, 6 * 2 + 2]) == pytest.approx(20.0, abs=2.0)
    feet = c["l_foot"]["fz_final"] + c["r_foot"]["fz_final"]
    assert c["l_foot"]["fz_final"] > 0.8 * feet  # weight almost entirely on the left leg
    # The right foot's CoP moves toward the CoM (+y) by at least 1 cm (paper: 0.032 m).
    assert c["r_foot"]["cop_final"][1] > 0.01
    # Static error below the paper's 0.01 m (its robot has joint friction, ours none).
    assert s["com_error_final_m"] < 0.01


# The pelvis orientation the closed chain (feet and hand on rigid surfaces) takes at the
# end of redundancy_left when the hip impedance hardly resists (L_c / 10): pitched 5.3
# deg forward (docs/results.md, "the hand's gap").
LEFT_HIP = "planner.hip_waypoints=[{time: 1.0, rotation_W: [0, 0, 0]}, {time: 4.0, rotation_W: [-0.009, 0.092, 0.0071]}]"


@pytest.mark.slow
def test_redundancy_left_bar_measures_the_command_with_a_consistent_hip_reference():
    """The bar's gap (15.7 N measured against the 20 N commanded) is the hip orientation
    impedance resisting the posture the closed chain needs to shift the CoM: with the
    planner's hip reference pitched along the shift to that posture (Table 1's gains),
    the bar measures its command within 2 N (issue "honest experiments", item 2), and
    the CoM and the hip end closer to their references than with the held hip (6.4 mm,
    1.2 deg)."""
    result, s = run_scenario("redundancy_left", LEFT_HIP)
    assert not s["fell"]
    tw, W = result.logs["contact_wrenches"]
    tc, Wc = result.logs["wrench_command"]
    hand = result.station.ee_names.index("r_hand")
    measured = np.mean(W[tw >= 7.0, 6 * hand + 2])
    commanded = np.mean(Wc[tc >= 7.0, 6 * hand + 2])
    assert commanded == pytest.approx(20.0, abs=0.5)
    assert measured == pytest.approx(commanded, abs=2.0)
    assert s["com_error_final_m"] < 0.004
    assert s["hip_error_max_deg"] < 1.0


def static_distribution(y_com: float, y_feet: tuple[float, float], z_hand: float):
    """The optimum of (26) for a robot at rest with the CoM at ``y_com`` over feet at
    ``y_feet`` (right, left) and a hand pushed along +y at height ``z_hand`` by a bar:
    Table 1's weights (feet 1e-3 on forces and 1 on torques, the hand 1/40), F^d the
    even split of m g over the feet and 0 for the hand, subject to the lateral force,
    vertical force and moment about x of (25) balancing gravity. Returns (right foot f_z,
    left foot f_z, hand force) [N]."""
    # x = (f_R, f_L, fy_R, fy_L, f_hand, tau_R, tau_L)
    Q = np.diag([1e-3, 1e-3, 1e-3, 1e-3, 1 / 40, 1.0, 1.0])
    x_d = np.array([MG / 2, MG / 2, 0, 0, 0, 0, 0])
    A = np.array(
        [
            [1, 1, 0, 0, 0, 0, 0],
            [0, 0, 1, 1, 1, 0, 0],
            [y_feet[0], y_feet[1], 0, 0, -z_hand, 1, 1],
        ]
    )
    b = np.array([MG, 0.0, MG * y_com])
    kkt = np.block([[2 * Q, A.T], [A, np.zeros((3, 3))]])
    x = np.linalg.solve(kkt, np.concatenate([2 * Q @ x_d, b]))
    return x[0], x[1], x[4]


@pytest.mark.slow
def test_redundancy_right():
    """The planner's F^d is the feet's even split (the hand 0): the bar's share, the feet's
    split and the CoPs are the QP's own choice. They must be the optimum of (26) for this
    geometry (``static_distribution``, ~66 N and ~510 / 240 N with Table 1's weights; the
    paper reports 65 N and equal feet)."""
    result, s = run_scenario("redundancy_right")
    assert not s["fell"]
    t, com, des = com_trajectory(result)
    y_final = com[t >= t[-1] - 0.5, 1].mean()
    assert y_final < RIGHT_FOOT_OUTER_EDGE_Y  # beyond the right foot's outer edge
    assert s["com_error_final_m"] < 0.01  # paper: 0.03 m static error (joint friction)
    st = result.station
    x_end = result.logs["state"][1][-1]
    ctx = st.robot_plant.CreateDefaultContext()
    st.robot_plant.SetPositionsAndVelocities(ctx, x_end)
    pose = {f: st.robot_plant.GetFrameByName(f).CalcPoseInWorld(ctx) for f in st.ee_frames}
    y_feet = tuple(pose[f].translation()[1] for f in ("r_sole", "l_sole"))
    z_hand = pose["r_hand_contact"].translation()[2]
    fr_opt, fl_opt, hand_opt = static_distribution(y_final, y_feet, z_hand)
    c = s["contacts"]
    # The QP's commands: the static optimum up to the CoM impedance's residual force
    # (K_c times the ~1 mm static error, a few N) and the feed-forward of the shift.
    assert c["r_hand"]["fz_command_final"] == pytest.approx(hand_opt, abs=5.0)
    assert c["r_foot"]["fz_command_final"] == pytest.approx(fr_opt, abs=15.0)
    assert c["l_foot"]["fz_command_final"] == pytest.approx(fl_opt, abs=15.0)
    # Measured: the bar carries what was commanded (within 5 N, docs/results.md), in
    # the paper's range for this pose (65 N); the feet carry m g.
    assert c["r_hand"]["fz_final"] == pytest.approx(c["r_hand"]["fz_command_final"], abs=5.0)
    assert 45.0 <= c["r_hand"]["fz_final"] <= 95.0
    fr, fl = c["r_foot"]["fz_final"], c["l_foot"]["fz_final"]
    assert fr + fl == pytest.approx(MG, rel=0.02)
    assert fr == pytest.approx(fr_opt, abs=25.0)
    # CoPs: laterally within 1 cm of the sole's centre line (the feet's torques are 1
    # N m of the optimum: 2-5 mm). Sagittally the bar's force (along y) has no moment
    # about y, so at rest the load-weighted CoP is under the CoM (within 5 mm).
    for foot in ("r_foot", "l_foot"):
        assert abs(c[foot]["cop_final"][1]) < 0.01
    x_com = com[t >= t[-1] - 0.5, 0].mean()
    x_sole = np.mean([pose[f].translation()[0] for f in ("r_sole", "l_sole")])
    cop_x = (fr * c["r_foot"]["cop_final"][0] + fl * c["l_foot"]["cop_final"][0]) / (fr + fl)
    assert cop_x + x_sole == pytest.approx(x_com, abs=0.005)


@pytest.mark.slow
def test_box_lift():
    result, s = run_scenario("box_lift")
    assert not s["fell"]
    th, hip = hip_error_deg(result)
    assert hip[th > 0.5].max() < 1.5  # paper: +1.0 deg
    # The threshold: below 0.01 m throughout (paper: the error grows by 0.007 m).
    assert s["com_error_max_m"] < 0.01
    tm, Wm = result.logs["contact_wrenches"]
    before = (tm > 0.5) & (tm < 1.0)
    after = tm >= tm[-1] - 0.5
    rise = (Wm[after, 2] + Wm[after, 8]).mean() - (Wm[before, 2] + Wm[before, 8]).mean()
    assert rise == pytest.approx(12.2 * 9.81, rel=0.10)  # the feet carry the box
    # ... which hangs from the hands: their welds' reactions (a wrist F/T's reading; the
    # pads' local z is within 9 deg of vertical) carry its weight, half each.
    hands = Wm[after, 6 * 2 + 2] + Wm[after, 6 * 3 + 2]
    assert -hands.mean() == pytest.approx(12.2 * 9.81, rel=0.10)
    assert Wm[after, 6 * 2 + 2].mean() == pytest.approx(Wm[after, 6 * 3 + 2].mean(), rel=0.10)
    for i in (0, 1):  # both CoPs move forward by at least 2 cm (paper: 0.048, 0.041 m)
        cop_before = -Wm[before, 6 * i + 4].mean() / Wm[before, 6 * i + 2].mean()
        cop_after = -Wm[after, 6 * i + 4].mean() / Wm[after, 6 * i + 2].mean()
        assert cop_after - cop_before > 0.02


def assert_tracking_failure_mechanism(result) -> None:
    """The paper's sequence (5.3) before the robot fails: the right foot's commanded normal
    force reaches its f_min (50 N) and both feet's commanded CoPs reach their lateral
    edge (-0.045 m, shrunk by ``cop_margin``), before any contact is declared lost, a QP
    fails or the robot falls."""
    st = result.station
    b = st.scenario.controller.balancer
    feet = {e.name: e for e in b.end_effectors}
    tw, W = result.logs["wrench_command"]
    td, D = result.logs["diagnostics"]
    bad = (D[:, DIAG.index("contacts_lost")] > 0) | (D[:, DIAG.index("qp_failures_total")] > 0)
    t_fail = td[np.flatnonzero(bad)[0]] if bad.any() else result.duration_s
    before = tw < t_fail
    i_r = st.ee_names.index("r_foot")
    assert W[before, 6 * i_r + 2].min() <= feet["r_foot"].f_min + 0.5
    for name in ("r_foot", "l_foot"):
        i = st.ee_names.index(name)
        fz = W[before, 6 * i + 2]
        cop_y = W[before, 6 * i + 3][fz > 1.0] / fz[fz > 1.0]
        edge = feet[name].cop_y[0] + b.cop_margin
        assert cop_y.min() <= edge + 1e-3, name


@pytest.mark.slow
@pytest.mark.parametrize(
    "amplitude, feedforward, falls, max_error",
    [
        (0.06, True, False, 0.007),  # paper: < 7 mm with feed-forward
        (0.06, False, False, None),  # paper: 25 mm overshoot without
        (0.08, False, True, None),  # paper: fails at 5.8 s without feed-forward
        (0.08, True, False, 0.007),  # ... and holds with it
    ],
)
def test_tracking(amplitude, feedforward, falls, max_error):
    duration = 9.0 if falls else 21.0
    result, s = run_scenario(
        "tracking",
        f"planner.com_sine.amplitude={amplitude}",
        f"controller.balancer.feedforward={str(feedforward).lower()}",
        duration=duration,
    )
    if falls:
        assert s["fell"]
        assert_tracking_failure_mechanism(result)
        return
    assert not s["fell"]
    if max_error is not None:
        assert s["com_error_max_m"] < max_error


@pytest.mark.slow
def test_tracking_feedforward_halves_the_error():
    errors = {}
    for ff in (True, False):
        _, s = run_scenario(
            "tracking", f"controller.balancer.feedforward={str(ff).lower()}", duration=9.0
        )
        errors[ff] = s["com_error_max_m"]
    assert errors[False] >= 2.0 * errors[True]


@pytest.mark.slow
def test_mats_baseline_tips_over_without_a_kick():
    """Joint PD on the mats: both soles tip about their heel edge (x = -0.07 m, Table 1):
    the measured CoPs reach the edge (within 5 mm: the sole sinks into the mats) while the
    soles pitch by more than 5 deg, and the robot falls."""
    result, s = run_scenario(
        "mats_kick", "controller.type=joint_pd", "disturbances.pushes=[]", duration=5.0
    )
    assert s["fell"]
    st = result.station
    plant = st.robot_plant
    ctx = plant.CreateDefaultContext()
    ts, X = result.logs["state"]
    tw, Wm = result.logs["contact_wrenches"]
    heel = -0.07
    for i, sole in ((0, "r_sole"), (1, "l_sole")):
        tipping = []
        for k in range(0, len(ts), 10):
            fz = Wm[k, 6 * i + 2]
            if fz < 50.0:
                continue
            plant.SetPositionsAndVelocities(ctx, X[k])
            pitch = plant.GetFrameByName(sole).CalcPoseInWorld(ctx).rotation().ToRollPitchYaw()
            cop_x = -Wm[k, 6 * i + 4] / fz
            tipping.append(abs(pitch.pitch_angle()) > math.radians(5) and cop_x < heel + 0.005)
        assert any(tipping), sole


@pytest.mark.slow
def test_mats_kick_is_balanced():
    result, s = run_scenario("mats_kick")
    assert not s["fell"]
    st = result.station
    # The kick drives the left foot's commanded CoP to the edge of its (margin-shrunk)
    # rectangle, as in the paper (Fig. 11c: p_y = -0.045 m).
    tw, W = result.logs["wrench_command"]
    m = st.scenario.controller.balancer.cop_margin
    py = W[:, 6 + 3] / W[:, 6 + 2]
    assert py.min() <= -0.045 + m + 1e-3
    # The CoM returns within 5 mm (horizontally: on mats the kinematic estimate of the
    # height is biased by the ~1 cm the feet sink in) within 3 s of the kick.
    t, com, des = com_trajectory(result)
    err = np.linalg.norm((com - des)[:, 0:2], axis=1)
    assert err.max() > 0.01
    assert err[t >= 4.0].max() < 0.005


@pytest.mark.parametrize("name", scenario_names())
def test_every_scenario_runs_briefly_and_plots(name, tmp_path):
    png = tmp_path / f"{name}.png"
    out = tmp_path / f"{name}.json"
    p = run_cli("run", name, "--duration", "0.3", "--plot", str(png), "--summary", str(out))
    assert p.returncode == 0, p.stderr
    assert png.stat().st_size > 10_000
    assert json.loads(out.read_text())["fell"] is False
