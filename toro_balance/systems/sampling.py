"""TickSampler: log a signal that the controller's tick already computed."""

from __future__ import annotations

from pydrake.systems.framework import Context, DiscreteValues, EventStatus

from .leaf import SUCCEEDED, Leaf


class TickSampler(Leaf):
    """Holds its input as sampled at a controller tick, for a logger to read.

    A logger publishing at t_k reads its input before the updates at t_k: after the
    plant's step at t_{k-1} (from x_{k-1} to x_k) and after the controller's tick at
    t_{k-1}, which evaluated the estimator and the sensors on x_k. Evaluating the
    estimator again for the logger computes it a second time from the same plant state
    (the cache no longer holds: the tick updated the estimator's state). This system
    samples its input in the tick's update batch instead, where the value is cached, at
    ``offset = period - tick`` (one tick before each publish at multiples of
    ``period``), and at initialization; a logger at ``period`` then logs the estimate
    of the very plant state it logs beside it, with no extra evaluation.

    Requires the plant's step to equal ``tick`` (the plant state at the publish is the
    one the tick saw); the scenario builder uses it only then.

    .. pydrake_system::

        name: TickSampler
        input_ports:
        - u
        output_ports:
        - y
    """

    def __init__(self, size: int, period: float, tick: float) -> None:
        super().__init__()
        if not (0 < tick <= period):
            raise ValueError(f"TickSampler: need 0 < tick ({tick}) <= period ({period})")
        self._in = self.DeclareVectorInputPort("u", size)
        self._held = self.DeclareDiscreteState(size)
        self.DeclarePeriodicDiscreteUpdateEvent(period, period - tick, self._sample)
        self.DeclareInitializationDiscreteUpdateEvent(self._sample)
        self.DeclareStateOutputPort("y", self._held)

    def _sample(self, context: Context, discrete: DiscreteValues) -> EventStatus:
        discrete.get_mutable_vector(self._held).SetFromVector(self._in.Eval(context))
        return SUCCEEDED
