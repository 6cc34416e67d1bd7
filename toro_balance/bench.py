"""``toro-balance bench``: controller tick, QP back ends, real-time factors, scaling,
start-up.

Wall-clock figures on the machine it runs on; docs/performance.md reports one run and how to
reproduce it. Nothing here is asserted by the tests except that it runs and the JSON is
complete. The systems carry no timing code of their own (the balancer's
``tick_time_s`` diagnostic aside): the bench times them from outside, by wrapping their
methods while it builds and runs a diagram (:class:`_Probe`).
"""

from __future__ import annotations

import copy
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
from pydrake.systems.analysis import Simulator

from . import balancing, compiled, robot
from .config import load_scenario
from .core.wrench_qp import max_violation
from .diagram import build_diagram
from .resources import scenario_path
from .robot import RobotModel
from .solvers import BACKENDS, WrenchQpSolver
from .systems.balancer import MultiContactBalancer
from .systems.estimator import BaseStateEstimator
from .systems.sensors import AnkleForceTorque, ContactLoadSensor, Imu, JointEncoders

# The tick's stages: (owner, attribute, stage). Sensors are evaluated inside the
# estimator's output, which the balancer's update evaluates.
_STAGES: tuple[tuple[Any, str, str], ...] = (
    (Imu, "_calc", "sensors"),
    (JointEncoders, "_calc", "sensors"),
    (AnkleForceTorque, "_calc", "sensors"),
    (ContactLoadSensor, "_calc", "sensors"),
    (BaseStateEstimator, "_calc", "estimator_output"),
    (BaseStateEstimator, "_recapture", "estimator_update"),
    (RobotModel, "_drake_pass", "kinematics_pass"),
    (robot, "base_to_world_into", "base_rotation"),
    (RobotModel, "feedforward", "feedforward"),
    (balancing, "balance_qp", "qp_assembly"),
    (WrenchQpSolver, "solve", "qp_solve"),
    (balancing, "balance_torques", "torque_mapping"),
)


