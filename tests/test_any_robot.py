"""The controller on robots the project did not model: the Unitree G1 humanoid and the
Solo12 quadruped from the PyPI package example-robot-data (test extra), built by the
examples (examples/g1_from_urdf.py, examples/quadruped_point_feet.py) with the defaults
derive_balancer_config gives, simulated sensors and the estimator in the loop."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from conftest import ROOT
from pydrake.multibody.tree import JointIndex
from pydrake.systems.analysis import Simulator

import toro_balance as tb
from toro_balance.gains import pd_damping_range, pd_stable
from toro_balance.sweep import capture_point_bound


def _example(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


G1 = _example("g1_from_urdf")
SOLO = _example("quadruped_point_feet")
# The acceptance for a robot the project did not model: CoM error < 5 mm
# standing and after a 3 cm shift (a fifth of the G1's 5 cm sole width, a tenth of
# Solo12's foot spacing).
COM_TOL = 0.005


def _com(plant, context):
    return plant.CalcCenterOfMassPositionInWorld(plant.GetMyContextFromRoot(context))


def _standing_error(sim, plant, c0, until: float) -> float:
    """The CoM's largest distance from ``c0`` [m] sampled every 0.1 s from 0.5 s (after
    settling) to ``until``, advancing ``sim``."""
    errors = []
    for t in np.arange(0.5, until, 0.1):
        sim.AdvanceTo(t)
        errors.append(np.linalg.norm(_com(plant, sim.get_context()) - c0))
    return max(errors)


def _frame_positions(plant, context, frames):
    ctx = plant.GetMyContextFromRoot(context)
    return np.array([plant.GetFrameByName(f).CalcPoseInWorld(ctx).translation() for f in frames])


def test_g1_stands_and_shifts_its_com_with_derived_defaults():
    shift = [tb.Waypoint(time=5.0), tb.Waypoint(time=6.5, offset_W=[0.0, 0.03, 0.0])]
    diagram, plant = G1.build(tb.PlannerConfig(com_waypoints=shift))
    sim = Simulator(diagram)
    sim.Initialize()
    c0 = _com(plant, sim.get_context())
    error = _standing_error(sim, plant, c0, 5.0)
    assert error < COM_TOL, error
    sim.AdvanceTo(7.5)
    c = _com(plant, sim.get_context())
    assert np.linalg.norm(c - (c0 + [0.0, 0.03, 0.0])) < COM_TOL, c - c0


def test_g1_survives_a_lateral_push_of_half_its_capture_point_bound():
    diagram0, plant0 = G1.build(estimator=False)
    ctx = plant0.CreateDefaultContext()
    corners = []
    for c in G1.SOLES:
        X = plant0.GetFrameByName(c.frame).CalcPoseInWorld(ctx)
        corners.append([X @ np.array([x, y, 0.0]) for x in c.cop_x for y in c.cop_y])
    cfg = tb.derive_balancer_config(plant0, "pelvis", G1.SOLES)
    geometry = {
        "com": plant0.CalcCenterOfMassPositionInWorld(ctx),
        "mass": plant0.CalcTotalMass(ctx),
        "corners": corners,
        "f_min": max(e.f_min for e in cfg.end_effectors),
    }
    bound = capture_point_bound("", 90.0, geometry=geometry)  # ankle strategy, sweep.py
    assert 10.0 < bound < 25.0, bound  # 33 kg, CoM 0.67 m high, feet 24 cm apart
    impulse = 0.5 * bound
    push = tb.Push(body="pelvis", start_time=1.0, duration=0.1, force_W=[0.0, impulse / 0.1, 0])
    diagram, plant = G1.build(pushes=[push])
    sim = Simulator(diagram)
    sim.Initialize()
    frames = [c.frame for c in G1.SOLES]
    soles0 = _frame_positions(plant, sim.get_context(), frames)
    pelvis = plant.GetBodyByName("pelvis")
    z0 = pelvis.EvalPoseInWorld(plant.GetMyContextFromRoot(sim.get_context())).translation()[2]
    c_start = _com(plant, sim.get_context())
    sim.AdvanceTo(4.0)
    ctx = plant.GetMyContextFromRoot(sim.get_context())
    # Standing (the project's fall criterion: pelvis above 0.7 of its height) on the
    # same footprint: no sole slid or lifted by more than a centimetre.
    assert pelvis.EvalPoseInWorld(ctx).translation()[2] > 0.7 * z0
    moved = np.abs(_frame_positions(plant, sim.get_context(), frames) - soles0).max()
    assert moved < 0.01, moved
    c = _com(plant, sim.get_context())
    assert abs(c[1]) < 0.03, c  # back over the feet (the sole's half-width is 2.5 cm)
    # The acceptance for a robot the project did not model: the CoM back within 5 mm of
    # where it stood 3 s after the push (the derived damping ratio 0.5; with Table 1's
    # ratios, 0.18 measured, it was still 10 mm off).
    sim.AdvanceTo(4.1)
    assert np.linalg.norm(_com(plant, sim.get_context()) - c_start) < 0.005


def test_quadruped_shifts_its_com_on_four_point_contacts():
    shift = [tb.Waypoint(time=1.0), tb.Waypoint(time=3.0, offset_W=[0.03, 0.0, 0.0])]
    diagram, plant = SOLO.build(tb.PlannerConfig(com_waypoints=shift))
    sim = Simulator(diagram)
    sim.Initialize()
    c0 = _com(plant, sim.get_context())
    frames = [f.frame for f in SOLO.FEET]
    feet0 = _frame_positions(plant, sim.get_context(), frames)
    sim.AdvanceTo(5.0)
    c = _com(plant, sim.get_context())
    assert np.linalg.norm(c - (c0 + [0.03, 0.0, 0.0])) < COM_TOL, c - c0
    # Within the support polygon (the feet's rectangle, x +-0.10 m), on the same feet.
    assert np.abs(_frame_positions(plant, sim.get_context(), frames) - feet0).max() < 0.005
    results = plant.get_contact_results_output_port().Eval(
        plant.GetMyContextFromRoot(sim.get_context())
    )
    loaded = {
        plant.get_body(results.point_pair_contact_info(k).bodyA_index()).name()
        for k in range(results.num_point_pair_contacts())
    } | {
        plant.get_body(results.point_pair_contact_info(k).bodyB_index()).name()
        for k in range(results.num_point_pair_contacts())
    }
    assert {f"{leg}_FOOT" for leg in SOLO.LEGS} <= loaded
    # AddBaseStateEstimator feeds the measured loads to the balancer too (its
    # re-acquisition of lost contacts): every foot reads a load.
    bal = diagram.GetSubsystemByName("balancer")
    loads = bal.GetInputPort("contact_loads").Eval(bal.GetMyContextFromRoot(sim.get_context()))
    assert (np.asarray(loads) > 1.0).all(), loads


def test_discrete_time_limit_matches_the_eigenvalues():
    """gains.py's closed form (Jury's test) against the spectral radius of the sampled
    joint with one period of delay, (q, qdot, q_prev, qdot_prev)."""
    rng = np.random.default_rng(3)
    dt = 1e-3
    for _ in range(300):
        inertia = 10 ** rng.uniform(-4.5, -1.0)
        K = 10 ** rng.uniform(-2, 2.5)
        D = 10 ** rng.uniform(-3, 1)
        a = dt / inertia
        A = np.array(
            [[1, dt, -dt * a * K, -dt * a * D], [0, 1, -a * K, -a * D], [1, 0, 0, 0], [0, 1, 0, 0]]
        )
        radius = np.abs(np.linalg.eigvals(A)).max()
        if abs(radius - 1.0) < 1e-6:
            continue  # (on the boundary: either answer)
        assert pd_stable(K, D, inertia, dt) == (radius < 1.0), (K, D, inertia)
    lo, hi = pd_damping_range(20.0, 3.7e-4, dt)  # the G1 wrist of the issue
    assert 0.34 < hi < 0.35 and 0.02 < lo < 0.022


def test_a_gain_beyond_a_joints_limit_is_refused_naming_joint_value_and_limit():
    with pytest.raises(tb.ConfigError) as err:
        G1.build(estimator=False, K_null=20.0, D_null=2.0, D_null_joints={}, K_null_joints={})
    msg = str(err.value)
    assert "\n" not in msg
    assert "wrist" in msg or "ankle" in msg, msg
    assert "D_null 2 " in msg and "limit" in msg, msg
    with pytest.raises(tb.ConfigError, match="no joint 'elbow'"):
        G1.build(estimator=False, D_null_joints={"elbow": 0.1})


def test_defaults_are_stable_on_every_joint():
    _, plant = G1.build(estimator=False)
    cfg = tb.derive_balancer_config(plant, "pelvis", G1.SOLES)
    M = plant.CalcMassMatrix(plant.CreateDefaultContext())
    for j in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(j))
        if joint.num_velocities() != 1:
            continue
        K = cfg.K_null_joints.get(joint.name(), cfg.K_null)
        D = cfg.D_null_joints.get(joint.name(), cfg.D_null)
        inertia = M[joint.velocity_start(), joint.velocity_start()]
        assert pd_stable(K, D, inertia, cfg.control_period), joint.name()
        assert D <= 0.5 * inertia / cfg.control_period + 1e-12  # the factor-2 margin
    # The CoM and hip impedances from their design targets (gains.py): damping ratio 0.5
    # on every axis, and Table 1's natural frequencies on TORO relative to its pendulum
    # frequency sqrt(g / h), here on the G1's own mass, inertia and CoM height.
    ctx = plant.CreateDefaultContext()
    m = plant.CalcTotalMass(ctx)
    com = plant.CalcCenterOfMassPositionInWorld(ctx)
    low = min(plant.GetFrameByName(c.frame).CalcPoseInWorld(ctx).translation()[2] for c in G1.SOLES)
    w0, w0_toro = np.sqrt(9.81 / (com[2] - low)), np.sqrt(9.81 / 0.956)
    for axis, (K_toro, L_toro, I_toro) in enumerate(
        zip((1500, 1500, 3000), (200, 100, 100), (16.96, 15.24, 2.95), strict=True)
    ):
        K, D = cfg.K_c[axis], cfg.D_c[axis]
        assert D / (2.0 * np.sqrt(K * m)) == pytest.approx(0.5, rel=1e-9)
        assert np.sqrt(K / m) / w0 == pytest.approx(np.sqrt(K_toro / 76.4) / w0_toro, rel=1e-9)
        L, B = cfg.L_c[axis], cfg.B_c[axis]
        inertia_c = L / (np.sqrt(L_toro / I_toro) * w0 / w0_toro) ** 2  # the I it used
        assert B / (2.0 * np.sqrt(L * inertia_c)) == pytest.approx(0.5, rel=1e-9)


@pytest.mark.parametrize(
    "change, match",
    [
        (
            lambda c: c.__setattr__("body", "") or setattr(c, "frame", "no_frame"),
            "no frame 'no_frame'",
        ),
        (
            lambda c: setattr(c, "contact", "line"),
            "contact': must be one of rectangle, point, got 'line'",
        ),
        (lambda c: setattr(c, "body", "no_such_link"), "no body 'no_such_link'"),
    ],
)
def test_bad_contact_sites_are_one_line_config_errors(change, match, monkeypatch):
    import copy

    soles = copy.deepcopy(G1.SOLES)
    change(soles[0])
    monkeypatch.setattr(G1, "SOLES", soles)
    with pytest.raises(tb.ConfigError, match=match) as err:
        G1.build(estimator=False)
    assert "\n" not in str(err.value)


def test_missing_sensor_frame_and_unactuated_joints_are_refused():
    from pydrake.all import AddMultibodyPlant, DiagramBuilder, MultibodyPlantConfig

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.001), builder)
    share = tb.example_robot_data()
    urdf = f"{share}/robots/g1_description/urdf/g1_29dof_rev_1_0.urdf"
    robot = tb.load_robot(plant, urdf, G1.SOLES, packages={"example-robot-data": share},
                          add_actuators=False)  # fmt: skip
    assert "dropped 24 collision meshes" in robot.summary()
    plant.Finalize()
    tb.stand_on_ground(plant, robot.instance, "pelvis", G1.POSTURE, [c.frame for c in G1.SOLES])
    cfg = tb.derive_balancer_config(plant, "pelvis", G1.SOLES)
    with pytest.raises(tb.ConfigError, match="joints without an actuator.*left_hip_pitch_joint"):
        tb.AddBalancingController(builder, plant, cfg)
    with pytest.raises(tb.ConfigError, match="no frame 'imu_on_the_moon'"):
        tb.AddSensors(builder, plant, robot.instance, [], "imu_on_the_moon")


def test_planner_schedules_name_the_balancers_end_effectors():
    plan = tb.PlannerConfig(end_effectors=[tb.EeSchedule(name="l_foot")])
    with pytest.raises(tb.ConfigError, match=r"planner.end_effectors\[0\].name.*left_foot"):
        G1.build(plan, estimator=False)


G1_SCENARIO = str(ROOT / "examples" / "g1_stand.yaml")


def test_run_sweep_and_bench_work_on_a_robot_described_in_the_scenario(tmp_path):
    """examples/g1_stand.yaml: the G1 described in its ``robot`` section, no settings
    file (the balancer derived), through the command line."""
    import json

    from conftest import run_cli

    p = run_cli("run", G1_SCENARIO, "--summary", str(tmp_path / "s.json"), "--require-up")
    assert p.returncode == 0, p.stderr
    # One line on what loading the URDF changed (Drake cannot use its STL collisions).
    assert "note: dropped 24 collision meshes Drake cannot use" in p.stderr
    s = json.loads((tmp_path / "s.json").read_text())
    assert not s["fell"] and s["qp_failures"] == 0
    assert s["com_error_max_m"] < COM_TOL  # (the 3 cm shift tracked within 5 mm)
    assert set(s["contacts"]) == {"left_foot", "right_foot"}
    assert all(c["fz_final"] > 50.0 for c in s["contacts"].values())  # both feet carry it
    p = run_cli(
        "sweep", "pushes", "--scenario", G1_SCENARIO, "--directions", "1", "--steps", "1",
        "--workers", "1", "--json", str(tmp_path / "sweep.json"),
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    sweep = json.loads((tmp_path / "sweep.json").read_text())
    (d,) = sweep["directions"]
    assert 10.0 < d["bound_Ns"] < 25.0, d  # the G1's ankle-strategy bound (see above)
    p = run_cli(
        "bench", "--quick", "--scenario", G1_SCENARIO, "--json", str(tmp_path / "bench.json")
    )
    assert p.returncode == 0, p.stderr
    b = json.loads((tmp_path / "bench.json").read_text())
    assert b["controller_tick_us"]["ticks"] > 400 and b["baseline"]["wall_over_baseline"] > 0


@pytest.mark.parametrize(
    "override, needle",
    [
        ("robot.model=no_such.urdf", "cannot read"),
        ("robot.imu_frame=imu_on_the_moon", "'robot.imu_frame': the model has no frame"),
        ("robot.base_body=''", "'robot.base_body': set the floating base"),
        ("scene.box.enabled=true", "TORO's scenes"),
        ("robot.contacts=[]", "'robot.contacts': needs at least one contact"),
        ("controller.balancer.D_null_joints={left_wrist_roll_joint: 2.0}", "discrete-time limit"),
    ],
)
def test_a_described_robot_is_refused_in_one_line(override, needle):
    from conftest import run_cli

    p = run_cli("run", G1_SCENARIO, "--duration", "0.01", "--set", override)
    assert p.returncode == 2, (p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], p.stderr


def test_a_described_robots_servo_joints_are_the_balancers(tmp_path):
    """The plant's PD holds exactly the joints the balancer leaves at zero torque: the
    robot section's servo_joints for a derived balancer, the settings file's for one
    given by a settings file."""
    import shutil

    from toro_balance.config import load_scenario
    from toro_balance.diagram import MakeStation

    def pd_joints(station):
        plant = station.plant
        return {
            plant.get_joint_actuator(i).joint().name()
            for i in plant.GetJointActuatorIndices(station.robot)
            if plant.get_joint_actuator(i).has_controller()
        }

    scenario = tmp_path / "g1.yaml"
    shutil.copy(G1_SCENARIO, scenario)
    derived = load_scenario(scenario, ["robot.servo_joints=[waist_yaw_joint]"])
    station = MakeStation(derived)
    assert station.balancer.config.servo_joints == ["waist_yaw_joint"]
    assert pd_joints(station) == {"waist_yaw_joint"}
    (tmp_path / "settings.yaml").write_text(
        "controller:\n  balancer:\n    base_body: pelvis\n"
        "    servo_joints: [waist_roll_joint]\n    D_null: 0.1\n"
        "    end_effectors:\n"
        "      - {name: left_foot, frame: left_sole, cop_x: [-0.05, 0.12], cop_y: [-0.025, 0.025]}\n"
        "      - {name: right_foot, frame: right_sole, cop_x: [-0.05, 0.12], cop_y: [-0.025, 0.025]}\n"
    )
    given = load_scenario(scenario, ["robot.settings=settings.yaml", "robot.servo_joints=[]"])
    station = MakeStation(given)
    assert station.balancer.config.servo_joints == ["waist_roll_joint"]
    assert pd_joints(station) == {"waist_roll_joint"}


def test_an_imu_behind_the_waist_gives_the_same_standing_as_one_on_the_pelvis():
    """The G1's URDF has an IMU on the torso, behind the three waist joints: the
    estimator maps it to the pelvis through the measured joints each tick, so the robot
    stands as with the pelvis IMU (5 s: CoM error below 1 mm, the acceptance for a robot
    the project did not model, and within 0.1 mm of the pelvis IMU's run; the estimate's
    orientation error within 0.05 deg of it). Taking the torso's mounting once from the
    default posture made the robot fall at 2.5 s."""
    from conftest import run_scenario

    runs = {}
    for frame in ("imu_in_pelvis", "imu_in_torso"):
        _, s = run_scenario(
            str(ROOT / "examples" / "g1_stand.yaml"),
            f"robot.imu_frame={frame}",
            "planner.com_waypoints=[]",
            duration=5.0,
        )
        assert not s["fell"], (frame, s["fall_reason"])
        runs[frame] = s
    torso, pelvis = runs["imu_in_torso"], runs["imu_in_pelvis"]
    assert torso["com_error_max_m"] < 1e-3, torso["com_error_max_m"]
    assert abs(torso["com_error_max_m"] - pelvis["com_error_max_m"]) < 1e-4
    assert (
        abs(
            torso["estimator_orientation_error_max_deg"]
            - pelvis["estimator_orientation_error_max_deg"]
        )
        < 0.05
    )


_TET = "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"
_BOT = """<?xml version="1.0"?>
<robot name="bot">
  <link name="base">
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><mesh filename="meshes/tet.obj"/></geometry>
      <material name="grey"><texture filename="meshes/grey.png"/></material></visual>
    <collision><geometry><mesh filename="meshes/tet.obj"/></geometry></collision>
    <collision><geometry><mesh filename="meshes/tet.stl"/></geometry></collision>
  </link>
  <link name="foot">
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="j" type="revolute"><parent link="base"/><child link="foot"/>
    <axis xyz="0 0 1"/><limit effort="10" lower="-1" upper="1"/>
    <safety_controller k_velocity="1"/></joint>
  JOINT2
