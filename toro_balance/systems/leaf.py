"""Leaf: the LeafSystem base class of this package's systems."""

from __future__ import annotations

from pydrake.systems.framework import EventStatus, LeafSystem

# An event handler's usual result, made once (Drake copies it): one binding call less
# per handler and tick than EventStatus.Succeeded().
SUCCEEDED = EventStatus.Succeeded()


class Leaf(LeafSystem):
    """A pydrake ``LeafSystem`` that does not pay a witness-function lookup per step.

    After every unrestricted update (a discrete MultibodyPlant's step: each 1 ms here)
    Drake's Simulator asks every system for its witness functions. For a Python
    LeafSystem the binding first looks for a Python override of
    ``DoGetWitnessFunctions``. When it finds none it does not remember that, so the
    failed attribute lookup is repeated for every Python system at every step.

    Here the name is bound to a C++ function, so the binding records once that the
    method is not overridden. After that it calls Drake's own
    ``LeafSystem::DoGetWitnessFunctions`` directly, which returns the same witness
    functions. A subclass can still override ``DoGetWitnessFunctions`` in Python as
    usual (``tests/test_leaf.py`` checks both cases).
    """

    DoGetWitnessFunctions = LeafSystem.GetWitnessFunctions
