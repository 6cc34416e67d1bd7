"""The command line: exit codes, one-line errors, the summary JSON."""

from __future__ import annotations

import json

import pytest
from conftest import ROOT
from conftest import run_cli as _run


def test_list_names_every_scenario():
    p = _run("list")
    assert p.returncode == 0
    names = {line.split()[0] for line in p.stdout.splitlines() if line.strip()}
    assert names == {f.stem for f in (ROOT / "diagrams").glob("*.yaml")}


@pytest.mark.parametrize(
    "args, needle",
    [
        (["run", "no_such_scenario"], "unknown scenario 'no_such_scenario'"),
        (["run", "stand", "--set", "controller.bogus=1"], "unknown key 'controller.bogus'"),
        (["run", "stand", "--set", "duration=fast"], "'duration': expected a number"),
        (["run", "stand", "--duration", "-3"], "--duration: 'duration': must be > 0 [s], got -3.0"),
        (["run", "stand", "--set", "posture.joints.r_knee=-1.0"], "posture.joints.r_knee"),
        (["run", "stand", "--set", "posture.joints.r_kne=0.1"], "no joint 'r_kne'"),
        (["run", "stand", "--frobnicate"], "unrecognized arguments"),
        (
            [
                "run",
                "stand",
                "--set",
                "controller.balancer.end_effectors=[{name: r_foot, frame: r_sole, f_min: 400}, {name: l_foot, frame: l_sole, f_min: 400}]",
            ],
            "not below the robot's weight",
        ),
        (
            [
                "run",
                "stand",
                "--set",
                "controller.balancer.end_effectors=[{name: r_foot, frame: r_soul}]",
            ],
            "no frame 'r_soul'",
        ),
        (["run", "stand", "--set", "scene.ground=ice"], "'scene.ground'"),
        (
            ["run", "stand", "--set", "sensors.imu.gyro_noise=-1"],
            "'sensors.imu.gyro_noise': must be >= 0",
        ),
        (
            ["run", "stand", "--set", "controller.balancer.free_weight=-1e8"],
            "--set: 'controller.balancer.free_weight': must be > 0, got -100000000.0",
        ),
        (
            ["run", "stand", "--set", "estimator.load_range=[60, 10]"],
            "'estimator.load_range': must be [f0, f1] [N] with 0 <= f0 < f1",
        ),
        # A QP back end that does not exist (an old scenario's native) is refused.
        (
            ["run", "stand", "--set", "controller.balancer.qp_solver=native"],
            "--set: 'controller.balancer.qp_solver': must be one of daqp, osqp, clarabel, "
            "got 'native'",
        ),
        # Output paths are checked before anything runs (a mistyped one costs no run).
        (
            ["run", "stand", "--summary", "/no_such_dir/s.json"],
            "--summary: no directory '/no_such_dir'",
        ),
        (["run", "stand", "--log", str(ROOT)], "--log: '" + str(ROOT) + "' is a directory"),
        (["run", "stand", "--plot", "/no_such_dir/f.png"], "--plot: no directory"),
        (["run", "stand", "--html", "/no_such_dir/r.html"], "--html: no directory"),
        (["run", "stand", "--plot", "/tmp/f.pngx"], "--plot: cannot write '/tmp/f.pngx'"),
        (["sweep", "pushes", "--plot", "/tmp/p.xyz"], "the extension must be one of"),
        (["run", "stand", "--port", "99999"], "--port must be in 0..65535, got 99999"),
        (
            ["run", "stand", "--set", "controller.balancer.control_period=1e-7"],
            "'controller.balancer.control_period': must be >= 'plant.time_step' (0.001 s)",
        ),
        (
            ["run", "stand", "--duration", "0.5", "--set", "sensors.period=10"],
            "'sensors.period': must be <= 'duration' (0.5 s), got 10.0",
        ),
        (
            ["run", "stand", "--set", "controller.balancer.relax_torque=-5"],
            "--set: 'controller.balancer.relax_torque': must be > 0 [N m], got -5.0",
        ),
        (
            ["run", "stand", "--set", "controller.balancer.servo_kp=-1"],
            "--set: 'controller.balancer.servo_kp': must be >= 0 [N m/rad], got -1.0",
        ),
        (
            ["run", "stand", "--set", "controller.balancer.D_null=-2"],
            "--set: 'controller.balancer.D_null': must be >= 0 [N m s/rad], got -2.0",
        ),
        (
            ["run", "stand", "--set", "controller.balancer.K_null=1e9"],
            "--set: 'controller.balancer.K_null': null-space gains of joint",
        ),
        (
            ["run", "stand", "--set", "disturbances.pushes=[{body: world, force_W: [1, 0, 0]}]"],
            "--set: 'disturbances.pushes[0].body': the world body cannot be pushed",
        ),
        (
            [
                "run",
                "redundancy_right",
                "--set",
                "disturbances.pushes=[{body: bar, force_W: [1, 0, 0]}]",
            ],
            "'bar' is fixed to the world and cannot be pushed",
        ),
        (
            ["run", "stand", "--set", "controller.balancer.end_effectors[l_hand].frame=r_sole"],
            "'controller.balancer.end_effectors[3].frame': 'r_sole' is also r_foot's frame",
        ),
        (
            ["run", "stand", "--set", "planner.com_sine={amplitude: 0.05, axis: [0, 0, 0]}"],
            "'planner.com_sine.axis': must not be zero",
        ),
        (["run", "stand", "--duration", "nan"], "--duration: 'duration': must be finite"),
        (
            ["run", "stand", "--duration", "0.0005"],
            "--duration: 'controller.balancer.control_period': must be <= 'duration'",
        ),
        (
            [
                "sweep",
                "pushes",
                "--directions",
                "1",
                "--set",
                "controller.balancer.end_effectors[l_foot].frame=l_soul",
            ],
            "--set: 'controller.balancer.end_effectors[1].frame': no frame 'l_soul'",
        ),
        (["bench", "--json", "/no_such_dir/b.json"], "--json: no directory '/no_such_dir'"),
        (["sweep", "pushes", "--json", "/no_such_dir/p.json"], "--json: no directory"),
    ],
)
def test_bad_input_exits_2_with_one_line(args, needle):
    p = _run(*args)
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, p.stderr
    assert needle in lines[0]
    assert "Traceback" not in p.stderr


