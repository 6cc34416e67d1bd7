"""The wrench distribution QP (26)-(33) as dense matrices (numpy only).

Decision variable: F^opt = (F_1, ..., F_Psi), each F_i = (f_i, tau_i) in world [N, N m],
about the end effector's contact frame origin. The problem is

    min 1/2 F^T H F + g^T F   s.t.   lb <= A F <= ub

with the cost of (26):

* wrench distribution task (27): sum_i |F_i - F_i^bal|^2 weighted by w_i Q_bal,i,
* interaction impedance task (28): sum_i |F_i - F_i^ctrl|^2 weighted by (1 - w_i) Q_int,i
  (Q_int,i replaced by ``free_weight`` for an end effector marked free: one that pushes
  on nothing fixed, whose (28) must not be relaxed for (29)),
* CoM task (29): |G~ F - W_c|^2 weighted by Q_c,

where w_i in [0, 1]^6 is the task assignment per local wrench DoF (1 = balancing) and
the weights act in the local contact frames. The rows of A are the contact model
(30)-(32) of each end effector (relaxed by its assignment, ``core.contact``) and the
joint torque limits (33) on tau = J^T (ff - F) + tau_offset.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from .contact import ROWS_PER_CONTACT, contact_rows_local, relax

FloatArray = NDArray[np.float64]


@dataclass
class ContactSpec:
    """Per end effector: contact model and QP weights (local frame)."""

    f_min: float
    mu: float
    cop_x: tuple[float, float]
    cop_y: tuple[float, float]
    Q_bal: FloatArray  # (6,)
    Q_int: FloatArray  # (6,)
    torsion: bool = True  # torsional friction rows (core.contact)
    _rows: tuple[FloatArray, FloatArray] | None = field(default=None, repr=False)

    def rows(self) -> tuple[FloatArray, FloatArray]:
        """(C, d) of the contact model in the local frame (computed once)."""
        if self._rows is None:
            self._rows = contact_rows_local(
                self.f_min, self.mu, self.cop_x, self.cop_y, self.torsion
            )
        return self._rows


@dataclass
class QpData:
    H: FloatArray
    g: FloatArray
    A: FloatArray
    lb: FloatArray
    ub: FloatArray
    blocks: dict[str, slice] = field(default_factory=dict)  # row blocks of A by name
    # A point with G~ x = W_c exactly (the min-norm solution). Solvers work in
    # y = x - x_shift: Q_c = 1e6 against Q_bal = 1e-3 makes |g| ~ 1e9 otherwise, and
    # iterative solvers' relative tolerances then hide newtons of force.
    x_shift: FloatArray | None = None
    # Per variable, the value it is pinned at (NaN: not pinned): the wrench of a free end
    # effector wholly in the impedance task, whose (28) weight free_weight holds it at
    # F_int^ctrl up to Q_c / free_weight. Iterative solvers take it as exact
    # (:meth:`decoupled`), since that weight would otherwise set their tolerances.
    pinned: FloatArray | None = None

    def decoupled(self) -> QpData:
        """The same QP with every pinned variable fixed at its value and decoupled from
        the others: its coupling moved into g and the bounds, its own block a unit-scale
        quadratic with the minimum at the value, its columns of A zero (rows left without
        coefficients dropped); ``x_shift`` kept. Without pins: the QP itself."""
        if self.pinned is None or not np.isfinite(self.pinned).any():
            return self
        p = np.isfinite(self.pinned)
        r = ~p
        t = self.pinned[p]
        H, g, A = self.H.copy(), self.g.copy(), self.A.copy()
        g[r] += H[np.ix_(r, p)] @ t
        scale = float(np.median(np.diag(H)[r])) if r.any() else 1.0
        H[np.ix_(r, p)] = 0.0
        H[np.ix_(p, r)] = 0.0
        H[np.ix_(p, p)] = scale * np.eye(int(p.sum()))
        g[p] = -scale * t
        At = A[:, p] @ t
        lb, ub = self.lb - At, self.ub - At
        A[:, p] = 0.0
        empty = ~A.any(axis=1)
        lb[empty], ub[empty] = -np.inf, np.inf
        return replace(self, H=H, g=g, A=A, lb=lb, ub=ub, pinned=None)

    def shifted(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(g', lb', ub') of the QP in y = x - x_shift (H and A are unchanged)."""
        if self.x_shift is None:
            return self.g, self.lb, self.ub
        Ax = self.A @ self.x_shift
        return self.g + self.H @ self.x_shift, self.lb - Ax, self.ub - Ax


