"""TickSampler: a logged signal as the controller's tick computed it."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from toro_balance.systems.sampling import TickSampler


def test_a_logger_reads_the_sample_taken_one_tick_before_each_publish():
    """Input y(t) = (t, 2 - t), tick 1 ms, log period 5 ms: the log at 0, 5, 10, ... ms
    holds y at the initialization (t = 0) and at 4, 9, 14, ... ms: the tick before each
    publish, whose update batch has the value cached."""
    builder = DiagramBuilder()
    traj = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.array([[0.0, 1.0], [2.0, 1.0]]))
    source = builder.AddSystem(TrajectorySource(traj))
    hold = builder.AddSystem(TickSampler(2, 0.005, 0.001))
    builder.Connect(source.get_output_port(), hold.get_input_port())
    logger = LogVectorOutput(hold.get_output_port(), builder, 0.005)
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.Initialize()
    sim.AdvanceTo(0.1)
    log = logger.FindLog(sim.get_context())
    t = log.sample_times()
    assert t.size == 21
    expected = np.maximum(t - 0.001, 0.0)
    assert np.abs(log.data()[0] - expected).max() < 1e-12
    assert np.abs(log.data()[1] - (2.0 - expected)).max() < 1e-12


def test_tick_sampler_rejects_a_tick_longer_than_its_period():
    with pytest.raises(ValueError, match="tick"):
        TickSampler(1, 0.001, 0.005)


@pytest.mark.parametrize(("log_period", "sampled"), [(0.005, True), (0.0025, False)])
def test_the_scenario_logs_the_estimate_through_a_sampler_when_ticks_divide_the_period(
    log_period, sampled
):
    """The scenario builder samples the estimate and the F/T readings for their loggers
    when the plant steps with the tick and the log period is a whole number of ticks;
    otherwise the loggers evaluate them directly (still correct, one evaluation more)."""
    from toro_balance.config import load_scenario
    from toro_balance.diagram import build_diagram
    from toro_balance.resources import scenario_path

    sc = load_scenario(scenario_path("stand"), [f"analysis.log_period={log_period}"])
    st = build_diagram(sc)
    sources = {
        name: st.diagram.connection_map()[(logger, logger.get_input_port().get_index())][0]
        for name, logger in st.loggers.items()
    }
    for name in ("estimated_state", "ankle_ft"):
        assert isinstance(sources[name], TickSampler) == sampled, name
    assert not isinstance(sources["state"], TickSampler)


def test_long_runs_move_their_logs_to_disk_and_get_them_back_whole(monkeypatch):
    """analysis.simulate moves the loggers' samples to disk every LOG_FLUSH_PERIOD of
    simulated time (memory bounded by one period of samples) and returns them
    memory-mapped: the same samples as one run that keeps them all in Drake's sinks."""
    from toro_balance import analysis
    from toro_balance.config import load_scenario
    from toro_balance.diagram import build_diagram
    from toro_balance.resources import scenario_path

    def logs_of(period: float):
        monkeypatch.setattr(analysis, "LOG_FLUSH_PERIOD", period)
        held = []
        flush = analysis._LogSpool.flush

        def counting(self):
            held.append(
                max(lg.FindLog(self._context).num_samples() for lg in self._loggers.values())
            )
            flush(self)

        monkeypatch.setattr(analysis._LogSpool, "flush", counting)
        scenario = load_scenario(scenario_path("stand"), ["duration=1.2"])
        result = analysis.simulate(build_diagram(scenario), 1.2)
        monkeypatch.setattr(analysis._LogSpool, "flush", flush)
        return result.logs, held

    whole, _ = logs_of(100.0)
    spooled, held = logs_of(0.3)
    # At most 0.3 s of 5 ms samples (+ the one at the start) sat in a sink at a flush.
    assert len(held) >= 4 and max(held) <= 0.3 / 0.005 + 2, held
    assert set(whole) == set(spooled)
    from toro_balance.signals import DIAG

    wall = [DIAG.index("tick_time_s"), DIAG.index("qp_solve_time_s")]  # (wall-clock times)
    for name, (t, x) in whole.items():
        t2, x2 = spooled[name]
        np.testing.assert_array_equal(t, t2)
        keep = np.setdiff1d(np.arange(x.shape[1]), wall if name == "diagnostics" else [])
        np.testing.assert_array_equal(x[:, keep], x2[:, keep])
        assert isinstance(x2, np.memmap)


def _resident_kB() -> int:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS"))


def test_the_summary_reads_the_mapped_logs_in_chunks_and_gives_their_pages_back(
    monkeypatch, tmp_path
):
    """summarize reads the logs READ_CHUNK samples at a time and hands each chunk's pages
    back (analysis.release): the same summary with any chunk size, and a mapped array
    that was read whole no longer counts in the resident memory, with its values (and a
    changed sample) intact."""
    from toro_balance import analysis
    from toro_balance.config import load_scenario
    from toro_balance.diagram import build_diagram
    from toro_balance.resources import scenario_path

    scenario = load_scenario(scenario_path("stand"), ["duration=0.6"])
    result = analysis.simulate(build_diagram(scenario), 0.6)
    whole = analysis.summarize(result)
    monkeypatch.setattr(analysis, "READ_CHUNK", 7)
    chunked = analysis.summarize(result)
    for key in ("real_time_factor",):
        whole.pop(key), chunked.pop(key)
    assert chunked == whole

    path = tmp_path / "big.bin"
    np.arange(5_000_000, dtype=np.float64).tofile(path)  # 40 MB
    m = np.memmap(path, dtype=np.float64, mode="c", shape=(5_000_000,))
    before = _resident_kB()
    total = float(m.sum())
    m[3] = -1.0
    read = _resident_kB()
    analysis.release(m)
    after = _resident_kB()
    assert read - before > 30_000  # the 40 MB are resident once read ...
    assert read - after > 30_000  # ... and given back
    assert m[3] == -1.0 and float(m.sum()) == total - 4.0


def test_a_run_that_fails_leaves_no_log_files(monkeypatch, tmp_path):
    """A run interrupted during analysis.simulate removes the spooled log files and
    propagates; a simulator failure ends the run with ``error`` set (its logs read back,
    their files unlinked): no files are left behind either way."""
    import tempfile

    from toro_balance import analysis
    from toro_balance.config import load_scenario
    from toro_balance.diagram import build_diagram
    from toro_balance.resources import scenario_path

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    station = build_diagram(load_scenario(scenario_path("stand"), ["duration=0.2"]))
    original = analysis.Simulator.AdvanceTo

    def interrupted(self, t):
        raise KeyboardInterrupt

    monkeypatch.setattr(analysis.Simulator, "AdvanceTo", interrupted)
    with pytest.raises(KeyboardInterrupt):
        analysis.simulate(station, 0.2)
    assert not list(tmp_path.glob("toro_balance_logs_*"))

    def failing(self, t):
        if t > 0.15:
            raise RuntimeError("the solver failed. More text.\nAnd a second line")
        return original(self, t)

    monkeypatch.setattr(analysis.Simulator, "AdvanceTo", failing)
    result = analysis.simulate(station, 0.2)
    assert result.error == "the simulation failed at t = 0.1 s: the solver failed."
    assert result.duration_s == pytest.approx(0.1) and not result.fell
    assert len(result.logs["state"][0]) > 0  # what was reached
    assert not list(tmp_path.glob("toro_balance_logs_*"))