</robot>
"""


def _bot(tmp_path, joint2: str = "") -> str:
    (tmp_path / "meshes").mkdir(exist_ok=True)
    (tmp_path / "meshes" / "tet.obj").write_text(_TET)
    (tmp_path / "meshes" / "grey.png").write_bytes(b"")
    path = tmp_path / "bot.urdf"
    path.write_text(_BOT.replace("JOINT2", joint2))
    return str(path)


def _load(path):
    from pydrake.all import AddMultibodyPlantSceneGraph, DiagramBuilder

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.001)
    site = tb.ContactSite(name="f", frame="foot_sole", body="foot", contact="point")
    return tb.load_robot(plant, path, [site])


def test_relative_mesh_paths_load_and_drakes_messages_name_the_users_file(tmp_path, caplog):
    """Most published URDFs name their meshes relative to the file: they load (a mesh and
    a texture). Drake's warnings name the user's file and the line in it (the
    safety_controller on line 15), not the string the loader parsed; the STL collision
    mesh Drake cannot use is dropped and said so."""
    path = _bot(tmp_path)
    with caplog.at_level("WARNING", logger="drake"):
        robot = _load(path)
    assert "dropped 1 collision meshes" in robot.summary()
    warned = [r.getMessage() for r in caplog.records if "safety_controller" in r.getMessage()]
    assert warned and warned[0].startswith(f"{path}:15: warning"), warned
    assert not any("<literal-string>" in r.getMessage() for r in caplog.records)


def test_model_errors_name_the_users_file_and_line(tmp_path):
    """A joint of a type Drake does not know (line 16): one ConfigError with the user's
    file and line; a file that is not XML or not UTF-8: one line each."""
    path = _bot(
        tmp_path, '<joint name="k" type="banana"><parent link="base"/><child link="foot"/></joint>'
    )
    with pytest.raises(tb.ConfigError) as e:
        _load(path)
    assert str(e.value).startswith(f"load_robot: {path}:16: error"), str(e.value)
    bad = tmp_path / "broken.urdf"
    bad.write_text('<robot name="x">\n  <link name="a">\n</robot>\n')
    with pytest.raises(tb.ConfigError, match=r"broken.urdf':3:\d+: malformed XML"):
        _load(str(bad))
    latin = tmp_path / "latin.urdf"
    latin.write_bytes('<robot name="caf\xe9"/>'.encode("latin-1"))
    with pytest.raises(tb.ConfigError, match="is not UTF-8 text"):
        _load(str(latin))


_SLIDER = """<link name="slider">
    <inertial><mass value="MASS"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="slide" type="prismatic"><parent link="base"/><child link="slider"/>
    <axis xyz="1 0 0"/><limit effort="10" lower="-1" upper="1"/></joint>"""


def test_misuse_of_the_loading_api_is_one_config_error_naming_the_culprit(tmp_path):
    """A finalized plant, an unknown base body or contact frame, a posture naming a joint
    that is not revolute or an angle that is not finite, a joint that moves no mass, a
    station for a scenario that names no robot: each one ConfigError naming what is
    wrong."""
    from pydrake.all import AddMultibodyPlantSceneGraph, DiagramBuilder

    site = [tb.ContactSite(name="f", frame="foot_sole", body="foot", contact="point")]

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.001)
    robot = tb.load_robot(plant, _bot(tmp_path, _SLIDER.replace("MASS", "1")), site)
    plant.Finalize()
    with pytest.raises(tb.ConfigError, match="the plant is finalized"):
        tb.load_robot(plant, _bot(tmp_path), site)
    for args, needle in (
        (("nobody", {}, ["foot_sole"]), "no body 'nobody'"),
        (("foot", {}, ["foot_sole"]), "'foot' is not the robot's floating base"),
        (("base", {}, ["nope"]), "no frame 'nope'"),
        (("base", {}, []), "no contact frames"),
        (
            ("base", {"slide": 0.1}, ["foot_sole"]),
            "'posture.joints.slide': 'slide' is a prismatic joint",
        ),
        (("base", {"j": float("nan")}, ["foot_sole"]), "'posture.joints.j': nan is not a finite"),
    ):
        with pytest.raises(tb.ConfigError, match=needle):
            tb.stand_on_ground(plant, robot.instance, *args)
    # A link without <inertial> (mass 0; Drake's parser itself replaces a negative or
    # zero <mass> with a warning naming the line) on a prismatic joint.
    builder = DiagramBuilder()
    p2, _ = AddMultibodyPlantSceneGraph(builder, 0.001)
    massless = _SLIDER.split("<joint")[1]
    tb.load_robot(p2, _bot(tmp_path, '<link name="slider"/>\n  <joint' + massless), site)
    p2.Finalize()
    with pytest.raises(tb.ConfigError, match="joint 'slide' moves no mass"):
        tb.derive_balancer_config(p2, "base", site)
    with pytest.raises(tb.ConfigError, match="the scenario names no robot"):
        tb.MakeStation(tb.Scenario())


def test_a_second_controller_on_the_same_robot_is_refused():
    """The synthetic four-legged robot: a second AddBalancingController that would drive
    the same actuation input, or one under a name the diagram has, is refused."""
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.framework import DiagramBuilder

    from toro_balance.testing.synthetic import (
        add_legged_robot,
        legged_balancer_config,
        nominal_posture,
    )

    diagram_builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.001), diagram_builder)
    robot = add_legged_robot(plant, 4)
    plant.Finalize()
    nominal_posture(plant, robot, 4)
    cfg = legged_balancer_config(4)
    tb.AddBalancingController(diagram_builder, plant, cfg)
    with pytest.raises(tb.ConfigError, match="actuation input is connected already"):
        tb.AddBalancingController(diagram_builder, plant, cfg, name="second")
    with pytest.raises(tb.ConfigError, match="a system named 'balancer'"):
        tb.AddBalancingController(diagram_builder, plant, cfg, connect_actuation=False)


def _placed(urdf: str, sites, base: str, posture: dict, upright=None):
    """A published robot (example-robot-data) loaded with ``sites`` on a floor and stood
    in ``posture`` (``upright``: the frames stand_on_ground checks); (builder, plant,
    robot)."""
    from pydrake.all import AddMultibodyPlant, DiagramBuilder, MultibodyPlantConfig

    share = tb.example_robot_data()
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.001), builder)
    robot = tb.load_robot(
        plant, f"{share}/robots/{urdf}", sites, packages={"example-robot-data": share}
    )
    tb.add_ground(plant, tb.SceneConfig())
    plant.Finalize()
    frames = [f.frame for f in sites]
    tb.stand_on_ground(plant, robot.instance, base, posture, frames, upright)
    return builder, plant, robot


def _suggested_rpy(message: str) -> list[float]:
    """The rpy that stand_on_ground's refusal of a leaning frame suggests."""
    import re

    return [float(v) for v in re.search(r"rpy \[([^\]]*)\]", message).group(1).split(",")]


