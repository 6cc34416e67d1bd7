"""QP back ends for the wrench distribution problem, behind one interface.

``osqp`` and ``clarabel`` use one persistent Drake MathematicalProgram per problem
size (built once; each tick updates the cost and constraint coefficients); ``daqp`` is
a dense dual active-set solver (the DAQP package), which solves these small dense QPs
exactly and fastest. All return the same :class:`QpSolution`; none raises on a failed
solve, they report it (``success`` False) and the caller decides the fallback.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from pydrake.solvers import (
    ClarabelSolver,
    MathematicalProgram,
    OsqpSolver,
    SolverOptions,
)

from .core.wrench_qp import QpData

BACKENDS = ("daqp", "osqp", "clarabel")


@dataclass
class QpSolution:
    x: np.ndarray
    success: bool
    iterations: int
    solve_time_s: float
    status: str


class WrenchQpSolver:
    """Solve ``min 1/2 x^T H x + g^T x  s.t.  lb <= A x <= ub`` repeatedly.

    Args:
        backend: "daqp", "osqp" or "clarabel".
        num_vars, num_rows: problem size (fixed per contact layout).
        osqp_eps: absolute and relative tolerance of OSQP. With warm starts and
            polishing, 1e-6 keeps the forces within 1 N of a tight reference on the
            recorded scenario QPs (see ``toro-balance bench``).
    """

    def __init__(self, backend: str, num_vars: int, num_rows: int, osqp_eps: float = 1e-6) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"unknown QP backend '{backend}' (choose from {', '.join(BACKENDS)})")
        self.backend = backend
        self.num_vars = num_vars
        self.num_rows = num_rows
        if backend == "daqp":
            import daqp

            self._daqp = daqp
            self._sense = np.zeros(num_rows, dtype=np.int32)
            return
        prog = MathematicalProgram()
        x = prog.NewContinuousVariables(num_vars, "F")
        self._cost = prog.AddQuadraticCost(np.eye(num_vars), np.zeros(num_vars), x, is_convex=True)
        self._con = prog.AddLinearConstraint(
            np.zeros((num_rows, num_vars)), -np.ones(num_rows), np.ones(num_rows), x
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
                ("polish", 1),
                ("max_iter", 20000),
                ("adaptive_rho", 1),
            ):
                self._options.SetOption(sid, name, value)
        else:
            self._solver = ClarabelSolver()

    def solve(self, qp: QpData, x0: np.ndarray | None = None) -> QpSolution:
        t0 = time.perf_counter()
        if self.backend == "daqp":
            lb = np.where(np.isfinite(qp.lb), qp.lb, -1e30)
            ub = np.where(np.isfinite(qp.ub), qp.ub, 1e30)
            sense = self._sense.copy()
            x, _, exitflag, info = self._daqp.solve(qp.H, qp.g, qp.A, ub, lb, sense)
            x = np.asarray(x, dtype=float)
            ok = exitflag >= 1 and bool(np.all(np.isfinite(x)))
            iters = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
            return QpSolution(x, ok, iters, time.perf_counter() - t0, f"daqp exitflag {exitflag}")
        self._cost.evaluator().UpdateCoefficients(qp.H, qp.g, 0.0, is_convex=True)
        self._con.evaluator().UpdateCoefficients(qp.A, qp.lb, qp.ub)
        guess = np.zeros(self.num_vars) if x0 is None else x0
        result = self._solver.Solve(self._prog, guess, self._options)
        x = result.get_x_val()
        ok = result.is_success() and bool(np.all(np.isfinite(x)))
        iters = 0
        if self.backend == "osqp":
            iters = int(result.get_solver_details().iter)
        else:
            iters = int(result.get_solver_details().iterations)
        return QpSolution(
            np.asarray(x, dtype=float),
            ok,
            iters,
            time.perf_counter() - t0,
            str(result.get_solution_result()),
        )
