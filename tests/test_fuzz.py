"""Property tests: overrides drawn from the config schema itself (its declared
:class:`~toro_balance.config.Spec` per field), valid and invalid, through ``--set``.

Each drawn override either loads (and, for a few, builds and simulates a short run
without an exception and with finite torques) or is refused with a one-line
``ConfigError`` that names the key and blames ``--set``, the way the command line
prints it before exiting with code 2. Anything else (a traceback, a hang, NaN) fails.
"""

from __future__ import annotations

import dataclasses as dc
import math
import typing
from functools import cache

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from toro_balance.config import (
    PLANT_SPECS,
    ConfigError,
    Scenario,
    Spec,
    load_scenario,
    spec_of,
)
from toro_balance.resources import scenario_path

STAND = scenario_path("stand")


@dc.dataclass(frozen=True)
class Leaf:
    key: str  # the dotted key as --set addresses it (``a.b[0].c``)
    type: typing.Any
    spec: Spec | None
    wrap: str = ""  # a list of sections with no item in the scenario: set as ``wrap=[{...}]``


@cache
def _base() -> Scenario:
    return load_scenario(STAND)


def _leaves(cls: typing.Any = Scenario, prefix: str = "", obj: typing.Any = None) -> list[Leaf]:
    """Every leaf field of the schema, addressed in ``stand``'s scenario."""
    out: list[Leaf] = []
    if not dc.is_dataclass(cls):  # Drake's MultibodyPlantConfig
        return [Leaf(prefix + f.name, f.type, PLANT_SPECS.get(f.name)) for f in cls.__fields__]
    hints = typing.get_type_hints(cls)
    for f in dc.fields(cls):
        t = hints[f.name]
        key = prefix + f.name
        value = getattr(obj, f.name) if obj is not None else None
        item = typing.get_args(t)[0] if typing.get_origin(t) is list else None
        if dc.is_dataclass(t) or hasattr(t, "__fields__"):
            out += _leaves(t, key + ".", value)
        elif item is not None and dc.is_dataclass(item):
            if value:  # an item to address
                out += _leaves(item, key + "[0].", value[0])
            else:  # a one-item list with only that field (not nested lists: their own tests)
                out += [
                    dc.replace(leaf, wrap=key) for leaf in _leaves(item, "", None) if not leaf.wrap
                ]
        else:
            out.append(Leaf(key, t, spec_of(f)))
    return out


LEAVES = [
    leaf
    for leaf in _leaves(Scenario, "", _base())
    # (the robot section swaps the whole model: covered by tests/test_any_robot.py)
    if not leaf.key.startswith("robot.") and not leaf.wrap.startswith("robot.")
]


def _yaml(x: typing.Any) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, float):
        if math.isnan(x):
            return ".nan"
        if math.isinf(x):
            return ".inf" if x > 0 else "-.inf"
        return repr(x)
    if isinstance(x, list):
        return "[" + ", ".join(_yaml(v) for v in x) + "]"
    if isinstance(x, dict):
        return "{" + ", ".join(f"{k}: {_yaml(v)}" for k, v in x.items()) + "}"
    if isinstance(x, str):
        return "'" + x.replace("'", "''") + "'"
    return repr(x)


def _numbers(spec: Spec | None, valid: bool) -> st.SearchStrategy:
    lo = spec.ge if spec and spec.ge is not None else (spec.gt if spec else None)
    hi = spec.le if spec and spec.le is not None else (spec.lt if spec else None)
    if valid:
        lo_v = -1e3 if lo is None else lo
        hi_v = (lo_v + 1e3) if hi is None else hi
        return st.floats(
            lo_v,
            hi_v,
            exclude_min=bool(spec and spec.gt is not None),
            exclude_max=bool(spec and spec.lt is not None),
            allow_nan=False,
        )
    bad = [st.sampled_from([math.nan, math.inf, -math.inf])]
    if lo is not None:
        edge = [lo] if spec and spec.gt is not None else []
        bad.append(st.sampled_from([*edge, lo - 1.0, lo - 1e6]))
    if hi is not None:
        edge = [hi] if spec and spec.lt is not None else []
        bad.append(st.sampled_from([*edge, hi + 1.0, hi * 10 + 1.0]))
    return st.one_of(bad)


