"""``toro-balance bench``: controller tick, QP back ends, real-time factors, scaling.

Wall-clock figures on the machine it runs on; the README reports one run and how to
reproduce it. Nothing here is asserted by the tests except that it runs and the JSON is
complete.
"""

from __future__ import annotations

import os
import platform
import resource
import time
from typing import Any

import numpy as np
from pydrake.systems.analysis import Simulator

from . import allocator, kernel
from .config import load_scenario
from .core.wrench_qp import max_violation
from .diagram import build_diagram
from .resources import scenario_path
from .solvers import BACKENDS, WrenchQpSolver


def _pct(x: list[float]) -> dict[str, float]:
    a = np.asarray(x) * 1e6
    return {
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


def _instrumented_run(
    name: str, duration: float, overrides: list[str] | None = None, record: bool = False
):
    scenario = load_scenario(scenario_path(name), (overrides or []) + [f"duration={duration}"])
    st = build_diagram(scenario)
    alg = st.balancer.algorithm
    if record:
        alg.qp_recorder = []
    st.balancer.tick_recorder = []
    if st.estimator is not None:
        st.estimator.update_recorder = []
    sim = Simulator(st.diagram)
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(duration)
    wall = time.perf_counter() - t0
    rec = st.balancer.tick_recorder[1:]  # skip the initialization tick
    # The estimator's recapture event runs once per tick beside the balancer's update:
    # its time is added to the tick (both at 1 kHz; aligned from the last tick).
    events = st.estimator.update_recorder if st.estimator is not None else []
    n = min(len(rec), len(events)) if events else len(rec)
    rec = rec[len(rec) - n :]
    extra = events[len(events) - n :] if events else [0.0] * n
    ticks = [r[0] + e for r, e in zip(rec, extra, strict=True)]
    stages = {k: [r[1][k] for r in rec] for k in rec[0][1]}
    stages["estimator_update"] = list(extra)
    stages["estimator"] = [s + e for s, e in zip(stages["estimator"], extra, strict=True)]
    return st, ticks, stages, wall, alg.qp_recorder


def _tick_summary(ticks: list[float], stages: dict[str, list[float]]) -> dict[str, Any]:
    """p50/p99/max of the tick and the p50 of each stage; ``other`` is the rest of the
    tick (the balancer system's own bookkeeping and the planner's outputs)."""
    t = np.asarray(ticks)
    parts = ("estimator", "plant_queries", "qp_assembly", "qp_solve", "torque_mapping")
    rest = t - sum(np.asarray(stages[k]) for k in parts)
    breakdown = {k: _pct(stages[k])["p50"] for k in parts}
    breakdown["other"] = _pct(list(rest))["p50"]
    return {
        **_pct(ticks),
        "ticks": len(ticks),
        "breakdown": breakdown,
        "sensors_excluded_p50": _pct(stages["sensors_excluded"])["p50"],
        "estimator_update_p50": _pct(stages["estimator_update"])["p50"],
    }


def _isolated_tick_p50(st: Any, n: int) -> dict[str, float]:
    """Estimator + balancer evaluated repeatedly on the last context of a run, without
    the simulator stepping in between (warm caches): what the arithmetic costs."""
    from pydrake.systems.framework import BasicVector

    root = st.diagram.CreateDefaultContext()
    sim = Simulator(st.diagram, root)
    sim.Initialize()
    sim.AdvanceTo(0.05)
    bal, est = st.balancer, st.estimator
    bctx = bal.GetMyContextFromRoot(root)
    disc = bal.AllocateDiscreteVariables()
    ectx = est.GetMyContextFromRoot(root)
    edisc = est.AllocateDiscreteVariables()
    out = BasicVector(est.GetOutputPort("estimated_state").size())
    calc = est._calc if est.kernel == "numpy" else est._calc_native
    res = {}
    for name, fn in (
        ("estimator", lambda: (est._recapture(ectx, edisc), calc(ectx, out))),
        ("balancer", lambda: bal._update(bctx, disc)),
    ):
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        res[name] = _pct(times[n // 10 :])["p50"]
    res["total"] = res["estimator"] + res["balancer"]
    return res


def bench(quick: bool = False) -> dict[str, Any]:
    """Run every benchmark; ``quick`` shortens them (for the test suite)."""
    out: dict[str, Any] = {
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            **allocator.describe(),
        },
    }
    out["kernel"] = kernel.status()
    # 1. Controller tick (estimator + balancer incl. the QP, without the simulated
    # sensors' time) while standing; with the compiled kernel (when built) and numpy.
    n_ticks = 500 if quick else 5000
    st, ticks, stages, wall, _ = _instrumented_run("stand", n_ticks / 1000.0)
    out["controller_tick_us"] = _tick_summary(ticks, stages)
    out["controller_tick_us"]["kernel"] = st.balancer.algorithm.kernel
    out["controller_tick_isolated_us"] = _isolated_tick_p50(st, 300 if quick else 3000)
    numpy_kernel = ["controller.balancer.kernel=numpy", "estimator.kernel=numpy"]
    st_np, ticks_np, stages_np, _, _ = _instrumented_run("stand", n_ticks / 1000.0, numpy_kernel)
    out["controller_tick_numpy_us"] = _tick_summary(ticks_np, stages_np)
    out["controller_tick_numpy_isolated_us"] = _isolated_tick_p50(st_np, 300 if quick else 3000)

    # 2. The QP alone, on QPs recorded from box_lift and tracking.
    qps = []
    per = 150 if quick else 1100
    for name in ("box_lift", "tracking"):
        _, _, _, _, rec = _instrumented_run(name, per / 1000.0, record=True)
        qps += rec
    ref = WrenchQpSolver("clarabel", qps[0].A.shape[1], qps[0].A.shape[0])
    refs = [ref.solve(q).x for q in qps]
    out["qp"] = {
        "instances": len(qps),
        "reference": "clarabel, static regularization 1e-12, tolerances 1e-12",
    }
    for backend in BACKENDS:
        solver = WrenchQpSolver(backend, qps[0].A.shape[1], qps[0].A.shape[0])
        times, errs, viols, x0 = [], [], [], None
        for q, r in zip(qps, refs, strict=True):
            sol = solver.solve(q, x0)
            x0 = sol.x
            times.append(sol.solve_time_s)
            errs.append(float(np.max(np.abs((sol.x - r).reshape(-1, 6)[:, 0:3]))))
            viols.append(max_violation(q, sol.x))
        p = _pct(times)
        out["qp"][backend] = {
            "p50_us": p["p50"],
            "p99_us": p["p99"],
            "max_error_N": max(errs),
            "max_violation_N": max(viols),
        }

    # 3. Closed-loop real-time factors: the median of three interleaved runs (one with
    # quick) of 5 s each from t = 0 (the machine's speed drifts within minutes here).
    # stand_joint_pd (the plant holding TORO with its own joint PD: no Python in the
    # control loop) is the yardstick of the machine's speed during these runs.
    dur = 1.0 if quick else 5.0
    runs: dict[str, list[float]] = {"stand": [], "tracking": [], "stand_joint_pd": []}
    log_rate = 0.0
    for _ in range(1 if quick else 3):
        for name, factors in runs.items():
            scenario = load_scenario(scenario_path(name), [f"duration={dur}"])
            station = build_diagram(scenario)
            sim = Simulator(station.diagram)
            sim.Initialize()
            t0 = time.perf_counter()
            sim.AdvanceTo(dur)
            factors.append(dur / (time.perf_counter() - t0))
            if name == "stand":
                log_rate = _log_MB(station, sim.get_context()) / dur
    med = {name: float(np.median(f)) for name, f in runs.items()}
    out["real_time_factor"] = {"stand": med["stand"], "tracking": med["tracking"]}
    out["real_time_factor_runs"] = runs
    out["baseline"] = {
        "stand_joint_pd_real_time_factor": med["stand_joint_pd"],
        # Wall time of stand over that of the baseline, run by run (machine-independent
        # to first order: what the controller, its sensors and estimator add).
        "stand_wall_over_baseline": float(
            np.median([b / s for s, b in zip(runs["stand"], runs["stand_joint_pd"], strict=True)])
        ),
    }

    # 4. Tick against the number of balancing end effectors (synthetic robot).
    # Three interleaved rounds, the median of each count (single runs scattered by up to
    # 1.6x here), after a warm-up (the first synthetic diagram pays one-time costs).
    out["scaling"] = {"contacts": {}}
    _legged_tick_p50(2, 100)
    counts, n = (2, 4, 6, 8), 200 if quick else 1000
    rounds = [[_legged_tick_p50(legs, n) for legs in counts] for _ in range(3)]
    for i, legs in enumerate(counts):
        out["scaling"]["contacts"][str(legs)] = float(np.median([r[i] for r in rounds]))
    # Peak resident memory of the whole benchmark process (Linux reports KiB), and what
    # a running stand's logs add per simulated second (its loggers keep every sample).
    out["memory"] = {
        "peak_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "stand_logs_MB_per_simulated_s": log_rate,
    }
    return out


def _log_MB(station: Any, root: Any) -> float:
    """The samples and sample times the station's loggers hold [MB]."""
    total = 0
    for logger in station.loggers.values():
        log = logger.FindLog(root)
        total += log.num_samples() * (logger.get_input_port().size() + 1) * 8
    return total / 2**20


def _legged_tick_p50(num_legs: int, n_ticks: int) -> float:
    from .synthetic import build_legged_diagram

    diagram, _, ports = build_legged_diagram(num_legs)
    sim = Simulator(diagram)
    ports.balancer.tick_recorder = []
    sim.AdvanceTo(n_ticks * 0.001)
    ticks = [r[0] for r in ports.balancer.tick_recorder[5:]]
    return float(np.percentile(np.asarray(ticks) * 1e6, 50))


def main(quick: bool = False) -> dict[str, Any]:
    """Run every benchmark and print the figures; returns them (``--json`` writes them)."""
    result = bench(quick)
    print(f"kernel: {result['kernel']}")
    for key, label in (("controller_tick_us", "kernel"), ("controller_tick_numpy_us", "numpy")):
        tick = result[key]
        iso = result[key.replace("_us", "_isolated_us")]
        print(
            f"controller tick ({label}): p50 {tick['p50']:.0f} us, p99 {tick['p99']:.0f} us, "
            f"max {tick['max']:.0f} us ({tick['ticks']} ticks); breakdown p50 "
            + ", ".join(f"{k} {v:.0f} us" for k, v in tick["breakdown"].items())
            + f" (estimator's recapture event {tick['estimator_update_p50']:.0f} us of it)"
            + f"; sensors (excluded) {tick['sensors_excluded_p50']:.0f} us; "
            f"isolated (no simulator between ticks) {iso['total']:.0f} us"
        )
    for b in BACKENDS:
        q = result["qp"][b]
        print(
            f"QP {b:8s}: p50 {q['p50_us']:.0f} us, p99 {q['p99_us']:.0f} us, max error {q['max_error_N']:.3g} N, "
            f"max violation {q['max_violation_N']:.3g} N ({result['qp']['instances']} QPs)"
        )
    runs = result["real_time_factor_runs"]
    print(
        "real-time factor (median of the runs): "
        + ", ".join(
            f"{k} {v:.2f}x ({' / '.join(f'{r:.2f}' for r in runs[k])})"
            for k, v in result["real_time_factor"].items()
        )
    )
    base = result["baseline"]
    print(
        f"baseline stand_joint_pd {base['stand_joint_pd_real_time_factor']:.2f}x; stand's wall "
        f"time / the baseline's: {base['stand_wall_over_baseline']:.2f}"
    )
    m = result["machine"]
    print(
        f"allocator: {m['allocator']}"
        + (f" {m['version']}" if m["version"] else "")
        + f"; peak resident memory {result['memory']['peak_rss_MB']:.0f} MB; a running "
        f"stand's logs take {result['memory']['stand_logs_MB_per_simulated_s']:.2f} MB per "
        "simulated second"
    )
    print(
        "tick p50 vs balancing contacts: "
        + ", ".join(f"{k}: {v:.0f} us" for k, v in result["scaling"]["contacts"].items())
    )
    return result
