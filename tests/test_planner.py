"""BalancePlanner: references, desired wrenches, task assignment and contact weights."""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform

from toro_balance.config import (
    AssignmentChange,
    EeSchedule,
    PlannerConfig,
    Waypoint,
)
from toro_balance.signals import ReferenceLayout
from toro_balance.systems.planner import BalancePlanner, InitialPose

MASS = 76.4
P_WC = np.array([0.01, 0.0, 0.9])
FEET = [RigidTransform([0.0, -0.1, 0.0]), RigidTransform([0.0, 0.1, 0.0])]
HANDS = [RigidTransform([0.3, -0.3, 1.0]), RigidTransform([0.3, 0.3, 1.0])]
BALANCE = [[1.0] * 6, [1.0] * 6, [0.0] * 6, [0.0] * 6]  # feet balance, hands interact
NAMES = ["r_foot", "l_foot", "r_hand", "l_hand"]


class _Counting(BalancePlanner):
    """Counts the reference and task-assignment outputs' computations."""

    calls = 0
    task_calls = 0

    def _calc_reference(self, context, output):
        self.calls += 1
        super()._calc_reference(context, output)

    def _calc_tasks(self, context, output):
        self.task_calls += 1
        super()._calc_tasks(context, output)


def _planner(config: PlannerConfig, **kw) -> _Counting:
    initial = InitialPose(P_WC, np.array([1.0, 0.0, 0.0, 0.0]), FEET + HANDS, MASS)
    return _Counting(config, initial, BALANCE, NAMES, **kw)


def _at(planner, context, t: float) -> dict[str, np.ndarray]:
    context.SetTime(t)
    return {
        "ref": planner.GetOutputPort("reference").Eval(context).copy(),
        "tasks": planner.GetOutputPort("task_assignment").Eval(context).reshape(4, 6),
        "alpha": planner.GetOutputPort("contact_weights").Eval(context).copy(),
    }


def test_standing_splits_the_weight_over_the_balancing_feet():
    """F_bal^d = m g0 split evenly over the end effectors that balance fully; the hands
    (interaction) get none; alpha is equal over the feet (Table 2)."""
    planner = _planner(PlannerConfig())
    out = _at(planner, planner.CreateDefaultContext(), 0.0)
    r = ReferenceLayout(4).unpack(out["ref"])
    np.testing.assert_allclose(r["com_p"], P_WC)
    np.testing.assert_allclose(r["F_d"][:2], [[0, 0, MASS * 9.81 / 2, 0, 0, 0]] * 2)
    np.testing.assert_allclose(r["F_d"][2:], 0.0)
    np.testing.assert_allclose(r["ee_p"][2], HANDS[0].translation())
    np.testing.assert_allclose(out["alpha"], [0.5, 0.5, 0.0, 0.0])
    np.testing.assert_allclose(out["tasks"], BALANCE)


def test_a_plan_without_events_is_computed_once():
    """No scheduled event: every output is constant, so it depends on nothing and Drake
    computes it once per context, whatever the time."""
    planner = _planner(PlannerConfig())
    ctx = planner.CreateDefaultContext()
    first = _at(planner, ctx, 0.0)
    later = _at(planner, ctx, 7.5)
    assert planner.calls == 1
    np.testing.assert_array_equal(first["ref"], later["ref"])


def test_a_waypoint_plan_follows_time_and_holds_after_its_last_waypoint():
    """A CoM waypoint at 1 s, 5 cm along y, minimum-jerk from the initial CoM: half way
    at 0.5 s (the minimum-jerk profile is symmetric), there at 1 s with zero velocity,
    and held after. The outputs depend on time here: recomputed at each new time."""
    cfg = PlannerConfig(com_waypoints=[Waypoint(1.0, [0.0, 0.05, 0.0])])
    planner = _planner(cfg)
    ctx = planner.CreateDefaultContext()
    lay = ReferenceLayout(4)
    mid = lay.unpack(_at(planner, ctx, 0.5)["ref"])
    end = lay.unpack(_at(planner, ctx, 1.0)["ref"])
    after = lay.unpack(_at(planner, ctx, 3.0)["ref"])
    np.testing.assert_allclose(mid["com_p"], P_WC + [0.0, 0.025, 0.0], atol=1e-12)
    assert mid["com_v"][1] > 0.0
    np.testing.assert_allclose(end["com_p"], P_WC + [0.0, 0.05, 0.0], atol=1e-12)
    np.testing.assert_allclose(end["com_v"], 0.0, atol=1e-12)
    np.testing.assert_allclose(after["com_p"], end["com_p"])
    assert planner.calls == 3
    assert planner.task_calls == 1  # no assignment change is scheduled: computed once


def test_an_assignment_change_blends_the_weights_and_the_wrench_split():
    """The right hand goes from interaction to balancing from 1 s over 0.5 s: half way
    at 1.25 s (minimum-jerk); afterwards m g0 is split over three end effectors and
    alpha is 1/3 each."""
    change = AssignmentChange(time=1.0, balance=[1.0] * 6, duration=0.5)
    cfg = PlannerConfig(end_effectors=[EeSchedule(name="r_hand", assignment=[change])])
    planner = _planner(cfg)
    ctx = planner.CreateDefaultContext()
    lay = ReferenceLayout(4)
    np.testing.assert_allclose(_at(planner, ctx, 1.25)["tasks"][2], 0.5, atol=1e-12)
    done = _at(planner, ctx, 2.0)
    np.testing.assert_allclose(done["tasks"][2], 1.0)
    np.testing.assert_allclose(done["alpha"], [1 / 3, 1 / 3, 1 / 3, 0.0])
    F_d = lay.unpack(done["ref"])["F_d"]
    np.testing.assert_allclose(F_d[:3, 2], MASS * 9.81 / 3)
    np.testing.assert_allclose(F_d[3], 0.0)
    assert planner.task_calls == 2  # it follows the time now


def test_the_com_offset_input_moves_the_desired_com():
    """The optional com_offset input (Meshcat sliders) adds to the desired CoM; with it,
    the outputs follow the input, so a standing plan is not frozen."""
    planner = _planner(PlannerConfig(), com_offset_input=True)
    ctx = planner.CreateDefaultContext()
    port = planner.GetInputPort("com_offset")
    port.FixValue(ctx, [0.0, 0.0, 0.0])
    before = ReferenceLayout(4).unpack(_at(planner, ctx, 0.0)["ref"])["com_p"].copy()
    port.FixValue(ctx, [0.02, -0.01, 0.0])
    after = ReferenceLayout(4).unpack(_at(planner, ctx, 0.0)["ref"])["com_p"]
    np.testing.assert_allclose(after - before, [0.02, -0.01, 0.0], atol=1e-15)