def test_a_leaning_foot_frame_is_refused_and_its_rpy_aligns_it():
    """Solo12 with its knees bent (KFE = -2 HFE: the lower legs lean 0.6 rad): its foot
    frames, added on the lower legs with the legs' axes, lean 34 deg from the ground
    normal; stand_on_ground refuses the first naming it, its tilt and the rpy that
    aligns it; with that rpy on every ContactSite the robot stands (2 s, estimator in the
    loop: no fall, its base within 1 cm of where it started)."""
    posture = {f"{leg}_{j}": s * a for leg in SOLO.LEGS for s in ((1.0,) if leg[0] == "F" else (-1.0,))
               for j, a in (("HFE", 0.6), ("KFE", -1.2))}  # fmt: skip

    def build(feet, upright=None):
        return _placed("solo_description/robots/solo12.urdf", feet, "base_link", posture, upright)

    with pytest.raises(tb.ConfigError) as e:
        build(SOLO.FEET)
    msg = str(e.value)
    assert "contact frame 'FL_contact' leans 34.4 deg" in msg, msg
    assert abs(_suggested_rpy(msg)[1]) == pytest.approx(0.6, abs=1e-3)  # (the lower leg's pitch)
    aligned = []
    for f in SOLO.FEET:
        with pytest.raises(tb.ConfigError) as e2:
            build(SOLO.FEET, [f.frame])
        aligned.append(tb.ContactSite(**{**f.__dict__, "rpy": _suggested_rpy(str(e2.value))}))
    builder, plant, robot = build(aligned)
    config = tb.derive_balancer_config(plant, "base_link", aligned)
    ports = tb.AddBalancingController(builder, plant, config, connect_state=False)
    joints = ports.balancer.model.joint_names()
    sensors = tb.AddSensors(builder, plant, robot.instance, joints, "base_link",
                            contact_frames=[f.frame for f in aligned])  # fmt: skip
    tb.AddBaseStateEstimator(builder, ports, sensors)
    sim = Simulator(builder.Build())
    sim.Initialize()
    ctx = plant.GetMyContextFromRoot(sim.get_context())
    base = plant.GetBodyByName("base_link")
    p0 = base.EvalPoseInWorld(ctx).translation().copy()
    sim.AdvanceTo(2.0)
    assert np.linalg.norm(base.EvalPoseInWorld(ctx).translation() - p0) < 0.01


