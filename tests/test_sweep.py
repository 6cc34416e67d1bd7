"""`toro-balance sweep pushes`: a tiny sweep (two directions, two bisection steps)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import run_cli

from toro_balance.core.contact import convex_hull_2d
from toro_balance.sweep import capture_point_bound, ray_exit_distance


def test_capture_point_bound_is_physical():
    # Lateral: the outer sole edge is ~0.16 m from the CoM, omega0 = sqrt(9.81 / 0.96):
    # 76.4 kg * 3.2 1/s * ~0.15 m ~ 36 N s; forward (toes 0.1 m ahead) less, backward least.
    side = capture_point_bound("stand", 90.0)
    assert 25.0 < side < 45.0
    assert capture_point_bound("stand", 0.0) < side
    assert capture_point_bound("stand", 180.0) < capture_point_bound("stand", 0.0)
    assert capture_point_bound("stand", 270.0) == pytest.approx(side, rel=0.1)


def test_capture_point_leaves_the_polygon_where_the_ray_does():
    square = convex_hull_2d(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]))
    c = np.array([0.5, 0.5])
    assert ray_exit_distance(c, np.array([1.0, 0.0]), square) == pytest.approx(0.5)
    diag = np.array([1.0, 1.0]) / np.sqrt(2.0)
    assert ray_exit_distance(c, diag, square) == pytest.approx(0.5 * np.sqrt(2.0))
    # Off centre the ray leaves through an edge, short of the extreme corner's projection.
    c = np.array([0.8, 0.5])
    assert ray_exit_distance(c, diag, square) == pytest.approx(0.2 * np.sqrt(2.0))
    assert ray_exit_distance(c, diag, square) < float(diag @ np.array([1.0, 1.0]) - diag @ c)
    assert ray_exit_distance(np.array([2.0, 0.5]), diag, square) == 0.0  # outside


@pytest.mark.slow
def test_tiny_sweep_on_a_local_dask_cluster(tmp_path):
    out = tmp_path / "sweep.json"
    png = tmp_path / "polar.png"
    p = run_cli(
        "sweep",
        "pushes",
        "--directions",
        "2",
        "--steps",
        "2",
        "--verify",
        "1",
        "--json",
        str(out),
        "--plot",
        str(png),
        timeout=900,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    r = json.loads(out.read_text())
    assert [d["angle_deg"] for d in r["directions"]] == [0.0, 180.0]
    for d in r["directions"]:
        assert {"max_impulse_Ns", "bound_Ns", "ratio"} <= d.keys()
        # Two bisection steps from [0, 1.5 bound] land on 0, 0.375, 0.75 or 1.125 bound.
        assert any(abs(d["ratio"] - x) < 1e-9 for x in (0.0, 0.375, 0.75, 1.125))
    assert r["ratio_min"] == min(d["ratio"] for d in r["directions"])
    # --verify 1: half of each largest survived push was run too (0.375 bound: far below
    # the 0.8 reached, so it stays up; a direction with nothing survived has no check).
    assert r["verify_points"] == 1
    for d in r["directions"]:
        assert d["monotonic"] is True and d["lowest_fall_Ns"] is None
    assert r["monotonic"] is True
    assert png.stat().st_size > 5000


def test_sweep_bad_input_exits_2():
    p = run_cli("sweep", "pushes", "--steps", "0")
    assert p.returncode == 2 and "must be >= 1" in p.stderr
    p = run_cli("sweep", "pushes", "--verify", "-1")
    assert p.returncode == 2 and "--verify must be >= 0" in p.stderr


@pytest.mark.slow
@pytest.mark.parametrize("angle", [90.0, 135.0])
def test_a_push_of_0p8_of_the_bound_is_survived(angle):
    """Issue target: at least 0.8 of the ankle-strategy capture-point bound in every
    direction. Sideways and the back diagonal were the weakest (0.66-0.70 before the
    free end effectors and the estimator's lost/load weights); one 50 ms push each at
    0.8 of the bound, as the sweep runs it, must leave the robot standing."""
    from toro_balance.sweep import survives

    bound = capture_point_bound("stand", angle)
    assert survives("stand", angle, 0.8 * bound, 0.05, 2.5, [], "pelvis")
