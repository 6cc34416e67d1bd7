"""`toro-balance bench` runs and writes complete JSON (times are never asserted)."""

from __future__ import annotations

import json

import pytest
from conftest import run_cli

from toro_balance import allocator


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
            "max",
            "breakdown",
            "sensors_excluded_p50",
            "estimator_update_p50",
        } <= (tick.keys())
        assert set(tick["breakdown"]) == parts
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
    # The command line ran under mimalloc where it is installed (allocator.py).
    expected = "mimalloc" if allocator.library_path() is not None else "system"
    assert b["machine"]["allocator"] == expected
    assert b["memory"]["peak_rss_MB"] > 50  # (Drake and TORO's plant alone take more)
    # The logs of stand: nine loggers, 200 samples per simulated second of a few hundred
    # numbers in all (8 bytes each), so between 0.1 and 1 MB per simulated second.
    assert 0.1 < b["memory"]["stand_logs_MB_per_simulated_s"] < 1.0
    assert set(b["scaling"]["contacts"]) == {"2", "4", "6", "8"}
    # Start-up with an empty compile cache (numba compiles core) and a filled one.
    up = b["startup"]
    assert up["first_run_s"] > up["cached_run_s"] > 0