def test_malformed_and_unknown_keys_in_files(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("duration: 1.0\ncontroller:\n  type: [joint_pd\n")
    p = _run("run", str(bad))
    assert p.returncode == 2 and f"{bad}:4:" in p.stderr and "Traceback" not in p.stderr
    unknown = tmp_path / "unknown.yaml"
    unknown.write_text("duration: 1.0\nplanner:\n  com_wayponts: []\n")
    p = _run("run", str(unknown))
    assert p.returncode == 2 and "unknown key 'planner.com_wayponts'" in p.stderr
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text("duration: [1.0]\n")
    p = _run("run", str(wrong))
    assert p.returncode == 2 and "'duration': expected a number" in p.stderr


def test_stand_with_the_baseline_does_not_fall(tmp_path):
    """... and every output goes to exactly the path given (no extension appended)."""
    out = tmp_path / "s.json"
    log = tmp_path / "run_log"
    p = _run(
        "run",
        "stand",
        "--duration",
        "5",
        "--set",
        "controller.type=joint_pd",
        "--summary",
        str(out),
        "--log",
        str(log),
    )
    assert p.returncode == 0, p.stderr
    assert sorted(x.name for x in tmp_path.iterdir()) == ["run_log", "s.json"]
    import numpy as np

    assert len(np.load(log)["state_t"]) > 900  # an .npz under the name given
    s = json.loads(out.read_text())
    assert s["fell"] is False and s["fall_reason"] is None and s["error"] is None
    assert s["duration_s"] == pytest.approx(5.0)
    for key in ("com_error_max_m", "com_error_rms_m", "com_error_final_m", "real_time_factor"):
        assert isinstance(s[key], float)
    for key in (
        "scenario",
        "duration_s",
        "fell",
        "com_error_max_m",
        "com_error_rms_m",
        "com_error_final_m",
        "hip_error_max_deg",
        "estimator_position_error_max_m",
        "estimator_orientation_error_max_deg",
        "qp_failures",
        "contacts_lost",
        "torque_limit_excess",
        "contacts",
        "controller_tick_us",
        "real_time_factor",
    ):
        assert key in s
    # Standing still: the feet carry the robot's weight m g = 76.4 * 9.81 N (within 1 %).
    fz = s["contacts"]["r_foot"]["fz_final"] + s["contacts"]["l_foot"]["fz_final"]
    assert fz == pytest.approx(76.4 * 9.81, rel=0.01)


def test_a_write_error_after_the_run_is_one_line():
    # The path passes the checks before the run (/dev/full exists and is writable), but
    # writing it fails (no space): one line, exit code 2.
    p = _run("run", "stand", "--duration", "0.02", "--summary", "/dev/full")
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert lines == [
        "toro-balance: error: could not write an output file: [Errno 28] No space left on device"
    ]


def test_a_closed_pipe_ends_quietly():
    # `toro-balance list | head -0`: no one reads the listing (a pipe whose read end is
    # closed before the command writes).
    import os
    import subprocess

    from conftest import CLI

    r, w = os.pipe()
    os.close(r)
    try:
        p = subprocess.run([*CLI, "list"], stdout=w, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(w)
    assert p.returncode == 141, p.stderr
    assert p.stderr.strip() == ""


def test_the_summary_is_strict_json_when_a_value_is_undefined(tmp_path):
    """A CoM reference 1e300 m away overflows the controller's arithmetic: the balancer
    goes to its safe output (nan_input), the run ends normally, and the summary is
    strict JSON with null for the undefined errors (no Infinity or NaN)."""
    out = tmp_path / "s.json"
    p = _run(
        "run",
        "stand",
        "--duration",
        "0.2",
        "--summary",
        str(out),
        "--set",
        "planner.com_waypoints=[{time: 0.1, offset_W: [1e300, 0, 0]}]",
    )
    assert p.returncode == 0, p.stderr[-2000:]

    def refuse(constant):
        raise ValueError(f"not strict JSON: {constant}")

    s = json.loads(out.read_text(), parse_constant=refuse)
    assert s["com_error_final_m"] is None


def test_a_key_given_twice_in_a_scenario_file_is_refused(tmp_path):
    f = tmp_path / "dup.yaml"
    f.write_text("duration: 1.0\nduration: 2.0\n")
    p = _run("run", str(f))
    assert p.returncode == 2
    assert p.stderr.strip().endswith("key 'duration' given twice") and "Traceback" not in p.stderr


def test_a_scenario_file_that_is_not_utf8_is_refused_in_one_line(tmp_path):
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes("description: 'caf\u00e9'\nduration: 1.0\n".encode("latin-1"))
    p = _run("run", str(bad))
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip() == f"toro-balance: error: {bad}: not a UTF-8 text file (byte 17)"


def test_a_value_from_the_robot_settings_file_is_blamed_on_that_file(tmp_path):
    """A scenario on a settings file of its own whose D_null is negative: the message
    names the settings file, not the scenario (nor --set)."""
    settings = tmp_path / "robot.yaml"
    toro = (ROOT / "models" / "toro" / "settings.yaml").read_text()
    settings.write_text(toro.replace("  balancer:\n", "  balancer:\n    D_null: -1.0\n", 1))
    scenario = tmp_path / "s.yaml"
    scenario.write_text(f"robot:\n  settings: {settings}\nduration: 1.0\n")
    p = _run("run", str(scenario))
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip() == (
        f"toro-balance: error: {settings}: 'controller.balancer.D_null': must be >= 0 "
        "[N m s/rad], got -1.0"
    )