# Unitree Go2 (example-robot-data): 16 kg on four point feet, the feet's frames on the
# foot links (the lower legs' axes, leaning 37.7 deg in the SRDF's standing posture)
# turned upright by the rpy stand_on_ground suggests, the IMU on its own link.
GO2_LEGS = ("FL", "FR", "RL", "RR")
GO2_POSTURE = {
    f"{leg}_{j}": v
    for leg in GO2_LEGS
    for j, v in (("hip_joint", 0.068 if leg[1] == "L" else -0.068), ("thigh_joint", 0.785),
                 ("calf_joint", -1.44))
}  # fmt: skip


def _go2(pushes=None, plan=None):
    from toro_balance.systems.disturbances import PushSchedule

    def feet(rpy):
        return [tb.ContactSite(name=f"{leg}_foot", frame=f"{leg}_contact", body=f"{leg}_foot",
                               contact="point", rpy=rpy.get(leg, [0.0] * 3)) for leg in GO2_LEGS]  # fmt: skip

    def placed(sites, upright=None):
        return _placed("go2_description/urdf/go2.urdf", sites, "base", GO2_POSTURE, upright)

    rpy = {}
    for leg in GO2_LEGS:
        with pytest.raises(tb.ConfigError, match=f"'{leg}_contact' leans 37.7 deg") as e:
            placed(feet({}), [f"{leg}_contact"])
        rpy[leg] = _suggested_rpy(str(e.value))
    sites = feet(rpy)
    builder, plant, robot = placed(sites)
    cfg = tb.derive_balancer_config(plant, "base", sites)
    ports = tb.AddBalancingController(builder, plant, cfg, planner_config=plan, connect_state=False)
    sensors = tb.AddSensors(builder, plant, robot.instance, ports.balancer.model.joint_names(),
                            "imu", contact_frames=[f.frame for f in sites])  # fmt: skip
    tb.AddBaseStateEstimator(builder, ports, sensors)
    if pushes:
        push = builder.AddSystem(PushSchedule(plant, pushes))
        builder.Connect(push.get_output_port(), plant.get_applied_spatial_force_input_port())
    return builder.Build(), plant, sites, cfg


