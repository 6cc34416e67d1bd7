"""What counts as a fall (analysis.fall_reason) and a simulation that fails while it runs.

Thresholds: the scenario's ``analysis.*`` defaults, whose physical reasons are in
docs/robustness.md ("What counts as a fall"); the pushes are 50 ms at the pelvis.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import run_cli

from toro_balance.analysis import _first_held, fall_reason, simulate
from toro_balance.config import load_scenario
from toro_balance.diagram import build_diagram
from toro_balance.resources import scenario_path


def _push(force: list[float], duration: float = 0.05) -> str:
    return f"disturbances.pushes=[{{start_time: 0.5, duration: {duration}, force_W: {force}}}]"


@pytest.fixture(scope="module")
def stand_station():
    return build_diagram(load_scenario(scenario_path("stand"), ["duration=1"]))


def _logs(t, fz=None, outside=None, speed=None, illegal=None):
    n = len(t)
    sup = np.column_stack(
        [
            np.full(n, 750.0) if fz is None else fz,
            np.full(n, -0.05) if outside is None else outside,
            np.zeros(n) if speed is None else speed,
        ]
    )
    ill = np.zeros((n, 1)) if illegal is None else illegal.reshape(n, 1)
    return {"support": (t, sup), "illegal_contact": (t, ill)}


def test_each_criterion_fires_on_its_own_signal_and_not_before_its_hold(stand_station):
    """Logs made up for each criterion (a 5 ms log): standing gives None; each signal
    past its threshold for fall_time (0.2 s) gives its reason at its onset; shorter
    than fall_time, nothing."""
    t = np.arange(0.0, 2.0, 0.005)
    st = stand_station
    assert fall_reason(st, _logs(t), None) is None
    weight = 750.0
    fz = np.where((t >= 1.0) & (t < 1.3), 0.02 * weight, weight)
    assert fall_reason(st, _logs(t, fz=fz), None).startswith(
        "the contacts carried under 5 % of the weight for 0.2 s (t = 1 s)"
    )
    short = np.where((t >= 1.0) & (t < 1.15), 0.0, weight)  # 0.15 s in the air: a hop
    assert fall_reason(st, _logs(t, fz=short), None) is None
    out = np.where(t >= 1.2, 0.15, -0.05)
    assert "outside the support polygon" in fall_reason(st, _logs(t, outside=out), None)
    nan = np.where(t >= 1.2, np.nan, -0.05)  # no loaded contact: not "outside"
    assert fall_reason(st, _logs(t, outside=nan), None) is None
    fast = np.where(t >= 0.7, 2.5, 0.3)
    assert fall_reason(st, _logs(t, speed=fast), None).startswith(
        "the base body moved at 2.5 m/s (fall_speed 2) (t = 0.7 s)"
    )
    touch = (t >= 1.5).astype(float)
    assert fall_reason(st, _logs(t, illegal=touch), None).startswith("a body other than")
    # The earliest criterion is the one reported.
    both = fall_reason(st, _logs(t, speed=fast, outside=out), 1.6)
    assert both.endswith("(t = 0.7 s)")
    # A speed seen by the run's own check (which ended it) between two logged samples.
    assert fall_reason(st, _logs(t), None, (1.85, 2.4)) == (
        "the base body moved at 2.4 m/s (fall_speed 2) (t = 1.85 s)"
    )
    assert _first_held(t, t > 5.0, 0.2) is None


def test_a_robot_flung_by_a_huge_push_has_fallen():
    """1e6 N for 0.1 s: the robot leaves at 100+ m/s. The height test alone counted it
    as standing (its pelvis is not low); the speed criterion stops the run at once."""
    sc = load_scenario(scenario_path("stand"), [_push([1e6, 0.0, 0.0], 0.1), "duration=3"])
    r = simulate(build_diagram(sc), sc.duration)
    assert r.fell and r.stopped_early and r.duration_s < 1.0
    assert r.fall_reason.startswith("the base body moved at")


def test_a_sideways_push_beyond_the_ankle_limit_falls_by_the_com_criterion():
    """35 N s sideways (1.2 times the 29.8 N s the sweep survives): the CoM leaves the
    support polygon and keeps going; it is past 0.1 m for 0.2 s before anything lands."""
    sc = load_scenario(scenario_path("stand"), [_push([0.0, 700.0, 0.0]), "duration=2.2"])
    r = simulate(build_diagram(sc), sc.duration, stop_on_fall=False)
    assert r.fell
    assert "outside the support polygon" in r.fall_reason, r.fall_reason
    ts, sup = r.logs["support"]
    assert np.nanmax(sup[:, 1]) > 0.3  # far out: it did not come back


def test_a_survived_push_is_not_a_fall():
    """29.8 N s sideways (the sweep's largest survived at 90 deg): the CoM stays within
    0.1 m of the polygon and the base body under 2 m/s."""
    sc = load_scenario(scenario_path("stand"), [_push([0.0, 596.0, 0.0]), "duration=2.5"])
    r = simulate(build_diagram(sc), sc.duration)
    assert not r.fell and r.fall_reason is None
    _, sup = r.logs["support"]
    assert np.nanmax(sup[:, 1]) < 0.1 and sup[:, 2].max() < 2.0


@pytest.mark.parametrize(
    "override, needle",
    [
        (
            _push([1e308, 0.0, 0.0]),
            "The Hessian of the momentum cost along the search direction is NaN.",
        ),
        ("plant.contact_model=hydroelastic", "without hydroelastic representation"),
    ],
)
def test_a_simulation_that_fails_ends_in_one_line_with_the_summary_written(
    override, needle, tmp_path
):
    out = tmp_path / "s.json"
    p = run_cli("run", "stand", "--duration", "1", "--set", override, "--summary", str(out))
    assert p.returncode == 1, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert lines[0].startswith("toro-balance: error: the simulation failed at t = ")
    assert needle in lines[0]
    summary = json.loads(out.read_text(), parse_constant=lambda c: pytest.fail(c))
    assert summary["error"] in lines[0] and summary["duration_s"] < 1.0
