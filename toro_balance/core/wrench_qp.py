"""The wrench distribution QP (26)-(33) as dense matrices (numpy only).

Decision variables: F^opt = (F_1, ..., F_Psi), each F_i = (f_i, tau_i) in world [N, N m],
about the end effector's contact frame origin, and the CoM task's slack delta_c of (29)
(6). With z = (F, delta_c) the problem is

    min 1/2 z^T H z + g^T z   s.t.   lb <= A z <= ub

with the cost of (26):

* wrench distribution task (27): sum_i |F_i - F_i^bal|^2 weighted by w_i Q_bal,i,
* interaction impedance task (28): sum_i |F_i - F_i^ctrl|^2 weighted by (1 - w_i) Q_int,i
  (for an end effector marked free, one that pushes on nothing fixed and whose (28) must
  not be relaxed for (29): held exactly at F_i^ctrl while wholly in the impedance task,
  :func:`decouple`; weighted ``free_weight``, moving log-linearly to Q_int,i, with a
  fractional assignment: a contact declared lost as it blends to interaction; the
  balancer solves a free end effector's other blends in stages,
  ``BalancerAlgorithm._stages``),
* CoM task (29): |delta_c|^2 weighted by Q_c, with G~ F - delta_c = W_c as 6 equality
  rows (the last rows of A),

where w_i in [0, 1]^6 is the task assignment per local wrench DoF (1 = balancing) and
the weights act in the local contact frames. The rows of A are the contact model
(30)-(32) of each end effector (relaxed by its assignment, ``core.contact``), the
joint torque limits (33) on tau = J^T (ff - F) + tau_offset, and (29). Eliminating
delta_c gives the same minimizer with the cost |G~ F - W_c|^2_Qc; kept as a variable,
the Hessian is block diagonal, which the first-order back end (OSQP) needs: condensed,
Q_c = 1e6 against Q_bal = 1e-3 makes it 1e9-conditioned. Every back end solves this
form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from ._jit import jit
from .contact import ROWS_PER_CONTACT, contact_rows_local, relax_rows
from .spatial import mat_mat, mat_t_vec, mat_vec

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


@dataclass(slots=True)
class QpData:
    H: FloatArray
    g: FloatArray
    A: FloatArray
    lb: FloatArray
    ub: FloatArray
    blocks: dict[str, slice] = field(default_factory=dict)  # row blocks of A by name
    num_wrench: int = 0  # the wrench variables F (6 Psi); then delta_c (6)
    # A point with G~ x = W_c exactly (the min-norm solution). Solvers work in
    # y = x - x_shift: Q_c = 1e6 against Q_bal = 1e-3 makes |g| ~ 1e9 otherwise, and
    # iterative solvers' relative tolerances then hide newtons of force.
    x_shift: FloatArray | None = None
    # Per variable, the value it is pinned at (NaN: not pinned): the wrench of a free end
    # effector wholly in the impedance task, held exactly at F_int^ctrl: every back end
    # solves :meth:`decoupled` (the tick's QP comes decoupled already).
    pinned: FloatArray | None = None
    # (g', lb', ub') of :meth:`shifted` with infinite bounds as +-1e30 (the form dense
    # solvers take), when already computed (``shifted_qp``).
    dense: tuple[FloatArray, FloatArray, FloatArray] | None = None

    def decoupled(self) -> QpData:
        """The same QP with every pinned variable fixed at its value (:func:`decouple`);
        ``x_shift`` kept. Without pins: the QP itself."""
        if self.pinned is None or not np.isfinite(self.pinned).any():
            return self
        H, g, A, lb, ub = decouple(self.H, self.g, self.A, self.lb, self.ub, self.pinned)
        return replace(self, H=H, g=g, A=A, lb=lb, ub=ub, pinned=None, dense=None)

    def shifted(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(g', lb', ub') of the QP in y = x - x_shift (H and A are unchanged)."""
        if self.x_shift is None:
            return self.g, self.lb, self.ub
        Ax = self.A @ self.x_shift
        return self.g + self.H @ self.x_shift, self.lb - Ax, self.ub - Ax


