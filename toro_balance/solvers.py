"""QP back ends for the wrench distribution problem, behind one interface.

``daqp`` (the default) is the DAQP package's dense dual active-set solver, which solves
these small dense QPs exactly; its workspace (``daqp.Model``) is set up once and
updated each tick, starting from the previous tick's active set. ``osqp`` and
``clarabel`` use one persistent Drake MathematicalProgram per problem size (built once;
each tick updates the cost and constraint coefficients). All take a
:class:`core.wrench_qp.QpData` and return the same :class:`QpSolution`; none raises on
a failed solve, they report it (``success`` False) and the caller decides the fallback.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import daqp
import numpy as np
from pydrake.solvers import (
    ClarabelSolver,
    MathematicalProgram,
    OsqpSolver,
    SolverOptions,
)

from .core.wrench_qp import QpData, shifted_qp, with_slack

BACKENDS = ("daqp", "osqp", "clarabel")
_DAQP_EQUALITY = 5  # DAQP's constraint sense: ACTIVE (1) + IMMUTABLE (4)


@dataclass(slots=True)
class QpSolution:
    """One solve: ``z`` the solver's solution in the shifted variables (wrenches, then
    the slack delta_c), ``shift`` the shift (:attr:`QpData.x_shift`); the wrenches and
    the slack in the original variables are computed when asked for."""

    z: np.ndarray
    shift: np.ndarray
    num_wrench: int
    success: bool
    iterations: int
    solve_time_s: float  # as the solver reports it
    backend: str
    code: int | str  # DAQP's exit flag, or the MathematicalProgram's result

    @property
    def y(self) -> np.ndarray:
        """The wrenches in the QP's shifted variables, x - QpData.x_shift (6 Psi,)."""
        return self.z[: self.num_wrench]

    @property
    def x(self) -> np.ndarray:
        """The wrenches F of the solution [N, N m] (6 Psi,)."""
        n = self.num_wrench
        return self.z[:n] + self.shift[:n]

    @property
    def delta_c(self) -> np.ndarray:
        """The CoM task's slack of (29) [N, N m] (6,)."""
        n = self.num_wrench
        return self.z[n:] + self.shift[n:]

    @property
    def status(self) -> str:
        return f"daqp exitflag {self.code}" if self.backend == "daqp" else str(self.code)


