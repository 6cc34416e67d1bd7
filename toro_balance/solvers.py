"""QP back ends for the wrench distribution problem, behind one interface.

``osqp`` and ``clarabel`` use one persistent Drake MathematicalProgram per problem
size (built once; each tick updates the cost and constraint coefficients); ``native``
(the compiled kernel's dual active-set solver, :class:`kernel.DenseQp`) and ``daqp``
(the DAQP package) are dense dual active-set solvers, which solve these small dense
QPs exactly and fastest. ``native`` falls back to DAQP for a QP it reports as failed,
and entirely when the kernel is not built. All return the same :class:`QpSolution`;
none raises on a failed solve, they report it (``success`` False) and the caller
decides the fallback.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydrake.solvers import (
    ClarabelSolver,
    MathematicalProgram,
    OsqpSolver,
    SolverOptions,
)

from . import kernel
from .core.wrench_qp import QpData

BACKENDS = ("native", "daqp", "osqp", "clarabel")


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
        backend: "native", "daqp", "osqp" or "clarabel".
        num_vars, num_rows: problem size (fixed per contact layout).
        osqp_eps: absolute and relative tolerance of OSQP. With warm starts, the
            pinned wrenches decoupled and the shifted variables of ``QpData``, 1e-5
            keeps the forces within 0.05 N of the exact active-set answer on recorded
            QPs of ``tracking`` (1000-2500 ADMM iterations, ~3 ms per solve; 1e-6:
            0.01 N in ~10 ms; ``bench``).
    """

    def __init__(self, backend: str, num_vars: int, num_rows: int, osqp_eps: float = 1e-5) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"unknown QP backend '{backend}' (choose from {', '.join(BACKENDS)})")
        self.num_vars = num_vars
        self.num_rows = num_rows
        self._dense: kernel.DenseQp | None = None
        if backend == "native":
            if kernel.available():
                self._dense = kernel.DenseQp(num_vars, num_rows)
            else:  # the documented fallback: DAQP's dual active-set solver
                backend = "daqp"
        self.backend = backend
        if backend in ("native", "daqp"):
            # DAQP also takes over a QP the compiled solver reports as failed.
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
                ("polishing", 0),  # (it only prints "not needed" here)
                ("max_iter", 20000),
                ("adaptive_rho", 1),
            ):
                self._options.SetOption(sid, name, value)
        else:
            # Clarabel's default static regularization (1e-8) perturbs this QP, whose
            # Hessian spans Q_c = 1e6 to Q_bal = 1e-3, by tens of newtons; 1e-12 and tight
            # tolerances make it agree with the active-set solution to 1e-3 N.
            self._solver = ClarabelSolver()
            sid = ClarabelSolver.id()
            for name, value in (
                ("static_regularization_constant", 1e-12),
                ("tol_gap_abs", 1e-12),
                ("tol_gap_rel", 1e-12),
                ("tol_feas", 1e-12),
            ):
                self._options.SetOption(sid, name, value)

    def solve_arrays(
        self,
        H: np.ndarray,
        g_s: np.ndarray,
        A: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        x_shift: np.ndarray,
        x0: np.ndarray | None,
        make_qp: Callable[[], QpData],
    ) -> QpSolution:
        """Solve a QP given already in shifted form (the compiled kernel's output: g_s,
        lo, hi of ``QpData.shifted``, infinite bounds as +-1e30). DAQP takes the arrays
        as they are; the other back ends get ``make_qp()``."""
        if self.backend == "native":
            t0 = time.perf_counter()
            dense = self.native_qp(H, g_s, A, lo, hi)  # the kernel's buffers: bound once
            assert dense is not None
            status, iters = dense.solve_bound()
            return self.native_result(status, iters, x_shift, t0, (H, g_s, A, lo, hi))
        if self.backend != "daqp":
            return self.solve(make_qp(), x0)
        return self._solve_daqp(H, g_s, A, lo, hi, x_shift, time.perf_counter())

    def native_qp(
        self, H: np.ndarray, g_s: np.ndarray, A: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> kernel.DenseQp | None:
        """For the ``native`` back end, the compiled solver bound to these arrays (the
        kernel's buffers, in the shifted form of :meth:`solve_arrays`), to run as a step
        of a kernel program; None for another back end."""
        if self.backend != "native" or self._dense is None:
            return None
        if self._dense.bound_to is not H:
            self._dense.use_buffers(H, g_s, A, lo, hi)
        return self._dense

    def native_result(
        self,
        status: int,
        iters: int,
        x_shift: np.ndarray,
        t0: float,
        arrays: tuple[np.ndarray, ...],
    ) -> QpSolution:
        """The compiled solver's answer after it ran (status, iterations) on ``arrays``
        (H, g_s, A, lo, hi; e.g. as a step of a kernel program, :meth:`native_qp`), or
        DAQP's on the same QP when it failed or its x is not finite."""
        assert self._dense is not None
        x = self._dense.x + x_shift
        if status == 0 and math.isfinite(x.sum()):
            return QpSolution(x, True, iters, time.perf_counter() - t0, "optimal")
        H, g_s, A, lo, hi = arrays
        lo, hi = np.clip(lo, -1e30, 1e30), np.clip(hi, -1e30, 1e30)  # (DAQP: finite bounds)
        sol = self._solve_daqp(H, g_s, A, lo, hi, x_shift, t0)
        sol.status = f"native: {kernel.DenseQp.STATUS.get(status, status)}; {sol.status}"
        return sol

    def _solve_daqp(
        self,
        H: np.ndarray,
        g_s: np.ndarray,
        A: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        x_shift: np.ndarray,
        t0: float,
    ) -> QpSolution:
        """DAQP on the shifted QP (bounds finite, +-1e30 for none); x = y + x_shift."""
        y, _, exitflag, info = self._daqp.solve(H, g_s, A, hi, lo, self._sense.copy())
        x = np.asarray(y, dtype=float) + x_shift
        ok = exitflag >= 1 and math.isfinite(x.sum())  # (a sum beyond 1e308 fails too)
        iters = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
        return QpSolution(x, ok, iters, time.perf_counter() - t0, f"daqp exitflag {exitflag}")

    def solve(self, qp: QpData, x0: np.ndarray | None = None) -> QpSolution:
        """Solve ``qp``; ``x0`` is a warm start (used by OSQP)."""
        t0 = time.perf_counter()
        shift = np.zeros(self.num_vars) if qp.x_shift is None else qp.x_shift
        if self.backend in ("native", "daqp"):
            g, lb, ub = qp.shifted()
            if self.backend == "native":  # (it clips infinite bounds to +-1e30 itself)
                assert self._dense is not None
                _, status, iters = self._dense.solve(qp.H, g, qp.A, lb, ub)
                return self.native_result(status, iters, shift, t0, (qp.H, g, qp.A, lb, ub))
            lo = np.where(np.isfinite(lb), lb, -1e30)
            hi = np.where(np.isfinite(ub), ub, 1e30)
            return self._solve_daqp(qp.H, g, qp.A, lo, hi, shift, t0)
        # The iterative back ends take the pinned wrenches as exact (QpData.decoupled):
        # their tolerances scale with the largest terms, and the free end effectors'
        # weight would leave tens of newtons in them. (The shift holds the pins.)
        d = qp.decoupled()
        g, lb, ub = d.shifted()
        self._cost.evaluator().UpdateCoefficients(d.H, g, 0.0, is_convex=True)
        self._con.evaluator().UpdateCoefficients(d.A, lb, ub)
        guess = np.zeros(self.num_vars) if x0 is None else x0 - shift
        result = self._solver.Solve(self._prog, guess, self._options)
        x = np.asarray(result.get_x_val(), dtype=float) + shift
        ok = result.is_success() and bool(np.all(np.isfinite(x)))
        details = result.get_solver_details()
        iters = int(details.iter) if self.backend == "osqp" else int(details.iterations)
        return QpSolution(x, ok, iters, time.perf_counter() - t0, str(result.get_solution_result()))
