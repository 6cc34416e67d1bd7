"""supervision.py: the contact supervision and the safe mode without Drake, on hand-made
states (the closed-loop outcomes are in test_contact_changes.py and test_faults.py)."""

from __future__ import annotations

import copy
import math
import subprocess
import sys

import numpy as np
import pytest

from toro_balance.config import BalancerConfig, EndEffectorConfig
from toro_balance.core.wrench_qp import ContactSpec
from toro_balance.supervision import ContactSupervisor, SupervisorState

# Two feet 22.6 cm apart (TORO's stance), flat, at the origin's height.
FEET = np.array([[0.0, -0.113, 0.0], [0.0, 0.113, 0.0]])
FLAT = np.stack([np.eye(3)] * 2)
IDENTITY = np.array([[1.0, 0.0, 0.0, 0.0]] * 2)


def _supervisor(**overrides) -> tuple[ContactSupervisor, BalancerConfig]:
    cfg = BalancerConfig(
        end_effectors=[EndEffectorConfig(name="r_foot"), EndEffectorConfig(name="l_foot")],
        contact_loss_distance=0.02,
        **overrides,
    )
    specs = [
        ContactSpec(
            f_min=e.f_min,
            mu=e.mu,
            cop_x=(e.cop_x[0] + cfg.cop_margin, e.cop_x[1] - cfg.cop_margin),
            cop_y=(e.cop_y[0] + cfg.cop_margin, e.cop_y[1] - cfg.cop_margin),
            Q_bal=np.asarray(e.Q_bal, float),
            Q_int=np.asarray(e.Q_int, float),
        )
        for e in cfg.end_effectors
    ]
    # Two joints, one actuator each, limits 10 N m; velocities at x[2:4].
    sup = ContactSupervisor(
        cfg, specs, np.array([True, True]), np.array([2, 3]), np.array([10.0, 10.0]), lambda t: t
    )
    return sup, cfg


def _reference(sup: ContactSupervisor) -> dict:
    from toro_balance.signals import ReferenceLayout

    layout = ReferenceLayout(2)
    ref = layout.zeros()
    r = layout.unpack(ref)
    r["ee_p"][:] = FEET
    r["ee_q"][:] = IDENTITY
    r["com_p"][:] = (0.01, 0.0, 0.9)
    return r


def test_the_first_step_takes_the_assignment_then_it_blends_at_its_rate():
    """Clipped to [0, 1] at once on the first step; afterwards at most dt /
    assignment_blend_time per step; a lost contact moves to interaction at dt /
    contact_loss_blend_time."""
    sup, cfg = _supervisor()
    s = SupervisorState(2, 2, 2)
    w_raw = np.concatenate((np.full(6, 2.0), np.full(6, -1.0)))
    np.testing.assert_array_equal(sup.blend_assignment(s, w_raw, False), [[1.0] * 6, [0.0] * 6])
    s.initialized = True
    s.weights[:] = 1.0
    w = sup.blend_assignment(s, np.zeros(12), False)
    rate = cfg.control_period / cfg.assignment_blend_time
    np.testing.assert_allclose(w, 1.0 - rate)
    held = sup.blend_assignment(s, s.weights.copy(), True)
    np.testing.assert_array_equal(held, 1.0)
    s.lost_flags[1] = 1.0  # held input, but a contact is lost: it blends out anyway
    w = sup.blend_assignment(s, s.weights.copy(), True)
    np.testing.assert_array_equal(w[0], 1.0)
    np.testing.assert_allclose(w[1], 1.0 - cfg.control_period / cfg.contact_loss_blend_time)


def test_a_contact_that_leaves_its_reference_is_lost_but_never_the_last_support():
    sup, cfg = _supervisor()
    w = np.ones((2, 6))
    none = np.zeros(2, dtype=bool)
    assert sup.detect_lost(FEET, FLAT, FEET.ravel(), w, none) is None  # in place
    lifted = FEET.copy()
    lifted[1, 2] += cfg.contact_loss_distance + 1e-3
    np.testing.assert_array_equal(sup.detect_lost(lifted, FLAT, FEET.ravel(), w, none), [0, 1])
    # Within the distance: kept.
    lifted[1, 2] = cfg.contact_loss_distance - 1e-3
    assert sup.detect_lost(lifted, FLAT, FEET.ravel(), w, none) is None
    # The right foot already lost, the left one (the last support) drifts: kept.
    lifted[1, 2] = 0.1
    out = sup.detect_lost(lifted, FLAT, FEET.ravel(), w, np.array([True, False]))
    assert out is None or not out.any()


def test_the_com_holds_where_the_remaining_foot_can_carry_it():
    """The CoM hold after a loss: the planner's CoM reference if it lies in the remaining
    foot's CoP rectangle ((32): Table 1's sole, y in [-0.045, 0.045] m, less the 1 cm
    ``cop_margin``), where the CoP can sit under it; else the measured CoM moved into
    that rectangle shrunk by ``contact_loss_polygon_margin`` (3 cm)."""
    sup, cfg = _supervisor()
    w, lost = np.ones((2, 6)), np.array([False, True])
    com = np.array([0.025, -0.0888, 0.95])
    np.testing.assert_array_equal(
        sup.hold_point(com, FEET, FLAT, w, lost, np.array([0.02, -0.0917])), [0.02, -0.0917]
    )
    # Between the feet (the right foot cannot carry it): the CoM, 3 cm inside that edge.
    inner = -0.113 + (cfg.end_effectors[0].cop_y[1] - cfg.cop_margin)
    np.testing.assert_allclose(
        sup.hold_point(com, FEET, FLAT, w, lost, np.zeros(2)),
        [0.025, inner - cfg.contact_loss_polygon_margin],
        atol=1e-12,
    )
    # Already that far in: the CoM where it is.
    com = np.array([0.05, -0.11, 0.95])
    np.testing.assert_allclose(sup.hold_point(com, FEET, FLAT, w, lost, np.zeros(2)), com[0:2])


