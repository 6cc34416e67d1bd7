"""Scenario loading: typed YAML, overrides and clear errors naming the culprit."""

from __future__ import annotations

import pytest

from toro_balance.config import ConfigError, Scenario, load_scenario, scenario_from_data
from toro_balance.resources import scenario_names, scenario_path


def test_every_shipped_scenario_loads():
    names = scenario_names()
    assert "stand" in names
    for name in names:
        s = load_scenario(scenario_path(name))
        assert isinstance(s, Scenario)
        assert s.description, f"{name} needs a description for `toro-balance list`"


def test_defaults_are_table_1_and_name_no_robot():
    generic = Scenario()
    assert generic.controller.balancer.end_effectors == []
    assert generic.controller.balancer.base_body == ""
    assert generic.controller.balancer.servo_joints == [] and generic.posture.joints == {}
    # TORO's frames, hands and posture come from its settings file, as a user's would.
    assert generic.controller.balancer.D_c == [169.0, 102.0, 0.0]  # Table 1
    b = scenario_from_data({}).controller.balancer
    assert b.base_body == "pelvis" and b.servo_joints == ["neck_yaw", "neck_pitch"]
    assert b.K_c == [1500.0, 1500.0, 3000.0]
    # TORO's settings raise the CoM damping (no joint friction in the simulation; the
    # departures table, docs/results.md).
    assert b.D_c == [270.0, 270.0, 380.0]
    assert b.L_c == [200.0, 100.0, 100.0]
    assert b.B_c == [15.0, 17.0, 10.0]
    feet = [e for e in b.end_effectors if e.name.endswith("foot")]
    hands = [e for e in b.end_effectors if e.name.endswith("hand")]
    assert [e.f_min for e in feet] == [50.0, 50.0] and [e.f_min for e in hands] == [20.0, 20.0]
    assert all(e.mu == 0.4 for e in b.end_effectors)
    assert feet[0].cop_x == [-0.07, 0.13] and hands[0].cop_y == [-0.03, 0.03]


def test_robot_settings_file_is_the_base_of_a_scenario(tmp_path):
    settings = tmp_path / "robot.yaml"
    settings.write_text(
        "controller:\n  balancer:\n    base_body: torso\n    K_c: [1, 2, 3]\n"
        "    end_effectors: [{name: foot, frame: sole, contact: point}]\n"
        "posture:\n  joints: {knee: 0.5}\n"
    )
    scenario = tmp_path / "s.yaml"
    scenario.write_text(
        "robot: {settings: robot.yaml}\ncontroller:\n  balancer:\n    K_c: [4, 5, 6]\n"
    )
    s = load_scenario(scenario)
    b = s.controller.balancer
    assert b.base_body == "torso" and b.K_c == [4.0, 5.0, 6.0]  # the scenario's key wins
    assert [e.contact for e in b.end_effectors] == ["point"] and s.posture.joints == {"knee": 0.5}
    # A posture replaces the settings' posture as a whole (the others at 0).
    assert load_scenario(scenario, ["posture.joints={hip: 0.1}"]).posture.joints == {"hip": 0.1}
    settings.write_text("controller:\n  balancr: {}\n")
    with pytest.raises(ConfigError, match=r"robot.yaml: unknown key 'controller.balancr'"):
        load_scenario(scenario)
    settings.write_text("robot: {settings: other.yaml}\n")
    with pytest.raises(ConfigError, match="'robot' belongs in the scenario"):
        load_scenario(scenario)
    scenario.write_text("robot: {settings: missing.yaml}\n")
    with pytest.raises(ConfigError, match="cannot read robot settings file"):
        load_scenario(scenario)
    (tmp_path / "empty.yaml").write_text("# a robot with no settings\n")
    with pytest.raises(ConfigError, match="'controller.balancer.base_body': set the floating"):
        scenario_from_data({"robot": {"settings": str(tmp_path / "empty.yaml")}}, "x.yaml")


def test_override_nested_and_list(tmp_path):
    s = load_scenario(
        scenario_path("stand"),
        [
            "duration=2.5",
            "controller.balancer.K_c=[1000, 1000, 2000]",
            "disturbances.pushes=[{body: pelvis, start_time: 1.0, duration: 0.05, force_W: [0, 300, 0]}]",
        ],
    )
    assert s.duration == 2.5
    assert s.controller.balancer.K_c == [1000.0, 1000.0, 2000.0]
    assert (
        load_scenario(scenario_path("stand"), ["plant.time_step=0.0005"]).plant.time_step == 0.0005
    )
    assert s.disturbances.pushes[0].force_W == [0.0, 300.0, 0.0]


def test_override_list_items_by_name_and_index():
    """``key[NAME]`` selects a list item by name (also in the robot's settings, which are
    merged first), ``key[N]`` by index; the other items and fields are kept."""
    s = load_scenario(
        scenario_path("redundancy_right"),
        [
            "planner.end_effectors[r_hand].wrenches=[{time: 4, F_W: [0, 89.7, 0, 0, 0, 0]}]",
            "controller.balancer.end_effectors[l_hand].K=[300, 300, 300]",
            "controller.balancer.end_effectors[0].f_min=60",
            "planner.end_effectors[r_foot]={wrenches: [{time: 4, F_W: [0, -44.85, 0, 0, 0, 0]}]}",
        ],
    )
    plan = {e.name: e for e in s.planner.end_effectors}
    assert plan["r_hand"].wrenches[0].F_W[1] == 89.7
    assert plan["r_hand"].assignment[0].balance == [0, 0, 1, 0, 0, 0]  # kept
    assert plan["r_foot"].wrenches[0].F_W[1] == -44.85  # appended
    assert plan["l_hand"].waypoints  # kept
    bal = {e.name: e for e in s.controller.balancer.end_effectors}
    assert list(bal) == ["r_foot", "l_foot", "r_hand", "l_hand"]
    assert bal["l_hand"].K == [300.0, 300.0, 300.0] and bal["l_hand"].f_min == 20.0
    assert bal["r_foot"].f_min == 60.0 and bal["r_hand"].K == [600.0, 600.0, 600.0]