class _Probe:
    """Accumulated wall time per stage, from wrappers put around methods and functions
    (``with probe.installed(): build and run``), and one record per balancer update:
    (update time, {stage: time within it}). A wrapper costs ~0.3 us per call."""

    def __init__(self, record_qps: bool = False) -> None:
        self.total: dict[str, float] = defaultdict(float)
        self.ticks: list[tuple[float, dict[str, float]]] = []
        self.qps: list[Any] | None = [] if record_qps else None

    def _timed(self, fn: Callable[..., Any], stage: str) -> Callable[..., Any]:
        total, qps = self.total, self.qps

        def timed(*args: Any, **kwargs: Any) -> Any:
            if qps is not None and stage == "qp_solve":
                qps.append(copy.deepcopy(args[1]))  # (the tick's QpData is its workspace)
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                total[stage] += time.perf_counter() - t0

        return timed

    def _tick(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        total, ticks = self.total, self.ticks

        def timed(*args: Any, **kwargs: Any) -> Any:
            before = dict(total)
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                ticks.append((time.perf_counter() - t0, before))

        return timed

    def steps(self) -> list[tuple[float, dict[str, float]]]:
        """Per balancer update: (its wall time, each stage's time over its whole step,
        from this update's start to the next one's). A step holds one update and one
        recapture event of the estimator, which may run before or after the update; the
        sensors run inside both. The last update (no next one) is left out."""
        out = []
        for (dt, before), (_, after) in zip(self.ticks, self.ticks[1:], strict=False):
            out.append((dt, {k: v - before.get(k, 0.0) for k, v in after.items()}))
        return out

    @contextmanager
    def installed(self) -> Iterator[_Probe]:
        saved = [(owner, name, getattr(owner, name)) for owner, name, _ in _STAGES]
        saved.append((MultiContactBalancer, "_update", MultiContactBalancer._update))
        try:
            for owner, name, stage in _STAGES:
                setattr(owner, name, self._timed(getattr(owner, name), stage))
            MultiContactBalancer._update = self._tick(MultiContactBalancer._update)
            yield self
        finally:
            for owner, name, orig in saved:
                setattr(owner, name, orig)


# A 1 kHz loop's deadline [us].
DEADLINE_US = 1000.0


def _pct(x: list[float]) -> dict[str, float]:
    """p50, p99, p99.9 and max [us] of the times ``x`` [s], and the share of them over
    the 1 kHz deadline (``over_1ms``, a fraction)."""
    a = np.asarray(x) * 1e6
    return {
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "p99.9": float(np.percentile(a, 99.9)),
        "max": float(a.max()),
        "over_1ms": float(np.count_nonzero(a > DEADLINE_US)) / a.size,
    }


class SimulationFailed(Exception):
    """A benchmark's simulation failed (Drake raised, e.g. SAP on a NaN or a hydroelastic
    pair without its geometry): the message names the scenario, the time and Drake's
    first sentence."""


def _advance(sim: Simulator, t: float, name: str) -> None:
    """``sim.AdvanceTo(t)``, a failure raised as :class:`SimulationFailed`."""
    try:
        sim.AdvanceTo(t)
    except RuntimeError as e:
        from .analysis import _first_sentence  # noqa: PLC0415

        now = sim.get_context().get_time()
        raise SimulationFailed(
            f"bench: the simulation of {name} failed at t = {now:.4g} s: {_first_sentence(e)}"
        ) from None


def _instrumented_run(
    name: str, duration: float, overrides: list[str] | None = None, record: bool = False
) -> tuple[Any, list[float], dict[str, list[float]], float, list[Any] | None]:
    """Run a scenario with the probe installed: (station, controller ticks [s], per-tick
    stages [s], wall time [s], the QPs solved when ``record``). A controller tick is the
    balancer's update and the estimator's recapture event of the same step, without the
    simulated sensors' time (a real robot's sensors cost the controller nothing)."""
    scenario = load_scenario(scenario_path(name), (overrides or []) + [f"duration={duration}"])
    probe = _Probe(record_qps=record)
    with probe.installed():
        st = build_diagram(scenario)
        sim = Simulator(st.diagram)
        sim.Initialize()
        probe.ticks.clear()  # (the initialization tick)
        t0 = time.perf_counter()
        _advance(sim, duration, name)
        wall = time.perf_counter() - t0
    ticks, stages = [], defaultdict(list)
    for dt, parts in probe.steps():
        sensors = parts.get("sensors", 0.0)
        ticks.append(dt - sensors + parts.get("estimator_update", 0.0))
        for k in ("feedforward", "qp_assembly", "qp_solve", "torque_mapping"):
            stages[k].append(parts.get(k, 0.0))
        # The tick's one Drake pass runs inside the estimator's output (the balancer's
        # query at the same joint positions reuses it): counted as the plant queries.
        drake = parts.get("kinematics_pass", 0.0)
        stages["plant_queries"].append(drake + parts.get("base_rotation", 0.0))
        stages["estimator"].append(
            parts.get("estimator_output", 0.0)
            - sensors
            - drake
            + parts.get("estimator_update", 0.0)
        )
        stages["sensors_excluded"].append(sensors)
        stages["estimator_update"].append(parts.get("estimator_update", 0.0))
    return st, ticks, dict(stages), wall, probe.qps


_PARTS = ("estimator", "plant_queries", "feedforward", "qp_assembly", "qp_solve", "torque_mapping")


def _tick_summary(ticks: list[float], stages: dict[str, list[float]]) -> dict[str, Any]:
    """p50/p99/max of the tick and the p50 of each stage; ``other`` is the rest of the
    tick (the balancer system's own bookkeeping and the planner's outputs)."""
    t = np.asarray(ticks)
    rest = t - sum(np.asarray(stages[k]) for k in _PARTS)
    breakdown = {k: _pct(stages[k])["p50"] for k in _PARTS}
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
    res = {}
    for name, fn in (
        ("estimator", lambda: (est._recapture(ectx, edisc), est._calc(ectx, out))),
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


def _startup() -> dict[str, float]:
    """Wall time of ``toro-balance run stand --duration 0.01`` in a fresh process with an
    empty compile cache (numba compiles ``core``) and again with that cache filled."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        cmd = [sys.executable, "-m", "toro_balance.cli", "run", "stand", "--duration", "0.01"]
        for key in ("first_run_s", "cached_run_s"):
            t0 = time.perf_counter()
            subprocess.run(cmd, env=env, check=True, capture_output=True, timeout=900)
            out[key] = time.perf_counter() - t0
    return out


def _machine() -> dict[str, Any]:
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
    }


_PUSH = (
    "disturbances.pushes=[{body: pelvis, start_time: 1.0, duration: 0.05, force_W: [0, 400, 0]}]"
)
# The reference of each back end: another method at a tight tolerance.
_REFERENCE = {"daqp": "clarabel", "osqp": "clarabel", "clarabel": "daqp"}


def qp_accuracy(sets: dict[str, list[Any]]) -> dict[str, Any]:
    """Per back end and set of recorded QPs: solve time (as the tick calls it) and the
    largest error of the forces [N] and moments [N m] against a reference solved by a
    different method (active set against interior point) at a tight tolerance (Clarabel
    1e-12, DAQP exact); a QP whose reference failed is left out and counted."""
    q0 = next(q for qs in sets.values() for q in qs)
    nv, nr = q0.num_wrench, q0.A.shape[0]
    tight = {
        "clarabel": WrenchQpSolver("clarabel", nv, nr, clarabel_tol=1e-12),
        "daqp": WrenchQpSolver("daqp", nv, nr),
    }
    out: dict[str, Any] = {
        "instances": {k: len(v) for k, v in sets.items()},
        "reference": {
            b: f"{r} ({'tolerances 1e-12' if r == 'clarabel' else 'exact active set'})"
            for b, r in _REFERENCE.items()
        },
    }
    refs = {
        method: {k: [solver.solve(q) for q in qs] for k, qs in sets.items()}
        for method, solver in tight.items()
    }
    for backend in BACKENDS:
        res: dict[str, Any] = {}
        for key, qs in sets.items():
            solver = WrenchQpSolver(backend, nv, nr)
            times, own, ef, em, viols, fails, skipped, x0 = [], [], [], [], [], 0, 0, None
            for q, r in zip(qs, refs[_REFERENCE[backend]][key], strict=True):
                t0 = time.perf_counter()  # (the call as the tick makes it: wrapping included)
                sol = solver.solve(q, x0)
                times.append(time.perf_counter() - t0)
                own.append(sol.solve_time_s)
                if not sol.success:
                    fails += 1
                    x0 = None
                    continue
                x0 = sol.x
                if not r.success:
                    skipped += 1
                    continue
                d = (sol.x - r.x).reshape(-1, 6)
                ef.append(float(np.abs(d[:, 0:3]).max()))
                em.append(float(np.abs(d[:, 3:6]).max()))
                viols.append(max_violation(q, sol.x))
            p = _pct(times) if times else {"p50": None, "p99": None}
            res[key] = {
                "p50_us": p["p50"],
                "p99_us": p["p99"],
                # the solver's own reported time: the rest of p50_us is the wrapping
                # (Drake's MathematicalProgram, per-solve setup, the Python calls)
                "solver_reported_p50_us": float(np.median(own)) * 1e6 if own else None,
                "failures": fails,
                "reference_failures": skipped,
                "max_force_error_N": max(ef) if ef else None,
                "max_moment_error_Nm": max(em) if em else None,
                "max_violation": max(viols) if viols else None,
            }
        out[backend] = res
    return out


def bench(quick: bool = False) -> dict[str, Any]:
    """Run every benchmark; ``quick`` shortens them (for the test suite)."""
    out: dict[str, Any] = {"machine": _machine()}
    out["compiled"] = compiled.status()
    # 1. Controller tick (estimator + balancer incl. the QP, without the simulated
    # sensors' time) while standing.
    n_ticks = 500 if quick else 5000
    st, ticks, stages, wall, _ = _instrumented_run("stand", n_ticks / 1000.0)
    out["controller_tick_us"] = _tick_summary(ticks, stages)
    out["controller_tick_isolated_us"] = _isolated_tick_p50(st, 300 if quick else 3000)

    # 2. The QP alone, on QPs recorded from box_lift and tracking (nominal) and from
    # stand during a 20 N s push (saturated: the CoPs at their edges, delta_c != 0).
    per = 150 if quick else 1100
    sets: dict[str, list[Any]] = {"nominal": [], "saturated": []}
    for name in ("box_lift", "tracking"):
        _, _, _, _, rec = _instrumented_run(name, per / 1000.0, record=True)
        sets["nominal"] += rec or []
    _, _, _, _, rec = _instrumented_run("stand", 1.3, [_PUSH], record=True)
    sets["saturated"] = (rec or [])[1000 : 1000 + (100 if quick else 300)]
    out["qp"] = qp_accuracy(sets)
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
    # 5. Start-up: the first run after an install compiles core; later ones load it.
    out["startup"] = _startup()
    return out


def _log_MB(station: Any, root: Any) -> float:
    """The samples and sample times the station's loggers hold [MB]."""
    total = 0
    for logger in station.loggers.values():
        log = logger.FindLog(root)
        total += log.num_samples() * (logger.get_input_port().size() + 1) * 8
    return total / 2**20


def _legged_tick_p50(num_legs: int, n_ticks: int) -> float:
    from .testing.synthetic import build_legged_diagram

    probe = _Probe()
    with probe.installed():
        diagram, _, _ = build_legged_diagram(num_legs)
        sim = Simulator(diagram)
        sim.AdvanceTo(n_ticks * 0.001)
    ticks = [t for t, _ in probe.steps()[5:]]
    return float(np.percentile(np.asarray(ticks) * 1e6, 50))


def bench_scenario(
    scenario: str, quick: bool = False, overrides: list[str] | None = None
) -> dict[str, Any]:
    """The controller tick and the real-time factor of any scenario (a robot described
    in its ``robot`` section included; ``overrides`` as ``--set``), against the same
    robot held by the plant's joint PD (``controller.type=joint_pd``) in interleaved
    runs. A scenario without the balancer in the loop (``controller.type=joint_pd``) has
    no controller tick (``controller_tick_us`` None) and is its own baseline."""
    overrides = list(overrides or [])
    kind = load_scenario(scenario_path(scenario), overrides).controller.type
    out: dict[str, Any] = {
        "scenario": scenario,
        "controller": kind,
        "machine": _machine(),
        "compiled": compiled.status(),
    }
    n_ticks = 500 if quick else 5000
    out["controller_tick_us"] = None
    if kind == "balancer":
        _, ticks, stages, _, _ = _instrumented_run(scenario, n_ticks / 1000.0, overrides)
        out["controller_tick_us"] = _tick_summary(ticks, stages)
    dur = 1.0 if quick else 5.0
    runs: dict[str, list[float]] = {kind: [], "joint_pd": []}  # (one entry for joint_pd)
    for _ in range(1 if quick else 3):
        for k, factors in runs.items():
            sc = load_scenario(
                scenario_path(scenario), overrides + [f"duration={dur}", f"controller.type={k}"]
            )
            station = build_diagram(sc)
            sim = Simulator(station.diagram)
            sim.Initialize()
            t0 = time.perf_counter()
            _advance(sim, dur, scenario)
            factors.append(dur / (time.perf_counter() - t0))
    out["real_time_factor_runs"] = runs
    out["real_time_factor"] = float(np.median(runs[kind]))
    out["baseline"] = {
        "joint_pd_real_time_factor": float(np.median(runs["joint_pd"])),
        "wall_over_baseline": float(
            np.median([b / s for s, b in zip(runs[kind], runs["joint_pd"], strict=True)])
        ),
    }
    return out


def _tick_line(tick: dict[str, Any] | None) -> str:
    if tick is None:
        return "no controller tick (the balancer is not in the loop)"
    return (
        f"tick p50 {tick['p50']:.0f} us, p99 {tick['p99']:.0f} us, p99.9 "
        f"{tick['p99.9']:.0f} us, max {tick['max']:.0f} us, "
        f"{100.0 * tick['over_1ms']:.2f} % over 1 ms "
        f"({tick['ticks']} ticks); breakdown p50 "
        + ", ".join(f"{k} {v:.0f} us" for k, v in tick["breakdown"].items())
    )


def main(
    quick: bool = False, scenario: str | None = None, overrides: list[str] | None = None
) -> dict[str, Any]:
    """Run every benchmark (or, with ``scenario``, that scenario's tick and real-time
    factor, ``overrides`` applied) and print the figures; returns them (``--json``
    writes them)."""
    if scenario is not None:
        result = bench_scenario(scenario, quick, overrides)
        tick = result["controller_tick_us"]
        base = result["baseline"]
        print(
            f"{scenario}: {_tick_line(tick)}; real-time factor {result['real_time_factor']:.2f}x, the robot under joint "
            f"PD {base['joint_pd_real_time_factor']:.2f}x; wall time / the baseline's "
            f"{base['wall_over_baseline']:.2f}"
        )
        return result
    result = bench(quick)
    print(f"compiled: {result['compiled']}")
    tick = result["controller_tick_us"]
    iso = result["controller_tick_isolated_us"]
    print(
        f"controller {_tick_line(tick)}"
        + f" (estimator's recapture event {tick['estimator_update_p50']:.0f} us of it)"
        + f"; sensors (excluded) {tick['sensors_excluded_p50']:.0f} us; "
        f"isolated (no simulator between ticks) {iso['total']:.0f} us"
    )
    for b in BACKENDS:
        for key, q in result["qp"][b].items():
            n = result["qp"]["instances"][key]
            if q["max_force_error_N"] is None:
                print(f"QP {b:8s} {key:9s}: {q['failures']} of {n} failed")
                continue
            print(
                f"QP {b:8s} {key:9s}: p50 {q['p50_us']:.0f} us (solver's own "
                f"{q['solver_reported_p50_us']:.0f}), p99 {q['p99_us']:.0f} us, "
                f"max error {q['max_force_error_N']:.3g} N / {q['max_moment_error_Nm']:.3g} N m "
                f"against {result['qp']['reference'][b]}, max violation "
                f"{q['max_violation']:.3g}, {q['failures']} failed ({n} QPs)"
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
        f"machine: {m['processor']}, {m['cpus']} CPUs, {m['platform']}, Python {m['python']}"
        + f"; peak resident memory {result['memory']['peak_rss_MB']:.0f} MB; a running "
        f"stand's logs take {result['memory']['stand_logs_MB_per_simulated_s']:.2f} MB per "
        "simulated second"
    )
    print(
        "tick p50 vs balancing contacts: "
        + ", ".join(f"{k}: {v:.0f} us" for k, v in result["scaling"]["contacts"].items())
    )
    up = result["startup"]
    print(
        f"start-up of `toro-balance run stand --duration 0.01`: {up['first_run_s']:.1f} s with "
        f"an empty compile cache, {up['cached_run_s']:.1f} s with it filled"
    )
    return result
