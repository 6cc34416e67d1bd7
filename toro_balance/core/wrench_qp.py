"""The wrench distribution QP (26)-(33) as dense matrices (numpy only).

Decision variable: F^opt = (F_1, ..., F_Psi), each F_i = (f_i, tau_i) in world [N, N m],
about the end effector's contact frame origin. The problem is

    min 1/2 F^T H F + g^T F   s.t.   lb <= A F <= ub

with the cost of (26):

* wrench distribution task (27): sum_i |F_i - F_i^bal|^2 weighted by w_i Q_bal,i,
* interaction impedance task (28): sum_i |F_i - F_i^ctrl|^2 weighted by (1 - w_i) Q_int,i,
* CoM task (29): |G~ F - W_c|^2 weighted by Q_c,

where w_i in [0, 1]^6 is the task assignment per local wrench DoF (1 = balancing) and
the weights act in the local contact frames. The rows of A are the contact model
(30)-(32) of each end effector (relaxed by its assignment, ``core.contact``) and the
joint torque limits (33) on tau = J^T (ff - F) + tau_offset.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .contact import ROWS_PER_CONTACT, contact_rows_local, relax, rows_in_world
from .spatial import block_rotation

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


def contact_activation(w: FloatArray) -> tuple[float, float, float]:
    """(normal, tangential, rotational) activation of the contact rows from the
    assignment w = (fx, fy, fz, tx, ty, tz) in [0, 1]^6."""
    return float(w[2]), float(min(w[0], w[1])), float(min(w[3], w[4], w[5]))


def build_qp(
    G: FloatArray,
    W_c: FloatArray,
    Q_c: FloatArray,
    R_WE: list[FloatArray],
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
) -> QpData:
    """Assemble H, g, A, lb, ub of (26)-(33).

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
    """
    n_ee = len(specs)
    nx = 6 * n_ee
    Qc = np.diag(Q_c)
    H = G.T @ Qc @ G
    g = -G.T @ Qc @ W_c
    A_rows: list[FloatArray] = []
    ub_rows: list[FloatArray] = []
    lb_rows: list[FloatArray] = []
    for i, spec in enumerate(specs):
        s = slice(6 * i, 6 * i + 6)
        Rb = block_rotation(R_WE[i])
        w = weights[i]
        qb, qi = task_weights(w, spec.Q_bal, spec.Q_int)
        Wb = (Rb * qb) @ Rb.T  # Rb diag(.) Rb^T
        Wi = (Rb * qi) @ Rb.T
        H[s, s] += Wb + Wi
        g[s] -= Wb @ F_bal_target[i] + Wi @ F_int_target[i]
        C, d = spec.rows()
        d = relax(d, spec.f_min, *contact_activation(w), force_slack, torque_slack)
        Ci = np.zeros((ROWS_PER_CONTACT, nx))
        Ci[:, s] = rows_in_world(C, R_WE[i])
        A_rows.append(Ci)
        ub_rows.append(d)
        lb_rows.append(np.full(ROWS_PER_CONTACT, -np.inf))
    blocks = {"contact": slice(0, ROWS_PER_CONTACT * n_ee)}
    if J is not None and tau_max is not None:
        ffv = np.zeros(nx) if ff is None else ff
        off = np.zeros(J.shape[1]) if tau_offset is None else tau_offset
        keep = np.isfinite(tau_max) & (tau_max > 0)
        base = J.T @ ffv + off  # tau = base - J^T F
        A_rows.append(-J.T[keep])
        lb_rows.append(-tau_max[keep] - base[keep])
        ub_rows.append(tau_max[keep] - base[keep])
        start = ROWS_PER_CONTACT * n_ee
        blocks["torque"] = slice(start, start + int(keep.sum()))
    H = 0.5 * (H + H.T)
    x_shift = G.T @ np.linalg.solve(G @ G.T, W_c)
    return QpData(
        H=H,
        g=g,
        A=np.vstack(A_rows),
        lb=np.concatenate(lb_rows),
        ub=np.concatenate(ub_rows),
        blocks=blocks,
        x_shift=x_shift,
    )


def residuals(
    G: FloatArray,
    W_c: FloatArray,
    F: FloatArray,
    R_WE: list[FloatArray],
    weights: FloatArray,
    F_int_target: FloatArray,
) -> tuple[float, float]:
    """(|delta_c|, |delta_int|): the CoM residual (29), and the interaction residual (28)
    over the local DoFs assigned to interaction (each scaled by its weight 1 - w)."""
    dc = G @ F - W_c
    di = 0.0
    for i, R in enumerate(R_WE):
        e = block_rotation(R.T) @ (F[6 * i : 6 * i + 6] - F_int_target[i])
        di += float(np.sum(((1.0 - weights[i]) * e) ** 2))
    return float(np.linalg.norm(dc)), float(np.sqrt(di))


def max_violation(qp: QpData, x: FloatArray) -> float:
    """Largest violation of lb <= A x <= ub (0 when feasible)."""
    Ax = qp.A @ x
    return float(max(0.0, np.max(Ax - qp.ub), np.max(qp.lb - Ax)))