class WrenchQpSolver:
    """Solve ``min 1/2 x^T H x + g^T x  s.t.  lb <= A x <= ub`` repeatedly.

    Args:
        backend: "daqp", "osqp" or "clarabel".
        num_vars, num_rows: problem size (fixed per contact layout): the wrench
            variables (6 Psi; the QP has 6 more, delta_c) and the rows of A.
        osqp_eps: absolute and relative tolerance of OSQP. With warm starts, the
            pinned wrenches decoupled and the shifted variables of ``QpData``, 1e-5
            keeps the forces within 0.05 N of the exact active-set answer on recorded
            QPs of ``tracking`` (``toro-balance bench``).
    """

    def __init__(
        self,
        backend: str,
        num_vars: int,
        num_rows: int,
        osqp_eps: float = 1e-5,
        clarabel_tol: float = 1e-8,
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"unknown QP backend '{backend}' (choose from {', '.join(BACKENDS)})")
        self.backend = backend
        self.num_vars = num_vars
        self.num_rows = num_rows
        nz = num_vars + 6
        self._nz = nz
        if backend == "daqp":
            # The last 6 rows, (29), are equalities (DAQP: active and immutable).
            self._sense = np.zeros(num_rows, dtype=np.int32)
            self._sense[num_rows - 6 :] = _DAQP_EQUALITY
            self._model: daqp.Model | None = None
            return
        prog = MathematicalProgram()
        x = prog.NewContinuousVariables(nz, "z")
        self._cost = prog.AddQuadraticCost(np.eye(nz), np.zeros(nz), x, is_convex=True)
        self._con = prog.AddLinearConstraint(
            np.zeros((num_rows, nz)), -np.ones(num_rows), np.ones(num_rows), x
        )
        self._prog = prog
        self._x = x
        self._options = SolverOptions()
        if backend == "osqp":
            self._solver = OsqpSolver()
            sid = OsqpSolver.id()
            for name, value in (
                ("eps_abs", osqp_eps),
                ("eps_rel", osqp_eps),
                ("polishing", 0),  # (it only prints "not needed" here)
                ("max_iter", 200000),  # saturated pushes take up to ~1e5 (docs/balancer.md)
                ("adaptive_rho", 1),
            ):
                self._options.SetOption(sid, name, value)
        else:
            self._solver = ClarabelSolver()
            sid = ClarabelSolver.id()
            for name, value in (
                ("tol_gap_abs", clarabel_tol),
                ("tol_gap_rel", clarabel_tol),
                ("tol_feas", clarabel_tol),
            ):
                self._options.SetOption(sid, name, value)

    def solve(self, qp: QpData, x0: np.ndarray | None = None) -> QpSolution:
        """Solve ``qp``; ``x0`` is a warm start (used by OSQP)."""
        shift = np.zeros(self._nz) if qp.x_shift is None else qp.x_shift
        # Every back end solves the same problem: the pinned wrenches exact
        # (QpData.decoupled; a no-op when the tick's balance_qp already did it).
        d = qp.decoupled()
        if self.backend == "daqp":
            return self._solve_daqp(d, shift)
        g, lb, ub = d.shifted()
        self._cost.evaluator().UpdateCoefficients(d.H, g, 0.0, is_convex=True)
        self._con.evaluator().UpdateCoefficients(d.A, lb, ub)
        guess = np.zeros(self._nz)
        if x0 is not None:  # the last solution's wrenches, and their slack here
            guess = with_slack(d, x0) - shift
        result = self._solver.Solve(self._prog, guess, self._options)
        z = np.asarray(result.get_x_val(), dtype=float)
        ok = result.is_success() and bool(np.all(np.isfinite(z)))
        details = result.get_solver_details()
        iters = int(details.iter) if self.backend == "osqp" else int(details.iterations)
        return self._solution(
            z, shift, ok, iters, float(details.solve_time), result.get_solution_result()
        )

    def _solution(
        self, z: np.ndarray, shift: np.ndarray, ok: bool, iters: int, t: float, code: object
    ) -> QpSolution:
        return QpSolution(z, shift, self.num_vars, ok, iters, t, self.backend, code)  # type: ignore[arg-type]

    def _solve_daqp(self, qp: QpData, shift: np.ndarray) -> QpSolution:
        """DAQP on the QP in the shifted variables y = x - x_shift (bounds finite, +-1e30
        for none); x = y + x_shift. The workspace keeps the last active set as the warm
        start; after a failure the next solve starts cold. (DAQP copies the arrays it is
        given into its workspace.)"""
        g_s, lo, hi = (
            qp.dense if qp.dense is not None else shifted_qp(qp.H, qp.g, qp.A, qp.lb, qp.ub, shift)
        )
        model = self._model
        if model is None:
            model = daqp.Model()
            flag, _ = model.setup(qp.H, g_s, qp.A, hi, lo, self._sense)
            if flag < 0:
                zero = np.zeros(self._nz)
                return self._solution(zero, shift, False, 0, 0.0, flag)
            self._model = model
        else:
            model.update(H=qp.H, f=g_s, A=qp.A, bupper=hi, blower=lo)
        z, _, exitflag, info = model.solve()
        ok = exitflag >= 1 and math.isfinite((z + shift).sum())  # (beyond 1e308 fails too)
        if not ok:
            self._model = None
        return self._solution(
            z, shift, ok, info["iterations"], info["solve_time"] + info["setup_time"], exitflag
        )