def test_a_lost_contact_back_on_its_surface_is_pressed_then_reacquired_on_a_held_load():
    """Back within contact_loss_distance and flat: pressing starts; its reference moves
    into the surface at contact_reacquire_speed (at most contact_reacquire_depth); with
    the load above contact_reacquire_force for contact_reacquire_hold_time it is
    re-acquired, and its reference returns to where it landed over the blend."""
    sup, cfg = _supervisor()
    s = SupervisorState(2, 2, 2)
    s.lost_flags[1] = 1.0
    s.hold = True
    r = _reference(sup)
    w = np.ones((2, 6))
    landed = FEET.copy()
    landed[1, 2] = 0.004  # 4 mm above its surface
    loads = np.array([700.0, 5.0])  # below the force: pressing, not re-acquired
    p_anchor = r["ee_p"].copy()
    lost = sup.reacquire_check(s, 1.0, loads, landed, FLAT, r, p_anchor, w, s.lost)
    assert lost[1] and s.press_start[1] == 1.0 and math.isnan(s.load_since[1])
    # The press: 0.1 s later the reference is speed * 0.1 s into the surface.
    r = _reference(sup)
    p_anchor, blending = sup.reacquire_reference(s, 1.1, r, w, np.ones(12))
    assert blending is None
    depth = min(cfg.contact_reacquire_speed * 0.1, cfg.contact_reacquire_depth)
    np.testing.assert_allclose(r["ee_p"][1], FEET[1] - [0, 0, depth], atol=1e-12)
    np.testing.assert_allclose(r["com_p"][0:2], s.hold_xy)  # the CoM reference holds
    # A load above the force, held for the hold time: re-acquired.
    loads[1] = cfg.contact_reacquire_force + 10.0
    t = 1.2
    lost = sup.reacquire_check(s, t, loads, landed, FLAT, r, p_anchor, w, s.lost)
    assert lost[1] and s.load_since[1] == t
    t2 = t + cfg.contact_reacquire_hold_time
    lost = sup.reacquire_check(s, t2, loads, landed, FLAT, r, p_anchor, w, s.lost)
    assert not lost[1]
    assert s.reacquired_at[1] == t2 and math.isnan(s.press_start[1])
    np.testing.assert_allclose(s.anchor_offset[1], landed[1] - FEET[1], atol=1e-12)
    # Not measured (NaN): never re-acquired.
    s2 = SupervisorState(2, 2, 2)
    s2.lost_flags[1] = 1.0
    loads[1] = math.nan
    assert sup.reacquire_check(s2, 2.0, loads, landed, FLAT, r, p_anchor, w, s2.lost)[1]


def test_the_safe_mode_decays_the_last_torques_damps_and_clamps():
    sup, cfg = _supervisor()
    x = np.array([0.0, 0.0, 1.0, math.nan])  # a NaN velocity is not damped
    u = sup.safe_torques(x, np.array([4.0, 40.0]), cfg.safe_mode_decay)
    assert u[0] == pytest.approx(4.0 / math.e - cfg.safe_mode_damping)
    limit = 10.0 * cfg.torque_limit_scale
    assert u[1] == pytest.approx(min(40.0 / math.e, limit))
    assert np.isfinite(u).all()


def test_the_state_is_named_views_into_one_vector():
    """The memory is one float vector (the balancer's discrete-state group): the fields
    are views into it, a state built on a vector reads what another wrote, copies own
    their vector."""
    s = SupervisorState(2, 3, 4)
    assert s.data.shape == (SupervisorState.size(2, 3, 4),)
    assert s.F_last.shape == (12,) and s.u_valid.shape == (3,) and s.w_reacquired.shape == (2, 6)
    assert np.isnan(s.press_start).all() and s.t_fault == -1.0 and not s.reacquiring
    s.lost_flags[1] = 1.0
    s.hold = True
    s.fail_streak = 3
    s.anchor_offset[1] = (0.1, 0.2, 0.3)
    same = SupervisorState(2, 3, 4, s.data)
    assert list(same.lost) == [False, True] and same.hold and same.fail_streak == 3
    np.testing.assert_array_equal(same.anchor_offset[1], (0.1, 0.2, 0.3))
    assert same.reacquiring
    c = copy.deepcopy(s)
    c.lost_flags[0] = 1.0
    c.F_last[0] = 1.0
    c.hold = False
    assert not s.lost[0] and s.F_last[0] == 0.0 and s.hold
    with pytest.raises(ValueError, match="need a float vector of"):
        SupervisorState(2, 3, 4, np.zeros(5))


def test_the_supervision_does_not_import_drake():
    code = (
        "import sys, toro_balance.supervision\n"
        "print(sorted(m for m in sys.modules if m.startswith('pydrake')))\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert p.stdout.strip() == "[]"