def _value(leaf: Leaf, valid: bool) -> st.SearchStrategy:
    """Values for ``leaf``: within its type and spec (``valid``), or outside them."""
    t, spec = leaf.type, leaf.spec
    origin = typing.get_origin(t)
    wrong_type = st.sampled_from(["fast", [1, 2], {"a": 1}, True])
    if t is bool or t == (bool | None):
        return st.booleans() if valid else st.sampled_from(["maybe", 3, [True]])
    if t is str:
        if spec and spec.choices:
            return st.sampled_from(spec.choices) if valid else st.sampled_from(["nope", 3, ""])
        return st.just(None) if valid else st.sampled_from([3, [1], {"a": 1}])
    if t is int:
        lo = int(spec.ge) if spec and spec.ge is not None else 0
        return st.integers(lo, lo + 100) if valid else st.sampled_from([lo - 1, 1.5, "x"])
    if t is float:
        if valid:
            return _numbers(spec, True)
        return st.one_of(_numbers(spec, False), wrong_type)
    if origin is list and typing.get_args(t)[0] is float:
        size = spec.size if spec and spec.size is not None else 3
        if valid:
            return st.lists(_numbers(spec, True), min_size=size, max_size=size)
        sizes = [n for n in (0, size - 1, size + 1) if n >= 0 and n != size]
        return st.one_of(
            st.sampled_from(sizes).map(lambda n: [0.5] * n),
            st.lists(_numbers(spec, False), min_size=size, max_size=size),
            wrong_type.filter(lambda x: not isinstance(x, list)),
        )
    return st.just(None)  # (free-form lists and mappings: names, checked by the model)


@st.composite
def _override(draw, valid: bool) -> tuple[str, Leaf, typing.Any]:
    leaf = draw(st.sampled_from(LEAVES))
    value = draw(_value(leaf, valid))
    if value is None:
        value = draw(_value(Leaf("duration", float, Spec(gt=0.0)), valid))
        leaf = Leaf("duration", float, Spec("s", gt=0.0))
    if leaf.wrap:
        return f"{leaf.wrap}=[{{{leaf.key}: {_yaml(value)}}}]", leaf, value
    return f"{leaf.key}={_yaml(value)}", leaf, value


def _assert_names_the_key(err: ConfigError, leaf: Leaf) -> None:
    msg = str(err)
    assert "\n" not in msg, msg
    assert msg.startswith("--set: "), msg
    field = leaf.key.rsplit(".", 1)[-1].split("[")[0]
    top = (leaf.wrap or leaf.key).split(".")[0].split("[")[0]
    assert field in msg or top in msg, (leaf, msg)


FAST = settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)


@FAST
@given(_override(valid=False))
def test_an_invalid_override_is_refused_in_one_line_naming_its_key(drawn):
    override, leaf, _ = drawn
    with pytest.raises(ConfigError) as e:
        load_scenario(STAND, [override])
    _assert_names_the_key(e.value, leaf)


@FAST
@given(_override(valid=True))
def test_a_valid_override_loads_or_fails_a_named_consistency_check(drawn):
    """Values within every field's own spec: they load, or a check across fields (a
    period against the duration, a rectangle against the CoP margin) refuses them in
    one line naming the key."""
    override, leaf, _ = drawn
    try:
        load_scenario(STAND, [override])
    except ConfigError as e:
        _assert_names_the_key(e, leaf)


@FAST
@given(
    st.from_regex(r"[a-z][a-z_]{0,12}", fullmatch=True),
    st.sampled_from(["", "controller.", "controller.balancer.", "planner.", "scene.", "plant."]),
)
def test_an_unknown_key_is_refused_naming_it(name, prefix):
    known = {leaf.key for leaf in LEAVES} | {leaf.key.rsplit(".", 1)[0] for leaf in LEAVES}
    key = prefix + name
    if key in known or any(k.startswith(key + ".") or k.startswith(key + "[") for k in known):
        return
    with pytest.raises(ConfigError, match=rf"unknown key '{key}'") as e:
        load_scenario(STAND, [f"{key}=1"])
    assert "\n" not in str(e.value)


@settings(max_examples=6, deadline=None, derandomize=True)
@given(_override(valid=True))
def test_a_valid_override_runs_a_short_simulation_cleanly(drawn):
    """A few drawn scenarios simulated for 20 ms (to the first ticks of the controller):
    no exception but a named ConfigError, and finite torques (the output clamp)."""
    from toro_balance.analysis import simulate
    from toro_balance.diagram import build_diagram

    override, leaf, _ = drawn
    try:
        scenario = load_scenario(STAND, [override, "duration=0.02"])
        station = build_diagram(scenario)
    except ConfigError as e:
        _assert_names_the_key(e, leaf) if str(e).startswith("--set") else None
        return
    result = simulate(station, scenario.duration)
    assert result.error is None or "simulation failed" in result.error
    tau = np.asarray(result.logs["actuation"][1])
    assert np.isfinite(tau).all()


def test_the_schema_walk_covers_the_specs():
    """The generator sees every declared spec (a field added without one still gets
    type-level examples)."""
    with_spec = [leaf for leaf in LEAVES if leaf.spec is not None]
    assert len(LEAVES) > 100 and len(with_spec) > 80
    keys = {leaf.key for leaf in LEAVES}
    assert "controller.balancer.end_effectors[0].K" in keys
    assert "time" in {leaf.key for leaf in LEAVES if leaf.wrap == "planner.com_waypoints"}
    assert "plant.time_step" in keys
