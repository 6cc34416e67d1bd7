"""Leaf: the package's LeafSystem base keeps witness functions working."""

from __future__ import annotations

from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import (
    DiagramBuilder,
    EventStatus,
    LeafSystem,
    PublishEvent,
    WitnessFunctionDirection,
)

from toro_balance.systems.leaf import Leaf


class _Clock(Leaf):
    """x' = 1 from x = 0; with ``witness``, a witness function x - 0.5 that records the
    time of its crossing."""

    def __init__(self, witness: bool) -> None:
        super().__init__()
        self.DeclareContinuousState(1)
        self.crossed: list[float] = []
        self.updates = 0
        self.DeclarePeriodicUnrestrictedUpdateEvent(0.1, 0.0, self._count)
        self._witness = (
            self.MakeWitnessFunction(
                "half",
                WitnessFunctionDirection.kPositiveThenNonPositive,
                lambda context: 0.5 - context.get_continuous_state_vector()[0],
                PublishEvent(lambda context, event: self.crossed.append(context.get_time())),
            )
            if witness
            else None
        )

    def DoCalcTimeDerivatives(self, context, derivatives):
        derivatives.get_mutable_vector().SetAtIndex(0, 1.0)

    def _count(self, context, state):
        self.updates += 1
        return EventStatus.Succeeded()


class _WithWitness(_Clock):
    def DoGetWitnessFunctions(self, context):
        return [self._witness]


def _run(system: _Clock) -> _Clock:
    builder = DiagramBuilder()
    builder.AddSystem(system)
    sim = Simulator(builder.Build())
    sim.get_mutable_context().SetAccuracy(1e-6)
    sim.Initialize()
    sim.AdvanceTo(1.0)
    return system


def test_a_python_override_of_the_witness_functions_is_still_called():
    """The unrestricted updates make the Simulator ask for the witness functions
    again after each one (10 in 1 s). The override is found each time and its witness fires once, at
    x = 0.5 (t = 0.5, within the witness time tolerance)."""
    clock = _run(_WithWitness(witness=True))
    assert clock.updates == 10  # t = 0, 0.1, ..., 0.9
    assert len(clock.crossed) == 1
    assert abs(clock.crossed[0] - 0.5) < 1e-3


def test_without_an_override_there_is_no_witness_function():
    """The base's binding is Drake's C++ method (so the binding remembers that Python
    does not override it), and Drake's default reports no witness function."""
    assert Leaf.DoGetWitnessFunctions is LeafSystem.GetWitnessFunctions
    clock = _run(_Clock(witness=True))  # made, but not reported: it never fires
    assert clock.updates == 10  # t = 0, 0.1, ..., 0.9
    assert clock.crossed == []
