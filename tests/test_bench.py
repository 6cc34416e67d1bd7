"""`toro-balance bench` runs and writes complete JSON (times are never asserted)."""

from __future__ import annotations

import json

import pytest
from conftest import run_cli


@pytest.mark.slow
def test_bench_quick_writes_complete_json(tmp_path):
    out = tmp_path / "bench.json"
    p = run_cli("bench", "--quick", "--json", str(out), timeout=900)
    assert p.returncode == 0, p.stderr
    b = json.loads(out.read_text())
    assert b["compiled"].startswith("numba")
    parts = {
        "estimator",
        "plant_queries",
        "feedforward",
        "qp_assembly",
        "qp_solve",
        "torque_mapping",
        "other",
    }
    for key in ("controller_tick_us",):
        tick = b[key]
        assert {
            "p50",
            "p99",
            "p99.9",
            "max",
            "over_1ms",
            "breakdown",
            "sensors_excluded_p50",
            "estimator_update_p50",
        } <= (tick.keys())
        assert set(tick["breakdown"]) == parts
        assert tick["p50"] <= tick["p99"] <= tick["p99.9"] <= tick["max"]
        # The share of ticks over 1 ms is a count over the ticks.
        assert 0.0 <= tick["over_1ms"] <= 1.0
        assert (tick["over_1ms"] > 0) == (tick["max"] > 1000.0)
        # stand holds its references: no feed-forward; every other stage runs each tick.
        assert tick["breakdown"]["feedforward"] == 0
        assert all(v > 0 for k, v in tick["breakdown"].items() if k != "feedforward")
        assert tick["estimator_update_p50"] > 0  # the recapture event is in the tick
        iso = b[key.replace("_us", "_isolated_us")]
        assert iso["total"] == pytest.approx(iso["estimator"] + iso["balancer"])
    assert b["qp"]["instances"]["nominal"] > 0 and b["qp"]["instances"]["saturated"] > 0
    for backend in ("daqp", "osqp", "clarabel"):
        assert b["qp"]["reference"][backend].split()[0] != backend  # another method
        for key in ("nominal", "saturated"):
            q = b["qp"][backend][key]
            # Accuracy is a property, not a time: every back end solves every recorded QP,
            # within 1 N and 0.2 N m of the reference, with at most 0.5 N violation
            # (design.md section 8); each reference solved.
            assert q["failures"] == 0 and q["reference_failures"] == 0
            assert q["max_force_error_N"] < 1.0 and q["max_moment_error_Nm"] < 0.2
            assert q["max_violation"] <= 0.5
    assert set(b["real_time_factor"]) == {"stand", "tracking"}
    runs = b["real_time_factor_runs"]
    assert set(runs) == {"stand", "tracking", "stand_joint_pd"}
    for name in ("stand", "tracking"):
        assert len(runs[name]) >= 1 and b["real_time_factor"][name] in runs[name]  # (median of 1)
    base = b["baseline"]
    assert base["stand_joint_pd_real_time_factor"] in runs["stand_joint_pd"]
    assert base["stand_wall_over_baseline"] == pytest.approx(
        runs["stand_joint_pd"][0] / runs["stand"][0]
    )
    assert {"platform", "processor", "python", "cpus"} <= set(b["machine"])
    assert b["memory"]["peak_rss_MB"] > 50  # (Drake and TORO's plant alone take more)
    # The logs of stand: nine loggers, 200 samples per simulated second of a few hundred
    # numbers in all (8 bytes each), so between 0.1 and 1 MB per simulated second.
    assert 0.1 < b["memory"]["stand_logs_MB_per_simulated_s"] < 1.0
    assert set(b["scaling"]["contacts"]) == {"2", "4", "6", "8"}
    # Start-up with an empty compile cache (numba compiles core) and a filled one.
    up = b["startup"]
    assert up["first_run_s"] > up["cached_run_s"] > 0


def test_bench_scenario_runs_a_scenario_without_the_balancer():
    """``--scenario`` on the joint-PD baseline itself: no controller tick to time (it is
    not in the loop), the scenario is its own baseline."""
    p = run_cli("bench", "--scenario", "stand_joint_pd", "--quick", timeout=600)
    assert p.returncode == 0, p.stderr
    assert "no controller tick (the balancer is not in the loop)" in p.stdout
    assert "wall time / the baseline's 1.00" in p.stdout


def test_bench_scenario_takes_overrides_and_a_failed_simulation_is_one_line(tmp_path):
    """``--set`` applies to ``--scenario``; a simulation that Drake cannot run (a
    hydroelastic plant without hydroelastic geometry) ends in one line naming the
    scenario and the time, exit code 1, as ``run`` does."""
    p = run_cli(
        "bench", "--scenario", "stand", "--quick", "--set", "plant.contact_model=hydroelastic"
    )
    assert p.returncode == 1, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("toro-balance: error: bench: the simulation of stand failed at t =")
    assert "hydroelastic representation" in lines[0]
    p = run_cli("bench", "--set", "duration=1")
    assert p.returncode == 2 and "--set needs --scenario" in p.stderr