@pytest.mark.parametrize(
    "override, needle",
    [
        ("planner.end_effectors[9].wrenches=[]", "'planner.end_effectors[9]': no item 9"),
        ("planner.com_sine[0].amplitude=1", "'com_sine' is not a list of sections"),
        ("planner.end_effectors[r_hand]=3", "'planner.end_effectors[r_hand]' expects a mapping"),
        (
            "planner.end_effectors[r_hand].wrench=[]",
            "unknown key 'planner.end_effectors[r_hand].wrench'",
        ),
        (
            "controller.balancer.end_effectors[l_hand].K=-1",
            "--set: 'controller.balancer.end_effectors[3].K'",
        ),
        ("planner.end_effectors[].x=1", "bad key"),
        ("controler.type=joint_pd", "unknown key 'controler'"),
        ("controller.balancer.Kc=[1, 2, 3]", "unknown key 'controller.balancer.Kc'"),
        ("duration=abc", "'duration': expected a number"),
        ("duration=-1", "'duration': must be > 0"),
        ("controller.type=mpc", "'controller.type'"),
        ("controller.balancer.K_c=[1, 2]", "'controller.balancer.K_c': needs 3"),
        (
            "controller.balancer.K_c=[-1, 2, 3]",
            "'controller.balancer.K_c[0]': must be > 0 [N/m], got -1.0",
        ),
        ("controller.balancer.end_effectors=[{name: a, mu: -0.4}]", "mu': must be > 0"),
        ("controller.balancer.qp_solver=qpoases", "qp_solver"),
        ("disturbances.pushes=[{bdy: pelvis}]", "unknown key 'disturbances.pushes[0].bdy'"),
        ("controller.balancer.end_effectors=[{frame: r_sole}]", "[0].name': set the end"),
        ("controller.balancer.end_effectors[l_hand].name=r_hand", "'r_hand' is listed twice"),
        ("disturbances.pushes=[{force_W: [1, 2]}]", "force_W': needs 3"),
        ("controller.feedforward=sometimes", "'controller.feedforward': expected true or false"),
        ("controller.balancer.feedforward=maybe", "expected true or false"),
        ("duration", "expects dotted.key=VALUE"),
        ("duration=[1, 2", "malformed YAML"),
        (
            "scene.step={enabled: true, foot: l_foot}",
            "'scene.step.foot': must be one of l_sole, r_sole, got 'l_foot'",
        ),
        ("scene.step.height=0.2", "'scene.step.height': must be in (0, 0.05] [m], got 0.2"),
        ("controller.balancer.null_space_damping=-1", "'controller.balancer.null_space_damping'"),
        ("plant.sap_near_rigid=1", "unknown key 'plant.sap_near_rigid' (known: adjacent_"),
        ("plant.sap_near_rigid_threshold=-1", "'plant.sap_near_rigid_threshold': must be >= 0"),
        ("plant.stiction_tolerance=0", "'plant.stiction_tolerance': must be > 0"),
        ("plant.penetration_allowance=0", "'plant.penetration_allowance': must be > 0"),
        ("plant.time_step=0", "'plant.time_step': must be > 0"),
    ],
)
def test_bad_overrides_name_the_key(override, needle):
    with pytest.raises(ConfigError) as e:
        load_scenario(scenario_path("stand"), [override])
    assert needle in str(e.value)
    assert "\n" not in str(e.value)


def test_feedforward_shorthand():
    s = load_scenario(scenario_path("tracking"), ["controller.feedforward=false"])
    assert s.controller.balancer.feedforward is False
    assert load_scenario(scenario_path("tracking")).controller.balancer.feedforward is True


def test_malformed_file_reports_file_and_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("duration: 1.0\ncontroller:\n  type: [joint_pd\n")
    with pytest.raises(ConfigError) as e:
        load_scenario(p)
    msg = str(e.value)
    assert str(p) in msg and (":3:" in msg or ":4:" in msg), msg


def test_unknown_key_in_file(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("duration: 1.0\nscene:\n  grond: flat\n")
    with pytest.raises(ConfigError, match=r"unknown key 'scene.grond'"):
        load_scenario(p)


def test_wrong_type_in_data():
    with pytest.raises(ConfigError, match=r"'analysis.settle_time': expected a number"):
        scenario_from_data({"analysis": {"settle_time": "soon"}})


def test_unknown_scenario_name():
    with pytest.raises(LookupError, match="unknown scenario 'nope'"):
        scenario_path("nope")


def test_an_error_names_where_the_bad_value_came_from(tmp_path):
    """A value set by --set is blamed on --set; one from the file, on the file."""
    with pytest.raises(ConfigError) as e:
        load_scenario(scenario_path("stand"), ["plant.time_step=0"])
    assert str(e.value).startswith("--set: 'plant.time_step'")
    bad = tmp_path / "bad.yaml"
    bad.write_text("duration: -2\n")
    with pytest.raises(ConfigError) as e:
        load_scenario(bad, ["plant.time_step=0.002"])
    assert str(e.value).startswith(f"{bad}: 'duration'")
