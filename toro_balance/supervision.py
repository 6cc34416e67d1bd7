"""The balancer's contact supervision and safe behaviour, independent of Drake: what
happens around the QP of one tick (``balancing.BalancerAlgorithm.step``).

Per tick, with the controller's memory :class:`SupervisorState`:

* assignment changes blend continuously, at most ``control_period / assignment_blend_time``
  per tick; a lost contact blends to interaction within ``contact_loss_blend_time``;
* a balancing contact whose frame leaves its reference by more than
  ``contact_loss_distance`` is declared lost (latched): its F^d is dropped, the QP keeps
  its wrench at the impedance's, and the CoM reference holds (:meth:`hold_point`);
* re-acquisition (``contact_reacquire_force`` > 0, measured loads given): a lost contact
  back on its surface is pressed into it until its load has held, then blended back
  (:meth:`reacquire_reference`, :meth:`reacquire_check`); once no contact is lost, the
  CoM reference returns from the hold point to the planner's;
* a failed QP reuses the last valid solution; after ``max_failed_solves`` failures in a
  row, or at once on a non-finite input, the safe mode outputs the last valid torques
  decaying plus joint damping (:meth:`safe_torques`).

``systems.balancer.MultiContactBalancer`` keeps the :class:`SupervisorState`'s vector in
one discrete-state group of its Context and documents the behaviour for users.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .core.contact import closest_point_in_polygon, newly_lost, support_polygon
from .core.rotation import quats_to_matrices
from .core.trajectory import min_jerk

if TYPE_CHECKING:
    from .config import BalancerConfig
    from .core.wrench_qp import ContactSpec


# The memory's layout: array fields (name, shape from (num_ee, nu, n), initial value),
# then the scalars (name, initial value).
_ARRAYS: tuple[tuple[str, object, float], ...] = (
    ("F_last", lambda k, nu, n: (6 * k,), 0.0),
    ("weights", lambda k, nu, n: (6 * k,), 0.0),
    ("u_valid", lambda k, nu, n: (nu,), 0.0),
    ("hold_xy", lambda k, nu, n: (2,), 0.0),
    ("lost_flags", lambda k, nu, n: (k,), 0.0),
    ("press_start", lambda k, nu, n: (k,), math.nan),
    ("load_since", lambda k, nu, n: (k,), math.nan),
    ("reacquired_at", lambda k, nu, n: (k,), math.nan),
    ("anchor_offset", lambda k, nu, n: (k, 3), 0.0),
    ("ref_return", lambda k, nu, n: (k, 3), 0.0),
    ("w_reacquired", lambda k, nu, n: (k, 6), 0.0),
)
_SCALARS: tuple[tuple[str, float], ...] = (
    ("initialized", 0.0),
    ("fail_streak", 0.0),
    ("t_fault", -1.0),
    ("hold", 0.0),
    ("hold_release_t", math.nan),
    ("qp_failures_total", 0.0),
    ("torque_clamped_total", 0.0),
    ("contacts_lost_total", 0.0),
    ("contacts_reacquired_total", 0.0),
)
_SCALAR_INDEX = {name: i for i, (name, _) in enumerate(_SCALARS)}


def _scalar(name: str, kind: type) -> property:
    i = _SCALAR_INDEX[name]

    def get(self: SupervisorState) -> object:
        return kind(self._scalars[i])

    def set_(self: SupervisorState, value: object) -> None:
        self._scalars[i] = float(value)  # type: ignore[arg-type]

    return property(get, set_)


class SupervisorState:
    """The balancer's memory between ticks, as named views into one float vector
    (``data``: a Drake discrete-state group, so the Context holds it and the periodic
    discrete update keeps its timing; per end effector i of Psi, nu actuators, n joints).

    Arrays (views into ``data``; assign in place, ``s.F_last[:] = ...``):
    ``F_last`` (6 Psi,) the last valid QP solution F^opt in world (warm start and
    fallback); ``weights`` (6 Psi,) the blended task assignment held, flat (compared with
    the input's bytes); ``u_valid`` (nu,) the last valid actuation; ``hold_xy`` (2,)
    the CoM hold point; ``lost_flags`` (Psi,) the latched losses (0/1; :attr:`lost` as
    booleans); re-acquisition per end effector: ``press_start``, ``load_since`` (the load
    above ``contact_reacquire_force`` since), ``reacquired_at`` (its blend back's start),
    NaN for none; ``anchor_offset`` (Psi, 3) where it landed relative to the planner's
    reference, ``ref_return`` (Psi, 3) the reference's return to it, ``w_reacquired``
    (Psi, 6) its assignment when re-acquired.

    Scalars (properties): ``initialized``, ``fail_streak`` (failed QPs in a row),
    ``t_fault`` (when the current fault began, -1: none), ``hold`` (the CoM reference
    holds), ``hold_release_t`` (when the hold's release began, NaN), and the totals
    ``qp_failures_total``, ``torque_clamped_total``, ``contacts_lost_total``,
    ``contacts_reacquired_total``.
    """

    F_last: np.ndarray
    weights: np.ndarray
    u_valid: np.ndarray
    hold_xy: np.ndarray
    lost_flags: np.ndarray
    press_start: np.ndarray
    load_since: np.ndarray
    reacquired_at: np.ndarray
    anchor_offset: np.ndarray
    ref_return: np.ndarray
    w_reacquired: np.ndarray

    initialized = _scalar("initialized", bool)
    fail_streak = _scalar("fail_streak", int)
    t_fault = _scalar("t_fault", float)
    hold = _scalar("hold", bool)
    hold_release_t = _scalar("hold_release_t", float)
    qp_failures_total = _scalar("qp_failures_total", int)
    torque_clamped_total = _scalar("torque_clamped_total", int)
    contacts_lost_total = _scalar("contacts_lost_total", int)
    contacts_reacquired_total = _scalar("contacts_reacquired_total", int)

    def __init__(self, num_ee: int, nu: int, n: int, data: np.ndarray | None = None) -> None:
        self.num_ee, self.nu, self.n = num_ee, nu, n
        size = self.size(num_ee, nu, n)
        fresh = data is None
        if data is None:
            data = np.empty(size)
        elif data.shape != (size,) or data.dtype != np.float64:
            raise ValueError(f"SupervisorState: need a float vector of {size}, got {data.shape}")
        self.data = data
        a = 0
        for name, shape_of, init in _ARRAYS:
            shape = shape_of(num_ee, nu, n)  # type: ignore[operator]
            b = a + int(np.prod(shape))
            view = data[a:b].reshape(shape)
            if fresh:
                view[...] = init
            setattr(self, name, view)
            a = b
        self._scalars = data[a:]
        if fresh:
            self._scalars[:] = [init for _, init in _SCALARS]

    @staticmethod
    def size(num_ee: int, nu: int, n: int) -> int:
        """The length of the vector holding the memory."""
        arrays = sum(int(np.prod(s(num_ee, nu, n))) for _, s, _ in _ARRAYS)  # type: ignore[operator]
        return arrays + len(_SCALARS)

    def load(self, vector: np.ndarray) -> None:
        """Take the memory from ``vector`` (a Context's copy of it)."""
        self.data[:] = vector

    def store(self, vector: np.ndarray) -> None:
        """Write the memory into ``vector``."""
        vector[:] = self.data

    @property
    def lost(self) -> np.ndarray:
        """(Psi,) the latched losses as booleans (a new array)."""
        return self.lost_flags > 0.5

    def copy(self) -> SupervisorState:
        """A state on a copy of the vector."""
        return SupervisorState(self.num_ee, self.nu, self.n, self.data.copy())

    def __deepcopy__(self, memo: dict) -> SupervisorState:
        return self.copy()

    @property
    def reacquiring(self) -> bool:
        """Whether any contact is lost, the CoM hold holds, or a re-acquisition happened
        (the reference then needs :meth:`ContactSupervisor.reacquire_reference`)."""
        return self.hold or self.contacts_reacquired_total > 0 or bool(self.lost_flags.any())


class ContactSupervisor:
    """The supervision's rules for one configuration (module docstring).

    Args:
        cfg: the balancer's configuration.
        specs: the QP's contact model per end effector (its CoP rectangles).
        support: (Psi,) the end effectors that balance fully by default (the feet).
        joint_velocity_rows: where the joints' velocities sit in the state x.
        u_limit: the actuators' limits (plant order) [N m].
        actuation: joint torques (paper order) to actuator inputs.
    """

    def __init__(
        self,
        cfg: BalancerConfig,
        specs: list[ContactSpec],
        support: np.ndarray,
        joint_velocity_rows: np.ndarray,
        u_limit: np.ndarray,
        actuation: object,
    ) -> None:
        self.cfg = cfg
        self.specs = specs
        self.support = support
        self.num_ee = len(specs)
        self._qd_rows = joint_velocity_rows
        self._u_limit = u_limit * cfg.torque_limit_scale
        self._actuation = actuation
        self._cos_tilt = math.cos(math.radians(cfg.contact_reacquire_tilt))
        self.none_lost = np.zeros(self.num_ee, dtype=bool)  # (read only: none lost)
        self.none_lost.flags.writeable = False

    # ------------------------------------------------------------------ safe mode
    def safe_torques(self, x: np.ndarray, u_valid: np.ndarray, elapsed: float) -> np.ndarray:
        """Safe mode: last valid torques decaying with ``safe_mode_decay`` plus joint
        damping ``-safe_mode_damping qdot`` (where qdot is finite), clamped to the
        limits of (33) (``torque_limit_scale`` times the actuators')."""
        qd = np.nan_to_num(x[self._qd_rows], nan=0.0, posinf=0.0, neginf=0.0)
        u = u_valid * np.exp(-elapsed / self.cfg.safe_mode_decay)
        u = u + self._actuation(-self.cfg.safe_mode_damping * qd)  # type: ignore[operator]
        return np.clip(u, -self._u_limit, self._u_limit)

    # ------------------------------------------------------------------ assignment
    def assignment_in(self, w_raw: np.ndarray) -> np.ndarray:
        """The task assignment input (Psi, 6) clipped to [0, 1]."""
        return np.minimum(np.maximum(w_raw.reshape(self.num_ee, 6), 0.0), 1.0)

    def blend_assignment(self, s: SupervisorState, w_raw: np.ndarray, held: bool) -> np.ndarray:
        """The assignment of this tick (Psi, 6): the input at the first tick; else the held
        one moved towards the input by at most dt / ``assignment_blend_time`` (a lost
        contact's towards interaction by dt / ``contact_loss_blend_time``). ``held``: the
        input equals the held assignment (bytes) and no contact is lost: kept as is."""
        n = self.num_ee
        w_held = s.weights.reshape(n, 6)
        if not s.initialized:
            return self.assignment_in(w_raw)
        lost = s.lost
        if not held or lost.any():
            w_in = self.assignment_in(w_raw)
            cfg = self.cfg
            T = cfg.assignment_blend_time
            step = np.full((n, 1), cfg.control_period / T if T > 0 else 1.0)
            w_in[lost] = 0.0
            step[lost] = cfg.control_period / cfg.contact_loss_blend_time
            return w_held + np.clip(w_in - w_held, -step, step)
        return w_held.copy()

    # ------------------------------------------------------------------ loss
    @staticmethod
    def supports_now(R_WE: np.ndarray, w_eff: np.ndarray, lost: np.ndarray) -> np.ndarray:
        """Balancing contacts, not lost, whose normal is vertical: those that can carry
        the robot's weight."""
        return (w_eff[:, 2] > 0.5) & ~lost & (R_WE[:, 2, 2] > 0.8)

    def detect_lost(
        self,
        p_WE: np.ndarray,
        R_WE: np.ndarray,
        p_ref: np.ndarray,
        w_eff: np.ndarray,
        lost: np.ndarray,
    ) -> np.ndarray | None:
        """Balancing contacts (normal DoF assigned > 0.5) whose frame ``p_WE`` (Psi, 3)
        left its reference position (``p_ref``, 3 Psi) by more than
        ``contact_loss_distance``; never the last support
        (:func:`core.contact.newly_lost`). None when no frame is that far."""
        limit = self.cfg.contact_loss_distance
        d = p_WE.ravel() - p_ref
        if d @ d <= limit * limit:  # the common case: every contact in place (the sum
            return None  # of the squared drifts bounds each one)
        d = d.reshape(-1, 3)
        drift = np.sqrt(np.einsum("ij,ij->i", d, d))
        candidates = (w_eff[:, 2] > 0.5) & ~lost & (drift > limit)
        if not candidates.any():
            return None
        return newly_lost(candidates, drift, self.supports_now(R_WE, w_eff, lost))

    def hold_point(
        self,
        p_WC: np.ndarray,
        p_WE: np.ndarray,
        R_WE: np.ndarray,
        w_eff: np.ndarray,
        lost: np.ndarray,
        com_ref: np.ndarray,
    ) -> np.ndarray:
        """Where the CoM reference holds after a loss: the planner's CoM reference
        ``com_ref`` (x, y) if the remaining balancing contacts whose normal is vertical
        can carry it statically (it lies in the polygon of their CoP rectangles of (32),
        the CoP at the CoM's ground point); else the CoM's x-y moved into that polygon
        shrunk by ``contact_loss_polygon_margin``."""
        feet = np.flatnonzero(self.supports_now(R_WE, w_eff, lost))
        if feet.size == 0:
            return p_WC[0:2].copy()
        specs = self.specs
        args = (
            p_WE[feet],
            R_WE[feet],
            [specs[i].cop_x for i in feet],
            [specs[i].cop_y for i in feet],
        )
        ref = np.asarray(com_ref, dtype=np.float64)
        if np.array_equal(closest_point_in_polygon(ref, support_polygon(*args)), ref):
            return ref.copy()
        hull = support_polygon(*args, self.cfg.contact_loss_polygon_margin)
        return closest_point_in_polygon(p_WC[0:2], hull)

    # ------------------------------------------------------------------ re-acquisition
    @staticmethod
    def normals(ee_q: np.ndarray) -> np.ndarray:
        """The z axes (Psi, 3) of the orientations ``ee_q`` (Psi, 4) (w, x, y, z)."""
        return quats_to_matrices(np.ascontiguousarray(ee_q))[:, :, 2]

    def reacquire_reference(
        self,
        s: SupervisorState,
        t: float,
        r: dict,
        w_eff: np.ndarray,
        w_raw: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The re-acquisition's part of the reference, in place in ``r`` (the unpacked
        reference) and ``w_eff``: every anchor offset added, a pressing lost contact's
        reference moved into its surface, a re-acquired one's returning to where it
        landed with its assignment and F^d blending back, and the CoM hold released
        towards the planner's reference (``s.hold`` cleared when that is over). Returns
        the anchored positions (Psi, 3), before the press and the return (what the
        contact supervision measures against), and the contacts blending back (None:
        none), which the QP treats as free end effectors blended towards balancing
        (their load moves with the blend, ``BalancerAlgorithm._stages``); ``s`` records
        the blends that ended."""
        cfg = self.cfg
        T = cfg.contact_reacquire_blend_time
        lost = s.lost
        p_anchor = r["ee_p"] + s.anchor_offset
        normals = None
        blending = None
        w_in = None
        for i in range(self.num_ee):
            t_press, t_back = s.press_start[i], s.reacquired_at[i]
            p = p_anchor[i]
            if lost[i] and not math.isnan(t_press):
                if normals is None:
                    normals = self.normals(r["ee_q"])
                d = cfg.contact_reacquire_speed * (t - t_press)
                if d < cfg.contact_reacquire_depth:
                    r["ee_v"][i] -= cfg.contact_reacquire_speed * normals[i]
                p = p - min(d, cfg.contact_reacquire_depth) * normals[i]
            elif not math.isnan(t_back):
                h, hd, hdd = min_jerk((t - t_back) / T)
                back = s.ref_return[i]
                p = p + (1.0 - h) * back
                r["ee_v"][i] -= hd / T * back
                r["ee_a"][i] -= hdd / (T * T) * back
                w0 = s.w_reacquired[i]
                if w_in is None:
                    w_in = self.assignment_in(w_raw)
                w_eff[i] = w0 + h * (w_in[i] - w0)
                r["F_d"][i] *= h
                if t - t_back >= T:
                    s.reacquired_at[i] = math.nan  # the blend is over
                else:
                    if blending is None:
                        blending = np.zeros(self.num_ee, dtype=bool)
                    blending[i] = True
            r["ee_p"][i] = p
        if not s.hold:
            return p_anchor, blending
        t_rel = s.hold_release_t
        if not lost.any() and not math.isnan(t_rel):
            h, hd, hdd = min_jerk((t - t_rel) / T)
            gap = r["com_p"][0:2] - s.hold_xy
            r["com_p"][0:2] -= (1.0 - h) * gap
            r["com_a"][0:2] = h * r["com_a"][0:2] + 2 * hd / T * r["com_v"][0:2] + hdd / T**2 * gap
            r["com_v"][0:2] = h * r["com_v"][0:2] + hd / T * gap
            if t - t_rel >= T:
                s.hold_release_t = math.nan
                s.hold = False
        else:
            r["com_p"][0:2] = s.hold_xy
            r["com_v"][:] = 0.0
            r["com_a"][:] = 0.0
        return p_anchor, blending

    def reacquire_check(
        self,
        s: SupervisorState,
        t: float,
        loads: np.ndarray,
        p_WE: np.ndarray,
        R_WE: np.ndarray,
        r: dict,
        p_anchor: np.ndarray,
        w_eff: np.ndarray,
        lost: np.ndarray,
    ) -> np.ndarray:
        """Lost contacts (``lost``) back on their surface start pressing, and those whose
        measured load ``loads`` (Psi,) [N] (NaN: not measured) has stayed above
        ``contact_reacquire_force`` for the hold time are re-acquired; ``s``'s
        re-acquisition records updated in place. Returns the lost flags after it."""
        cfg = self.cfg
        normals = self.normals(r["ee_q"])
        lost = lost.copy()
        for i in np.flatnonzero(lost):
            f = float(loads[i])
            if not math.isfinite(f):
                continue  # not measured: never re-acquired
            n = normals[i]
            within = (
                abs(float(n @ (p_WE[i] - p_anchor[i]))) <= cfg.contact_loss_distance
                and float(n @ R_WE[i][:, 2]) >= self._cos_tilt
            )
            if within and math.isnan(s.press_start[i]):
                s.press_start[i] = t  # back on the surface: press
            if not (within and f > cfg.contact_reacquire_force):
                s.load_since[i] = math.nan
                continue
            if math.isnan(s.load_since[i]):
                s.load_since[i] = t
            if t - s.load_since[i] < cfg.contact_reacquire_hold_time - 1e-9:
                continue
            lost[i] = False
            p_now = r["ee_p"][i]  # the reference it is pressed to
            p_land = p_WE[i]
            s.press_start[i] = math.nan
            s.load_since[i] = math.nan
            s.reacquired_at[i] = t
            s.anchor_offset[i] += p_land - p_anchor[i]
            s.ref_return[i] = p_now - p_land
            s.w_reacquired[i] = w_eff[i]
        return lost