def test_go2_stands_shifts_and_survives_half_its_lateral_bound():
    """Go2 through the public path with the derived defaults, its IMU and the estimator:
    stands (CoM error < 1 mm), a 3 cm lateral shift ends within 2 mm, and a 50 ms
    lateral push of half its capture-point bound leaves the CoM within 5 mm 3 s later
    (the issue's acceptance for a robot the project did not model). With the contact-loss
    distance scaled by its CoM height (6 mm) a foot was declared lost in that push and it
    rolled over."""
    shift = [tb.Waypoint(time=2.0), tb.Waypoint(time=3.5, offset_W=[0.0, 0.03, 0.0])]
    diagram, plant, sites, cfg = _go2(plan=tb.PlannerConfig(com_waypoints=shift))
    assert cfg.contact_loss_distance == 0.02
    sim = Simulator(diagram)
    sim.Initialize()
    c0 = _com(plant, sim.get_context())
    error = _standing_error(sim, plant, c0, 2.0)
    assert error < 1e-3, error
    sim.AdvanceTo(5.5)
    assert np.linalg.norm(_com(plant, sim.get_context()) - c0 - [0.0, 0.03, 0.0]) < 2e-3
    ctx = plant.CreateDefaultContext()
    geometry = {
        "com": plant.CalcCenterOfMassPositionInWorld(ctx),
        "mass": plant.CalcTotalMass(ctx),
        "corners": [
            [plant.GetFrameByName(f.frame).CalcPoseInWorld(ctx).translation()] for f in sites
        ],
        "f_min": max(e.f_min for e in cfg.end_effectors),
    }
    bound = capture_point_bound("", 90.0, geometry=geometry)
    push = tb.Push(body="base", start_time=1.0, duration=0.05, force_W=[0.0, 0.5 * bound / 0.05, 0])
    diagram, plant, _, _ = _go2(pushes=[push])
    sim = Simulator(diagram)
    sim.Initialize()
    c0 = _com(plant, sim.get_context())
    sim.AdvanceTo(4.05)
    assert np.linalg.norm(_com(plant, sim.get_context()) - c0) < 0.005