@jit
def decouple(
    H: FloatArray, g: FloatArray, A: FloatArray, lb: FloatArray, ub: FloatArray, pinned: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """(H, g, A, lb, ub) with every variable that ``pinned`` gives a value (not NaN) fixed
    there and decoupled from the others (:func:`decouple_into`), as copies."""
    H, g, A, lb, ub = H.copy(), g.copy(), A.copy(), lb.copy(), ub.copy()
    decouple_into(H, g, A, lb, ub, pinned)
    return H, g, A, lb, ub


@jit
def decouple_into(
    H: FloatArray, g: FloatArray, A: FloatArray, lb: FloatArray, ub: FloatArray, pinned: FloatArray
) -> None:
    """In place: every variable that ``pinned`` gives a value (not NaN) fixed there and
    decoupled from the others: its coupling moved into g and the bounds, its own block
    a unit-scale quadratic (the median of the free diagonal) with the minimum at the
    value, its columns of A zero (rows left without coefficients unbounded). Every QP
    back end solves this form: a pinned wrench is exact, not weighted."""
    p = ~np.isnan(pinned)
    r = ~p
    pi = np.flatnonzero(p)
    ri = np.flatnonzero(r)
    t = pinned[pi]
    g[ri] += H[ri][:, pi] @ t
    scale = float(np.median(np.diag(H)[ri])) if ri.size else 1.0
    for i in pi:
        H[i, :] = 0.0
        H[:, i] = 0.0
        H[i, i] = scale
        g[i] = -scale * pinned[i]
    At = A[:, pi] @ t
    lb -= At
    ub -= At
    for i in pi:
        A[:, i] = 0.0
    for k in range(A.shape[0]):
        empty = True
        for j in range(A.shape[1]):
            if A[k, j] != 0.0:
                empty = False
                break
        if empty:
            lb[k] = -np.inf
            ub[k] = np.inf


@jit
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


@jit
def contact_activation(w: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(normal, tangential, rotational) activation of the contact rows from the
    assignment w (Psi, 6) = (fx, fy, fz, tx, ty, tz) per end effector, in [0, 1]."""
    k = w.shape[0]
    normal, tangential, rotational = np.empty(k), np.empty(k), np.empty(k)
    for i in range(k):
        normal[i] = w[i, 2]
        tangential[i] = min(w[i, 0], w[i, 1])
        rotational[i] = min(w[i, 3], min(w[i, 4], w[i, 5]))
    return normal, tangential, rotational


@jit
def qp_weights(
    w: FloatArray,
    free: NDArray[np.bool_],
    Q_bal: FloatArray,
    Q_int: FloatArray,
    free_weight: float,
    d: FloatArray,
    f_min: FloatArray,
    force_slack: float,
    torque_slack: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(qb, qi) of (27)/(28) per local DoF (Psi, 6) and the contact rows' bounds (17 Psi,)
    for the assignment ``w`` (Psi, 6), with the end effectors marked ``free`` (Psi,)
    weighted by ``free_weight`` in (28).

    A free end effector with a fractional assignment (a contact declared lost, blended
    to interaction): its (28) weight moves log-linearly between Q_int and the pin with
    its largest balancing weight s, so neither the pin nor its release jumps.
    """
    Q = Q_int.copy()
    for i in range(w.shape[0]):
        if free[i]:
            s = w[i].max()
            Q[i] = np.exp((1.0 - s) * np.log(free_weight) + s * np.log(Q_int[i]))
    qb, qi = task_weights(w, Q_bal, Q)
    normal, tangential, rotational = contact_activation(w)
    ub = relax_rows(d, f_min, normal, tangential, rotational, force_slack, torque_slack)
    return qb, qi, ub.ravel()


@jit
def assemble_qp(
    G: FloatArray,
    W_c: FloatArray,
    Q_c: FloatArray,
    R_WE: FloatArray,
    qb: FloatArray,
    qi: FloatArray,
    ub_c: FloatArray,
    C: FloatArray,
    F_bal_target: FloatArray,
    F_int_target: FloatArray,
    J: FloatArray,
    ff: FloatArray,
    tau_offset: FloatArray,
    tau_max: FloatArray,
    torque_rows: NDArray[np.intp],
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """H, g, A, lb, ub of (26)-(33) in z = (F, delta_c) (module docstring).

    Args:
        G: (6, 6 Psi) rotated grasp matrix (7).
        W_c: (6,) desired total wrench at the CoM, the right-hand side of (25).
        Q_c: (6,) diagonal of Q_c.
        R_WE: (Psi, 3, 3) rotations of the local contact frames.
        qb, qi: (Psi, 6) weights of (27) and (28) in the local frames (:func:`qp_weights`).
        ub_c: (17 Psi,) upper bounds of the contact rows (:func:`qp_weights`).
        C: (Psi, 17, 6) contact rows in the local frames (:func:`contact_rows_local`).
        F_bal_target, F_int_target: (Psi, 6) world targets of (27) (F^d_bal) and (28)
            (F^ctrl).
        J: (6 Psi, n) Jacobian in CoM coordinates for the torque rows (33).
        ff: (6 Psi,) Lambda_2 vdot_d + mu_2 v_d of (33)/(35).
        tau_offset: (n,) torque added after the mapping (null-space term).
        tau_max: (n,) torque limits [N m].
        torque_rows: the joints that get a row of (33) (finite positive limit).
    """
    k = R_WE.shape[0]
    nz = 6 * k + 6
    n_rows = ROWS_PER_CONTACT * k + torque_rows.size + 6
    H = np.empty((nz, nz))
    g = np.empty(nz)
    A = np.empty((n_rows, nz))
    lb = np.empty(n_rows)
    ub = np.empty(n_rows)
    assemble_qp_into(
        G, W_c, Q_c, R_WE, qb, qi, ub_c, C, F_bal_target, F_int_target, J, ff, tau_offset,
        tau_max, torque_rows, H, g, A, lb, ub,
    )  # fmt: skip
    return H, g, A, lb, ub


@jit
def assemble_qp_into(
    G: FloatArray,
    W_c: FloatArray,
    Q_c: FloatArray,
    R_WE: FloatArray,
    qb: FloatArray,
    qi: FloatArray,
    ub_c: FloatArray,
    C: FloatArray,
    F_bal_target: FloatArray,
    F_int_target: FloatArray,
    J: FloatArray,
    ff: FloatArray,
    tau_offset: FloatArray,
    tau_max: FloatArray,
    torque_rows: NDArray[np.intp],
    H: FloatArray,
    g: FloatArray,
    A: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
) -> None:
    """H, g, A, lb, ub of (26)-(33) in z = (F, delta_c) (module docstring), written into the
    given arrays (their sizes: :func:`assemble_qp`).

    Args:
        G: (6, 6 Psi) rotated grasp matrix (7).
        W_c: (6,) desired total wrench at the CoM, the right-hand side of (25).
        Q_c: (6,) diagonal of Q_c.
        R_WE: (Psi, 3, 3) rotations of the local contact frames.
        qb, qi: (Psi, 6) weights of (27) and (28) in the local frames (:func:`qp_weights`).
        ub_c: (17 Psi,) upper bounds of the contact rows (:func:`qp_weights`).
        C: (Psi, 17, 6) contact rows in the local frames (:func:`contact_rows_local`).
        F_bal_target, F_int_target: (Psi, 6) world targets of (27) (F^d_bal) and (28)
            (F^ctrl).
        J: (6 Psi, n) Jacobian in CoM coordinates for the torque rows (33).
        ff: (6 Psi,) Lambda_2 vdot_d + mu_2 v_d of (33)/(35).
        tau_offset: (n,) torque added after the mapping (null-space term).
        tau_max: (n,) torque limits [N m].
        torque_rows: the joints that get a row of (33) (finite positive limit).
    """
    k = R_WE.shape[0]
    nx = 6 * k
    H[:] = 0.0
    g[:] = 0.0
    for j in range(6):
        H[nx + j, nx + j] = Q_c[j]
    for i in range(k):
        R = R_WE[i]
        for h in range(2):  # force, torque
            s = 6 * i + 3 * h
            q = qb[i, 3 * h : 3 * h + 3] + qi[i, 3 * h : 3 * h + 3]
            H[s : s + 3, s : s + 3] += mat_mat(R * q, R.T)  # R diag(q) R^T
            loc = qb[i, 3 * h : 3 * h + 3] * mat_t_vec(R, F_bal_target[i, 3 * h : 3 * h + 3])
            loc += qi[i, 3 * h : 3 * h + 3] * mat_t_vec(R, F_int_target[i, 3 * h : 3 * h + 3])
            g[s : s + 3] -= mat_vec(R, loc)
    n_contact = ROWS_PER_CONTACT * k
    n_rows = n_contact + torque_rows.size + 6
    A[:] = 0.0
    lb[:] = -np.inf
    ub[:n_contact] = ub_c
    for i in range(k):
        # Contact rows C F~ <= d with F~ = blockdiag(R^T, R^T) F_W.
        r = ROWS_PER_CONTACT * i
        Rt = R_WE[i].T
        A[r : r + ROWS_PER_CONTACT, 6 * i : 6 * i + 3] = mat_mat(C[i, :, 0:3], Rt)
        A[r : r + ROWS_PER_CONTACT, 6 * i + 3 : 6 * i + 6] = mat_mat(C[i, :, 3:6], Rt)
    if torque_rows.size:
        base = J.T @ ff + tau_offset  # tau = base - J^T F
        for r, j in enumerate(torque_rows):
            A[n_contact + r, :nx] = -J[:, j]
            lb[n_contact + r] = -tau_max[j] - base[j]
            ub[n_contact + r] = tau_max[j] - base[j]
    # (29): G~ F - delta_c = W_c.
    e = n_rows - 6
    A[e:, :nx] = G
    for j in range(6):
        A[e + j, nx + j] = -1.0
    lb[e:] = W_c
    ub[e:] = W_c
    for i in range(nx + 6):  # symmetric: the mean of H and its transpose
        for j in range(i + 1, nx + 6):
            h = 0.5 * (H[i, j] + H[j, i])
            H[i, j] = h
            H[j, i] = h


@jit
def shift_point(G: FloatArray, W_c: FloatArray, pinned: FloatArray) -> FloatArray:
    """:attr:`QpData.x_shift` (6 Psi + 6): the min-norm solution F of G~ F = W_c over the
    unpinned wrenches with the pinned ones at their values (``pinned`` (6 Psi + 6): NaN
    where not pinned; over all wrenches without pins, or if every end effector is
    pinned), and delta_c = 0. Any one end effector's 6 columns of G~ (7) are invertible,
    so the unpinned ones always have full rank 6."""
    nx = G.shape[1]
    x = np.zeros(nx + 6)
    pf = pinned[:nx]
    free_cols = np.flatnonzero(np.isnan(pf))
    if free_cols.size == 0 or free_cols.size == nx:
        x[:nx] = G.T @ np.linalg.solve(G @ G.T, W_c)
        return x
    pin_cols = np.flatnonzero(~np.isnan(pf))
    Gr = np.ascontiguousarray(G[:, free_cols])
    Gp = np.ascontiguousarray(G[:, pin_cols])
    x[:nx] = pf
    x[free_cols] = Gr.T @ np.linalg.solve(Gr @ Gr.T, W_c - Gp @ pf[pin_cols])
    return x


@jit
def pinned_values(w: FloatArray, free: NDArray[np.bool_], F_int_target: FloatArray) -> FloatArray:
    """:attr:`QpData.pinned`: the world target F_int^ctrl (Psi, 6) of every free end
    effector whose assignment is wholly interaction (w = 0), NaN elsewhere and for
    delta_c (6 Psi + 6,)."""
    k = w.shape[0]
    out = np.full(6 * k + 6, np.nan)
    for i in range(k):
        if free[i] and not (w[i] > 0.0).any():
            out[6 * i : 6 * i + 6] = F_int_target[i]
    return out


@jit
def shifted_qp(
    H: FloatArray, g: FloatArray, A: FloatArray, lb: FloatArray, ub: FloatArray, x_shift: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(g', lb', ub') of the QP in y = x - x_shift, infinite bounds as +-1e30 (the form
    dense solvers take)."""
    g_s, lo, hi = np.empty_like(g), np.empty_like(lb), np.empty_like(ub)
    shifted_qp_into(H, g, A, lb, ub, x_shift, g_s, lo, hi)
    return g_s, lo, hi


@jit
def shifted_qp_into(
    H: FloatArray,
    g: FloatArray,
    A: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    x_shift: FloatArray,
    g_s: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
) -> None:
    """:func:`shifted_qp` written into ``g_s``, ``lo``, ``hi``."""
    Ax = A @ x_shift
    for r in range(lo.size):  # (NaN stays NaN, as numpy's maximum and minimum keep it)
        lo[r] = lb[r] - Ax[r]
        if lo[r] < -1e30:
            lo[r] = -1e30
        hi[r] = ub[r] - Ax[r]
        if hi[r] > 1e30:
            hi[r] = 1e30
    Hx = H @ x_shift
    for i in range(g_s.size):
        g_s[i] = g[i] + Hx[i]


class WrenchQpBuilder:
    """Assembles the QP (26)-(33) for a fixed set of contact specs.

    The local contact rows are built once; the weights and bounds of an assignment are
    kept while it holds (:meth:`weights`).
    """

    def __init__(
        self,
        specs: list[ContactSpec],
        force_slack: float = 2000.0,
        torque_slack: float = 500.0,
        free_weight: float = 1e8,
    ) -> None:
        self.specs = specs
        self.free_weight = float(free_weight)
        k = len(specs)
        self.k = k
        self.force_slack = float(force_slack)
        self.torque_slack = float(torque_slack)
        rows = [sp.rows() for sp in specs]
        self.C = np.ascontiguousarray(np.stack([r[0] for r in rows]))  # (k, 17, 6)
        self.d = np.ascontiguousarray(np.stack([r[1] for r in rows]))  # (k, 17)
        self.f_min = np.array([sp.f_min for sp in specs], dtype=np.float64)
        self.Q_bal = np.ascontiguousarray(np.stack([sp.Q_bal for sp in specs]), dtype=np.float64)
        self.Q_int = np.ascontiguousarray(np.stack([sp.Q_int for sp in specs]), dtype=np.float64)
        self._no_free = np.zeros(k, dtype=bool)
        self._w_key: bytes | None = None
        self._w_cache: tuple[FloatArray, FloatArray, FloatArray] | None = None

    def weights(
        self, w: FloatArray, free: NDArray[np.bool_] | None = None
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """:func:`qp_weights` for assignment ``w`` (Psi, 6) and the end effectors marked
        ``free`` (Psi,); cached while both hold (the same tuple object is returned)."""
        free = self._no_free if free is None else free
        key = w.tobytes() + free.tobytes()
        if key != self._w_key or self._w_cache is None:
            self._w_key = key
            self._w_cache = qp_weights(
                np.ascontiguousarray(w, dtype=np.float64),
                np.ascontiguousarray(free, dtype=np.bool_),
                self.Q_bal,
                self.Q_int,
                self.free_weight,
                self.d,
                self.f_min,
                self.force_slack,
                self.torque_slack,
            )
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
        """:class:`QpData` of (26)-(33); arguments as in :func:`build_qp`."""
        k = self.k

        def arr(a: FloatArray | list[FloatArray], shape: tuple[int, ...]) -> FloatArray:
            return np.ascontiguousarray(np.asarray(a, dtype=np.float64).reshape(shape))

        w = arr(weights, (k, 6))
        free_b = self._no_free if free is None else np.asarray(free, dtype=np.bool_)
        qb, qi, ub_c = self.weights(w, free_b)
        F_int = arr(F_int_target, (k, 6))
        if J is not None and tau_max is not None:
            tau_max = np.asarray(tau_max, dtype=np.float64)
            J = arr(J, np.shape(J))
            rows = np.flatnonzero(np.isfinite(tau_max) & (tau_max > 0))
            ffv = np.zeros(6 * k) if ff is None else arr(ff, (6 * k,))
            off = np.zeros(J.shape[1]) if tau_offset is None else arr(tau_offset, (J.shape[1],))
        else:
            J, ffv, off = np.zeros((6 * k, 0)), np.zeros(6 * k), np.zeros(0)
            tau_max, rows = np.zeros(0), np.zeros(0, dtype=np.intp)
        G = arr(G, (6, 6 * k))
        W_c = arr(W_c, (6,))
        H, g, A, lb, ub = assemble_qp(
            G,
            W_c,
            arr(Q_c, (6,)),
            arr(R_WE, (k, 3, 3)),
            qb,
            qi,
            ub_c,
            self.C,
            arr(F_bal_target, (k, 6)),
            F_int,
            J,
            ffv,
            off,
            np.ascontiguousarray(tau_max),
            rows.astype(np.intp),
        )
        n_contact = ROWS_PER_CONTACT * k
        blocks = {"contact": slice(0, n_contact)}
        if rows.size:
            blocks["torque"] = slice(n_contact, n_contact + rows.size)
        blocks["com"] = slice(A.shape[0] - 6, A.shape[0])
        pinned = pinned_values(w, free_b, F_int)
        x_shift = shift_point(G, W_c, pinned)
        return QpData(
            H=H,
            g=g,
            A=A,
            lb=lb,
            ub=ub,
            blocks=blocks,
            num_wrench=6 * k,
            x_shift=x_shift,
            pinned=pinned if np.isfinite(pinned).any() else None,
        )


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


@jit
def residuals(
    G: FloatArray,
    W_c: FloatArray,
    F: FloatArray,
    R_WE: FloatArray,
    weights: FloatArray,
    F_int_target: FloatArray,
) -> tuple[float, float]:
    """(|delta_c|, |delta_int|): the CoM residual (29), and the interaction residual (28)
    over the local DoFs assigned to interaction (each scaled by its weight 1 - w);
    ``R_WE`` (Psi, 3, 3), ``weights`` and ``F_int_target`` (Psi, 6)."""
    di2 = 0.0
    for i in range(R_WE.shape[0]):
        for h in range(2):
            e = mat_t_vec(
                R_WE[i], F[6 * i + 3 * h : 6 * i + 3 * h + 3] - F_int_target[i, 3 * h : 3 * h + 3]
            )
            e *= 1.0 - weights[i, 3 * h : 3 * h + 3]
            di2 += float(np.sum(e * e))
    r = G @ F - W_c
    return math.sqrt(float(np.sum(r * r))), math.sqrt(di2)


def with_slack(qp: QpData, F: FloatArray) -> FloatArray:
    """z = (F, delta_c) for wrenches ``F`` (6 Psi,): delta_c = G~ F - W_c from the rows
    of (29)."""
    if F.size == qp.A.shape[1]:
        return F
    n = qp.num_wrench
    eq = qp.blocks.get("com", slice(qp.A.shape[0] - 6, qp.A.shape[0]))
    return np.concatenate((F, qp.A[eq, :n] @ F - qp.lb[eq]))


def max_violation(qp: QpData, x: FloatArray) -> float:
    """Largest violation of lb <= A z <= ub (0 when feasible) for z = ``x``, or for the
    wrenches ``x`` with their delta_c (:func:`with_slack`)."""
    Ax = qp.A @ with_slack(qp, x)
    return float(max(0.0, np.max(Ax - qp.ub), np.max(qp.lb - Ax)))
