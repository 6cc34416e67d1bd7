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