# PAL Talos (example-robot-data, the reduced model): 90 kg, its IMU on the torso behind
# the two waist joints, its grippers' fixed joints carrying <mimic> tags Drake refuses
# (load_robot drops them), the SRDF's half-sitting posture.
TALOS_POSTURE = {
    "arm_left_1_joint": 0.25847, "arm_left_2_joint": 0.173046, "arm_left_3_joint": -0.0002,
    "arm_left_4_joint": -0.525366, "arm_left_7_joint": 0.1, "arm_right_1_joint": -0.25847,
    "arm_right_2_joint": -0.173046, "arm_right_3_joint": 0.0002,
    "arm_right_4_joint": -0.525366, "arm_right_7_joint": 0.1, "torso_2_joint": 0.006761,
    **{f"leg_{s}_{j}_joint": v for s in ("left", "right")
       for j, v in ((3, -0.411354), (4, 0.859395), (5, -0.448041), (6, -0.001708))},
}  # fmt: skip
# The sole's collision box in talos_reduced_box.urdf: 0.21 x 0.13 m, here 1 cm inside.
TALOS_SOLES = [
    tb.ContactSite(name=f"{s}_foot", frame=f"{s}_sole_link", cop_x=[-0.1, 0.1], cop_y=[-0.06, 0.06])
    for s in ("left", "right")
]