def task_weights(
    w: FloatArray, Q_bal: FloatArray, Q_int: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Weights of the distribution task (27) and the impedance task (28) per local DoF.

    w = 1 gives (Q_bal, 0), w = 0 gives (0, Q_int). In between the total weight moves
    log-linearly from Q_int to Q_bal (their ratio is ~1e4-1e6 in Table 1, so a linear
    blend would leave the impedance task dominant until the last per mille of the
    blend and then switch within a tick), split between the tasks in proportion w.
    """
    total = np.exp((1.0 - w) * np.log(Q_int) + w * np.log(Q_bal))
    return w * total, (1.0 - w) * total


def contact_activation(w: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(normal, tangential, rotational) activation of the contact rows from the
    assignment w = (fx, fy, fz, tx, ty, tz) in [0, 1]^6 (or (Psi, 6): one per row)."""
    w = np.asarray(w, dtype=np.float64)
    return w[..., 2], np.minimum(w[..., 0], w[..., 1]), np.min(w[..., 3:6], axis=-1)


class WrenchQpBuilder:
    """Assembles the QP (26)-(33) for a fixed set of contact specs, every tick.

    Everything that does not change between ticks (the local contact rows, the weights
    and their log-linear blends, index maps into H and A) is built once; a tick only
    rotates the blocks into the current contact frames, batched over the end effectors.
    """

    def __init__(
        self,
        specs: list[ContactSpec],
        force_slack: float = 2000.0,
        torque_slack: float = 500.0,
        free_weight: float = 1e8,
    ) -> None:
        self.specs = specs
        self.free_weight = free_weight
        k = len(specs)
        self.k = k
        self.force_slack = force_slack
        self.torque_slack = torque_slack
        rows = [sp.rows() for sp in specs]
        self.C = np.stack([r[0] for r in rows])  # (k, 17, 6)
        self.d = np.stack([r[1] for r in rows])  # (k, 17)
        self.f_min = np.array([sp.f_min for sp in specs])
        self.Q_bal = np.stack([sp.Q_bal for sp in specs])
        self.Q_int = np.stack([sp.Q_int for sp in specs])
        # Fancy indices of the diagonal 3x3 blocks of H and the contact blocks of A.
        base = 6 * np.arange(k)[:, None, None]
        i3 = np.arange(3)
        self._Ht = (base + i3[None, :, None], base + i3[None, None, :])
        self._Hr = (base + 3 + i3[None, :, None], base + 3 + i3[None, None, :])
        r17 = (
            ROWS_PER_CONTACT * np.arange(k)[:, None, None]
            + np.arange(ROWS_PER_CONTACT)[None, :, None]
        )
        self._At = (r17, base + i3[None, None, :])
        self._Ar = (r17, base + 3 + i3[None, None, :])
        self._w_key: bytes | None = None
        self._tau_key: bytes | None = None
        self._keep = np.zeros(0, dtype=bool)
        self._n_keep = 0
        self._w_cache: tuple[FloatArray, FloatArray, FloatArray] | None = None

    def _keep_rows(self, tau_max: FloatArray) -> FloatArray:
        """Joints with a finite positive limit get a row of (33) (cached per limits)."""
        key = tau_max.tobytes()
        if key != self._tau_key:
            self._tau_key = key
            self._keep = np.isfinite(tau_max) & (tau_max > 0)
            self._n_keep = int(self._keep.sum())
        return self._keep

    def weights(
        self, w: FloatArray, free: NDArray[np.bool_] | None = None
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(qb, qi, contact row bounds) for assignment ``w`` (Psi, 6) and the end
        effectors marked ``free`` (Psi,) (their Q_int becomes ``free_weight``); cached
        while both hold (the same tuple object is returned)."""
        key = w.tobytes() if free is None else w.tobytes() + free.tobytes()
        if key != self._w_key or self._w_cache is None:
            Q_int = self.Q_int
            if free is not None and free.any():
                # A free end effector as it is blended towards balancing (it touches a
                # contact): its (28) weight moves log-linearly back to Q_int with its
                # largest balancing weight s, so neither the pin nor its release jumps.
                s = w[free].max(axis=1, keepdims=True)
                Q_int = Q_int.copy()
                Q_int[free] = np.exp((1.0 - s) * np.log(self.free_weight) + s * np.log(Q_int[free]))
            qb, qi = task_weights(w, self.Q_bal, Q_int)
            ub = relax(
                self.d, self.f_min, *contact_activation(w), self.force_slack, self.torque_slack
            )
            self._w_key, self._w_cache = key, (qb, qi, ub.ravel())
        return self._w_cache

    def build(
        self,
        G: FloatArray,
        W_c: FloatArray,
        Q_c: FloatArray,
        R_WE: FloatArray,
        weights: FloatArray,
        F_bal_target: FloatArray,
        F_int_target: FloatArray,
        J: FloatArray | None = None,
        ff: FloatArray | None = None,
        tau_offset: FloatArray | None = None,
        tau_max: FloatArray | None = None,
        free: NDArray[np.bool_] | None = None,
    ) -> QpData:
        """H, g, A, lb, ub of (26)-(33); arguments as in :func:`build_qp`."""
        k, nx = self.k, 6 * self.k
        R = np.asarray(R_WE, dtype=np.float64).reshape(k, 3, 3)
        RT = np.swapaxes(R, 1, 2)
        qb, qi, ub_c = self.weights(np.asarray(weights, dtype=np.float64).reshape(k, 6), free)
        GQ = G.T * Q_c
        H = GQ @ G
        g = -(GQ @ W_c)
        # Rb diag(q) Rb^T per half; and Wb F_bal + Wi F_int = Rb (qb Rb^T F_bal + ...).
        q = qb + qi
        H[self._Ht] += (R * q[:, None, 0:3]) @ RT
        H[self._Hr] += (R * q[:, None, 3:6]) @ RT
        # Targets as (k, 3, 2): columns (force, torque); R^T rotates them to local.
        Fb = np.asarray(F_bal_target, dtype=np.float64).reshape(k, 2, 3).transpose(0, 2, 1)
        Fi = np.asarray(F_int_target, dtype=np.float64).reshape(k, 2, 3).transpose(0, 2, 1)
        loc = qb.reshape(k, 2, 3).transpose(0, 2, 1) * (RT @ Fb)
        loc += qi.reshape(k, 2, 3).transpose(0, 2, 1) * (RT @ Fi)
        g -= (R @ loc).transpose(0, 2, 1).ravel()
        n_contact = ROWS_PER_CONTACT * k
        keep = None
        if J is not None and tau_max is not None:
            keep = self._keep_rows(tau_max)
        n_rows = n_contact + (self._n_keep if keep is not None else 0)
        A = np.zeros((n_rows, nx))
        # Contact rows C F~ <= d with F~ = blockdiag(R^T, R^T) F_W.
        A[self._At] = self.C[:, :, 0:3] @ RT
        A[self._Ar] = self.C[:, :, 3:6] @ RT
        lb = np.full(n_rows, -np.inf)
        ub = np.empty(n_rows)
        ub[:n_contact] = ub_c
        blocks = {"contact": slice(0, n_contact)}
        if keep is not None:
            assert J is not None and tau_max is not None
            ffv = np.zeros(nx) if ff is None else ff
            off = np.zeros(J.shape[1]) if tau_offset is None else tau_offset
            base = J.T @ ffv + off  # tau = base - J^T F
            A[n_contact:] = -J.T[keep]
            lb[n_contact:] = -tau_max[keep] - base[keep]
            ub[n_contact:] = tau_max[keep] - base[keep]
            blocks["torque"] = slice(n_contact, n_rows)
        H = 0.5 * (H + H.T)
        pinned = pinned_values(np.asarray(weights).reshape(k, 6), free, F_int_target)
        x_shift = shift_point(G, W_c, pinned)
        return QpData(H=H, g=g, A=A, lb=lb, ub=ub, blocks=blocks, x_shift=x_shift, pinned=pinned)


def shift_point(G: FloatArray, W_c: FloatArray, pinned: FloatArray | None) -> FloatArray:
    """:attr:`QpData.x_shift`: the min-norm solution of G~ x = W_c, over the unpinned
    variables with the pinned ones at their values (over all of them without pins, or
    if every end effector is pinned). Any one end effector's 6 columns of G~ (7) are
    invertible, so the unpinned ones always have full rank 6."""
    if pinned is not None:
        p = np.isfinite(pinned)
        if (~p).any():
            Gr = G[:, ~p]
            x = pinned.copy()
            x[~p] = Gr.T @ np.linalg.solve(Gr @ Gr.T, W_c - G[:, p] @ pinned[p])
            return x
    return G.T @ np.linalg.solve(G @ G.T, W_c)


def pinned_values(
    w: FloatArray, free: NDArray[np.bool_] | None, F_int_target: FloatArray
) -> FloatArray | None:
    """:attr:`QpData.pinned`: the world target F_int^ctrl of every free end effector
    whose assignment is wholly interaction (w = 0), NaN elsewhere; None if there is none."""
    if free is None:
        return None
    whole = free & ~(w > 0.0).any(axis=1)
    if not whole.any():
        return None
    out = np.full(w.size, np.nan)
    idx = (6 * np.flatnonzero(whole)[:, None] + np.arange(6)).ravel()
    out[idx] = np.asarray(F_int_target, dtype=np.float64).ravel()[idx]
    return out


def build_qp(
    G: FloatArray,
    W_c: FloatArray,
    Q_c: FloatArray,
    R_WE: list[FloatArray] | FloatArray,
    weights: FloatArray,
    specs: list[ContactSpec],
    F_bal_target: FloatArray,
    F_int_target: FloatArray,
    J: FloatArray | None = None,
    ff: FloatArray | None = None,
    tau_offset: FloatArray | None = None,
    tau_max: FloatArray | None = None,
    force_slack: float = 2000.0,
    torque_slack: float = 500.0,
    free: NDArray[np.bool_] | None = None,
    free_weight: float = 1e8,
) -> QpData:
    """Assemble H, g, A, lb, ub of (26)-(33) (one-off; the controller keeps a
    :class:`WrenchQpBuilder`).

    Args:
        G: (6, 6 Psi) rotated grasp matrix (7).
        W_c: (6,) desired total wrench at the CoM, the right-hand side of (25).
        Q_c: (6,) diagonal of Q_c.
        R_WE: Psi rotations of the local contact frames.
        weights: (Psi, 6) task assignment (1 balancing, 0 interaction) per local DoF.
        specs: Psi contact specs.
        F_bal_target: (Psi, 6) world targets of the distribution task (27) (F^d_bal).
        F_int_target: (Psi, 6) world targets of the impedance task (28) (F^ctrl).
        J: (6 Psi, n) Jacobian in CoM coordinates for the torque rows (33), or None.
        ff: (6 Psi,) Lambda_2 vdot_d + mu_2 v_d of (33)/(35).
        tau_offset: (n,) torque added after the mapping (null-space term).
        tau_max: (n,) torque limits [N m]; entries <= 0 or inf drop that row.
        free: (Psi,) end effectors pushing on nothing fixed: (28) weighted by
            ``free_weight``.
    """
    return WrenchQpBuilder(specs, force_slack, torque_slack, free_weight).build(
        G,
        W_c,
        Q_c,
        np.asarray(R_WE),
        weights,
        F_bal_target,
        F_int_target,
        J,
        ff,
        tau_offset,
        tau_max,
        free,
    )


def residuals(
    G: FloatArray,
    W_c: FloatArray,
    F: FloatArray,
    R_WE: list[FloatArray] | FloatArray,
    weights: FloatArray,
    F_int_target: FloatArray,
) -> tuple[float, float]:
    """(|delta_c|, |delta_int|): the CoM residual (29), and the interaction residual (28)
    over the local DoFs assigned to interaction (each scaled by its weight 1 - w)."""
    k = len(R_WE)
    RT = np.swapaxes(np.asarray(R_WE, dtype=np.float64), 1, 2)
    e = RT @ (F - np.ravel(F_int_target)).reshape(k, 2, 3).transpose(0, 2, 1)  # (k, 3, 2)
    e = e.transpose(0, 2, 1).reshape(k, 6)
    di = float(np.sqrt(np.sum(((1.0 - weights) * e) ** 2)))
    return float(np.linalg.norm(G @ F - W_c)), di


def max_violation(qp: QpData, x: FloatArray) -> float:
    """Largest violation of lb <= A x <= ub (0 when feasible)."""
    Ax = qp.A @ x
    return float(max(0.0, np.max(Ax - qp.ub), np.max(qp.lb - Ax)))
