"""The controller's tick keeps no numpy memory from one tick to the next (tracemalloc,
numpy's own allocation domain): its workspaces are allocated once, when the systems are
built, and what a tick leaves behind is overwritten by the next one."""

from __future__ import annotations

import tracemalloc

import numpy as np
from conftest import ROOT
from pydrake.systems.analysis import Simulator

from toro_balance.config import load_scenario
from toro_balance.diagram import build_diagram
from toro_balance.resources import scenario_path

NUMPY = tracemalloc.DomainFilter(True, np.lib.tracemalloc_domain)


def _live_numpy(snapshot: tracemalloc.Snapshot) -> dict[str, tuple[int, int]]:
    """(count, bytes) of the live numpy allocations per line of the project's files."""
    out = {}
    for stat in snapshot.filter_traces([NUMPY]).statistics("lineno"):
        name = stat.traceback[0].filename
        if name.startswith(str(ROOT)):
            out[f"{name}:{stat.traceback[0].lineno}"] = (stat.count, stat.size)
    return out


def _grown(monkeypatch=None) -> tuple[dict, dict]:
    station = build_diagram(load_scenario(scenario_path("stand"), ["duration=2"]))
    sim = Simulator(station.diagram)
    sim.Initialize()
    sim.AdvanceTo(0.2)  # (past the start: every cache and workspace in use)
    tracemalloc.start(1)
    try:
        sim.AdvanceTo(1.2)  # (every memo replaced at least once while traced)
        first = _live_numpy(tracemalloc.take_snapshot())
        sim.AdvanceTo(2.0)
        second = _live_numpy(tracemalloc.take_snapshot())
    finally:
        tracemalloc.stop()
    grown = {
        line: (first.get(line, (0, 0)), now)
        for line, now in second.items()
        if now[0] > first.get(line, (0, 0))[0]
    }
    return grown, second


def test_steady_ticks_keep_no_numpy_memory():
    """Standing with the estimator and sensors in the loop: after 1000 traced ticks and
    after 800 more, the numpy arrays allocated by the project's code and still alive are
    the same in number (the last kinematics pass, the outputs' last values, the
    simulated sensors' current block of noise samples), none more per tick."""
    grown, second = _grown()
    assert not grown, f"numpy allocations that accumulate over ticks: {grown}"
    # What stays alive besides the sensors' noise blocks is a handful of arrays (the last
    # pass, cached values): a few KB.
    kept = sum(size for line, (_, size) in second.items() if "sensors.py" not in line)
    assert kept < 64 * 1024, second


def test_a_tick_that_keeps_an_array_is_caught(monkeypatch):
    """The check above, on a step that keeps one array per tick: found, on its line."""
    from toro_balance import balancing

    kept = []
    step = balancing.BalancerAlgorithm.step

    def keeping(self, *args, **kwargs):
        kept.append(np.zeros(4))
        return step(self, *args, **kwargs)

    monkeypatch.setattr(balancing.BalancerAlgorithm, "step", keeping)
    grown, _ = _grown()
    assert len(kept) >= 1800
    assert [line for line in grown if "test_tick_allocations.py" in line], grown