def _talos(pushes=None):
    from pydrake.all import AddMultibodyPlant, DiagramBuilder, MultibodyPlantConfig

    from toro_balance.systems.disturbances import PushSchedule

    share = tb.example_robot_data()
    urdf = f"{share}/robots/talos_data/robots/talos_reduced.urdf"
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.001), builder)
    robot = tb.load_robot(plant, urdf, TALOS_SOLES, packages={"example-robot-data": share})
    assert "dropped the <mimic> of 12 fixed joints" in robot.summary()
    tb.add_ground(plant, tb.SceneConfig())
    plant.Finalize()
    frames = [c.frame for c in TALOS_SOLES]
    tb.stand_on_ground(plant, robot.instance, "base_link", TALOS_POSTURE, frames)
    cfg = tb.derive_balancer_config(plant, "base_link", TALOS_SOLES)
    ports = tb.AddBalancingController(builder, plant, cfg, connect_state=False)
    joints = ports.balancer.model.joint_names()
    sensors = tb.AddSensors(
        builder, plant, robot.instance, joints, "imu_link", contact_frames=frames
    )
    tb.AddBaseStateEstimator(builder, ports, sensors)
    if pushes:
        push = builder.AddSystem(PushSchedule(plant, pushes))
        builder.Connect(push.get_output_port(), plant.get_applied_spatial_force_input_port())
    return builder.Build(), plant, cfg


def test_talos_with_its_torso_imu_stands_and_survives_half_its_lateral_bound():
    """A heavier humanoid, 90 kg, its IMU behind two waist joints: stands 3 s (CoM error
    below 1 mm), and a 50 ms lateral push of half its ankle capture-point bound leaves
    the CoM within 5 mm 3 s later. (With the IMU's mounting taken once from the default
    posture and Table 1's damping ratios such a humanoid swung at ~1 Hz and fell.)"""
    diagram, plant, cfg = _talos()
    assert plant.CalcTotalMass(plant.CreateDefaultContext()) > 85.0
    sim = Simulator(diagram)
    sim.Initialize()
    c0 = _com(plant, sim.get_context())
    error = _standing_error(sim, plant, c0, 3.0)
    assert error < 1e-3, error
    ctx = plant.CreateDefaultContext()
    corners = [
        [plant.GetFrameByName(c.frame).CalcPoseInWorld(ctx) @ np.array([x, y, 0.0])
         for x in c.cop_x for y in c.cop_y]
        for c in TALOS_SOLES
    ]  # fmt: skip
    geometry = {
        "com": plant.CalcCenterOfMassPositionInWorld(ctx),
        "mass": plant.CalcTotalMass(ctx),
        "corners": corners,
        "f_min": max(e.f_min for e in cfg.end_effectors),
    }
    bound = capture_point_bound("", 90.0, geometry=geometry)
    push = tb.Push(
        body="base_link", start_time=1.0, duration=0.05, force_W=[0.0, 0.5 * bound / 0.05, 0]
    )
    diagram, plant, _ = _talos([push])
    sim = Simulator(diagram)
    sim.Initialize()
    c0 = _com(plant, sim.get_context())
    sim.AdvanceTo(4.05)
    assert np.linalg.norm(_com(plant, sim.get_context()) - c0) < 0.005
