"""Run a built scenario and turn its logs into metrics and the summary JSON."""

from __future__ import annotations

import math
import os
import shutil
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydrake.systems.analysis import Simulator

from .diagram import Station
from .signals import DIAG

ProgressFn = Callable[[float, float, float], None]  # (sim time, duration, real-time factor)


@dataclass
class RunResult:
    station: Station
    duration_s: float  # simulated time reached
    wall_s: float
    fell: bool
    stopped_early: bool
    logs: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (times, data (n, k))
    # The balancer's ``torque_limit_excess`` at the end (ticks and largest excess per
    # joint, cumulative), or None without a balancer.
    torque_limit_excess: np.ndarray | None = None
    # Why the simulation stopped before ``duration`` other than a fall (the simulator or
    # its solver failed, the state became non-finite), with the simulated time; or None.
    error: str | None = None
    # Which fall criterion fired first and when (``fall_reason``), or None.
    fall_reason: str | None = None
    # The planner's touch-downs' contact times [s] at the end (NaN: not made), in
    # schedule order.
    touchdown_times: np.ndarray | None = None


class _LogSpool:
    """The loggers' samples moved out of Drake's sinks into files as the run goes
    (:meth:`flush`), so that a long run's memory does not grow with its duration; read
    back as memory-mapped arrays (:meth:`arrays`, copy-on-write), whose files are
    unlinked at once (the mappings keep them until the arrays go)."""

    def __init__(self, station: Station, context: Any) -> None:
        self._loggers = station.loggers
        self._context = context
        self._dir = tempfile.mkdtemp(prefix="toro_balance_logs_")
        self._files = {
            name: (
                open(os.path.join(self._dir, f"{name}.t"), "wb"),  # noqa: SIM115
                open(os.path.join(self._dir, f"{name}.x"), "wb"),  # noqa: SIM115
            )
            for name in self._loggers
        }

    def flush(self) -> None:
        for name, logger in self._loggers.items():
            log = logger.FindLog(self._context)
            if log.num_samples() == 0:
                continue
            ft, fx = self._files[name]
            ft.write(np.ascontiguousarray(log.sample_times(), dtype=np.float64).tobytes())
            fx.write(np.ascontiguousarray(log.data().T, dtype=np.float64).tobytes())
            log.Clear()

    def discard(self) -> None:
        """Close and remove the files (a run that did not finish)."""
        for ft, fx in self._files.values():
            ft.close()
            fx.close()
        shutil.rmtree(self._dir, ignore_errors=True)

    def arrays(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        self.flush()
        out = {}
        try:
            for name, logger in self._loggers.items():
                width = logger.get_input_port().size()
                for f in self._files[name]:
                    f.close()
                ft, fx = (f.name for f in self._files[name])
                n = os.path.getsize(ft) // 8
                if n == 0:
                    out[name] = (np.zeros(0), np.zeros((0, width)))
                    continue
                times = np.memmap(ft, dtype=np.float64, mode="c", shape=(n,))
                data = np.memmap(fx, dtype=np.float64, mode="c", shape=(n, width))
                out[name] = (times, data)
        finally:
            shutil.rmtree(self._dir, ignore_errors=True)
        return out


# Simulated time between moves of the logs to disk [s] (a 10 s chunk of stand's logs
# is about 6 MB).
LOG_FLUSH_PERIOD = 10.0


def _pelvis_z(station: Station, context: Any) -> float:
    plant_ctx = station.plant.GetMyContextFromRoot(context)
    pelvis = station.plant.GetBodyByName(station.base_body, station.robot)
    return float(pelvis.EvalPoseInWorld(plant_ctx).translation()[2])


def simulate(
    station: Station,
    duration: float,
    progress: ProgressFn | None = None,
    chunk: float = 0.1,
    stop_on_fall: bool = True,
    realtime_rate: float = 0.0,
) -> RunResult:
    """Simulate ``station`` for ``duration`` s of simulated time.

    With ``stop_on_fall`` the run ends early once the pelvis is below
    ``analysis.fall_height_ratio`` of its start height (a fallen robot stays fallen).
    The logs are moved to disk every ``LOG_FLUSH_PERIOD`` of simulated time and come
    back memory-mapped (``RunResult.logs``): memory does not grow with the run.
    """
    scenario = station.scenario
    assert scenario is not None
    simulator = Simulator(station.diagram)
    simulator.set_target_realtime_rate(realtime_rate)
    context = simulator.get_mutable_context()
    z0 = _pelvis_z(station, context)
    threshold = scenario.analysis.fall_height_ratio * z0
    plant_ctx = station.plant.GetMyContextFromRoot(context)
    simulator.Initialize()
    t = 0.0
    t_height = None
    speed_seen = None
    spool = _LogSpool(station, context)
    next_flush = LOG_FLUSH_PERIOD
    error = None
    try:
        wall0 = time.perf_counter()
        while t < duration - 1e-12:
            t = min(duration, t + chunk)
            try:
                simulator.AdvanceTo(t)
            except RuntimeError as e:  # (SAP's NaN Hessian, missing hydroelastic geometry)
                t = context.get_time()
                error = f"the simulation failed at t = {t:.4g} s: {_first_sentence(e)}"
                break
            if not np.isfinite(station.plant.GetPositionsAndVelocities(plant_ctx)).all():
                error = f"the simulation failed at t = {t:.4g} s: the plant's state is not finite"
                break
            if t >= next_flush:
                spool.flush()
                next_flush += LOG_FLUSH_PERIOD
            if progress is not None:
                wall = time.perf_counter() - wall0
                progress(t, duration, t / wall if wall > 0 else float("inf"))
            if _pelvis_z(station, context) < threshold:
                t_height = t if t_height is None else t_height
                if stop_on_fall:
                    break
            if stop_on_fall:
                v = _base_speed(station, context)
                if v > scenario.analysis.fall_speed:
                    speed_seen = (t, v)  # (the logs, at 50 Hz, may miss the peak)
                    break
        wall = time.perf_counter() - wall0
    except BaseException:
        spool.discard()  # (a failed or interrupted run leaves no files behind)
        raise
    logs = spool.arrays()
    reason = fall_reason(station, logs, t_height, speed_seen)
    fell = reason is not None
    excess = None
    if station.balancer is not None:
        port = station.balancer.GetOutputPort("torque_limit_excess")
        excess = np.array(port.Eval(station.balancer.GetMyContextFromRoot(context)))
    planner = station.planner
    td = planner.touchdown_times(planner.GetMyContextFromRoot(context))
    stopped = fell and t < duration - 1e-12 and error is None
    return RunResult(
        station,
        t,
        wall,
        fell,
        stopped,
        logs,
        excess,
        error=error,
        fall_reason=reason,
        touchdown_times=td,
    )


def _base_speed(station: Station, context: Any) -> float:
    plant_ctx = station.plant.GetMyContextFromRoot(context)
    base = station.plant.GetBodyByName(station.base_body, station.robot)
    return float(np.linalg.norm(base.EvalSpatialVelocityInWorld(plant_ctx).translational()))


def _first_held(times: np.ndarray, mask: np.ndarray, hold: float) -> float | None:
    """The first time from which ``mask`` holds for at least ``hold`` s, or None."""
    if not mask.any():
        return None
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    for a, b in zip(starts, ends, strict=True):
        if times[b - 1] - times[a] >= hold - 1e-9:
            return float(times[a])
    return None


def fall_reason(
    station: Station,
    logs: dict[str, tuple[np.ndarray, np.ndarray]],
    t_height: float | None,
    speed_seen: tuple[float, float] | None = None,
) -> str | None:
    """Why the robot counts as fallen (the first criterion to fire, with its time), or
    None. The criteria (``analysis.*`` of the scenario; docs/robustness.md):

    - height: the base body below ``fall_height_ratio`` of its start height (checked
      every 0.1 s of simulated time; ``t_height``: when it was first seen);
    - a robot body other than the end effectors' touching the environment;
    - speed: the base body faster than ``fall_speed`` (in the logged samples, or as
      ``speed_seen`` (time, speed) at the check that ended the run);
    - unsupported: the environment's contacts carrying less than 5 % of the robot's
      weight for ``fall_time`` (in flight, or on the way down);
    - CoM: its ground projection more than ``fall_com_margin`` outside the support
      polygon (the hull of the loaded contact points) for ``fall_time``.
    """
    a = station.scenario.analysis
    found: list[tuple[float, str]] = []
    if t_height is not None:
        found.append(
            (t_height, f"the base body dropped below {a.fall_height_ratio:g} of its start height")
        )
    ti, illegal = logs["illegal_contact"]
    hit = np.flatnonzero(illegal[:, 0] > 0.5) if illegal.size else []
    if len(hit):
        found.append(
            (float(ti[hit[0]]), "a body other than the end effectors touched the environment")
        )
    ts, sup = logs.get("support", (np.zeros(0), np.zeros((0, 3))))
    if len(ts):
        fz, outside, speed = sup[:, 0], sup[:, 1], sup[:, 2]
        fast = np.flatnonzero(speed > a.fall_speed)
        if len(fast):
            v = float(speed[fast[0]])
            found.append(
                (
                    float(ts[fast[0]]),
                    f"the base body moved at {v:.3g} m/s (fall_speed {a.fall_speed:g})",
                )
            )
        plant = station.plant
        ctx = plant.CreateDefaultContext()
        weight = plant.CalcTotalMass(ctx, [station.robot]) * float(
            np.linalg.norm(plant.gravity_field().gravity_vector())
        )
        t0 = _first_held(ts, fz < 0.05 * weight, a.fall_time)
        if t0 is not None:
            found.append(
                (t0, f"the contacts carried under 5 % of the weight for {a.fall_time:g} s")
            )
        with np.errstate(invalid="ignore"):
            out = np.nan_to_num(outside, nan=-np.inf) > a.fall_com_margin
        t0 = _first_held(ts, out, a.fall_time)
        if t0 is not None:
            found.append(
                (
                    t0,
                    f"the CoM stayed over {a.fall_com_margin:g} m outside the support polygon for {a.fall_time:g} s",
                )
            )
        release(sup)
    if speed_seen is not None:
        t_v, v = speed_seen
        found.append((t_v, f"the base body moved at {v:.3g} m/s (fall_speed {a.fall_speed:g})"))
    if not found:
        return None
    t, why = min(found)
    return f"{why} (t = {t:.3g} s)"


def _first_sentence(e: BaseException) -> str:
    """The first line of ``e``'s message, cut after its first sentence."""
    lines = str(e).strip().splitlines()
    line = lines[0] if lines else type(e).__name__
    head, dot, _ = line.partition(". ")
    return head + ("." if dot else "")


def _window(times: np.ndarray, t0: float, t1: float) -> np.ndarray:
    return (times >= t0 - 1e-9) & (times <= t1 + 1e-9)


# Samples of a log read at a time by the summary's helpers; after each chunk the pages
# of the mapped logs go back to the kernel (``release``), so reading an hour's logs
# does not hold them in memory.
READ_CHUNK = 20000


def release(*arrays: np.ndarray) -> None:
    """Give the resident pages of memory-mapped logs back to the kernel (Linux's
    MADV_PAGEOUT: clean pages are dropped and re-read from the file when touched, changed
    ones kept); anything else is left alone."""
    for a in arrays:
        mm = getattr(a, "_mmap", None)
        if mm is not None:
            try:
                mm.madvise(_MADV_PAGEOUT)
            except (OSError, ValueError):  # (not Linux >= 5.4, or a closed map)
                pass


_MADV_PAGEOUT = 21  # <linux/mman.h> (Python's mmap module does not name it before 3.13)


def _chunks(n: int) -> Iterator[slice]:
    for i in range(0, n, READ_CHUNK):
        yield slice(i, min(n, i + READ_CHUNK))


def com_trajectory(result: RunResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times, measured CoM (n, 3), desired CoM (n, 3)) from the logs."""
    st = result.station
    plant = st.robot_plant
    ctx = plant.CreateDefaultContext()
    ts, xs = result.logs["state"]
    tr, ref = result.logs["reference"]
    nq = plant.num_positions()
    n = min(len(ts), len(tr))
    com = np.empty((n, 3))
    des = np.empty((n, 3))
    for c in _chunks(n):
        for k, x in enumerate(xs[c], start=c.start):
            plant.SetPositions(ctx, x[:nq])
            com[k] = plant.CalcCenterOfMassPositionInWorld(ctx)
        des[c] = ref[c, 0:3]
        release(xs, ref)
    return np.array(ts[:n]), com, des


def hip_error_deg(result: RunResult) -> tuple[np.ndarray, np.ndarray]:
    """(times, angle between measured and desired pelvis orientation [deg])."""
    ts, xs = result.logs["state"]
    _, ref = result.logs["reference"]
    qs = result.station.robot_plant.GetBodyByName(
        result.station.base_body
    ).floating_positions_start()
    n = min(len(ts), len(ref))
    err = np.empty(n)
    for c in _chunks(n):
        q = np.array(xs[c, qs : qs + 4])
        qd = np.array(ref[c, 9:13])
        release(xs, ref)
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        qd /= np.linalg.norm(qd, axis=1, keepdims=True)
        dot = np.minimum(1.0, np.abs(np.sum(q * qd, axis=1)))
        err[c] = np.degrees(2.0 * np.arccos(dot))
    return np.array(ts[:n]), err


def estimator_errors(result: RunResult) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(times, base position error [m], base orientation error [deg]) of the estimate
    against the simulator's truth, or None without an estimator."""
    if "estimated_state" not in result.logs:
        return None
    st = result.station
    te, xe = result.logs["estimated_state"]
    ts, xs = result.logs["state"]
    n = min(len(te), len(ts))
    plant = st.robot_plant
    base = plant.GetBodyByName(st.base_body)
    qs = base.floating_positions_start()
    # Both logs hold the state of TORO alone (the controller plant's layout).
    pos = np.empty(n)
    rot = np.empty(n)
    for c in _chunks(n):
        e, x = np.array(xe[c, qs : qs + 7]), np.array(xs[c, qs : qs + 7])
        release(xe, xs)
        pos[c] = np.linalg.norm(e[:, 4:7] - x[:, 4:7], axis=1)
        qe = e[:, 0:4] / np.linalg.norm(e[:, 0:4], axis=1, keepdims=True)
        qt = x[:, 0:4] / np.linalg.norm(x[:, 0:4], axis=1, keepdims=True)
        rot[c] = np.degrees(2.0 * np.arccos(np.clip(np.abs(np.sum(qe * qt, axis=1)), 0.0, 1.0)))
    return np.array(ts[:n]), pos, rot


def joint_groups(station: Station) -> dict[str, list[str]]:
    """The balancer's joints by limb: for each end effector the joints between the base
    and its frame that no other end effector's chain shares (``ee_names``); the rest
    (a waist shared by both arms, a neck) under "other"."""
    plant = station.robot_plant
    base = plant.GetBodyByName(station.base_body)
    names = station.balancer.model.joint_names()  # type: ignore[union-attr]
    chains: dict[str, list[str]] = {}
    for ee, frame in zip(station.ee_names, station.ee_frames, strict=True):
        body = plant.GetFrameByName(frame).body()
        chain = []
        while body.index() != base.index() and body.index() != plant.world_body().index():
            joint = plant.GetJointByName(_inboard_joint_name(plant, body))
            if joint.name() in names:
                chain.append(joint.name())
            body = joint.parent_body()
        chains[ee] = chain[::-1]
    uses = Counter(j for chain in chains.values() for j in chain)
    groups = {ee: [j for j in chain if uses[j] == 1] for ee, chain in chains.items()}
    groups["other"] = [n for n in names if uses[n] != 1]
    return groups


def _inboard_joint_name(plant: Any, body: Any) -> str:
    for i in plant.GetJointIndices():
        joint = plant.get_joint(i)
        if joint.child_body().index() == body.index():
            return joint.name()
    raise ValueError(f"no joint into body '{body.name()}'")


def torque_limit_excess(result: RunResult) -> dict[str, Any] | None:
    """Per joint group (:func:`joint_groups`): the ticks in which some joint's commanded
    torque exceeded its limit before the balancer clamped it (``ticks``: the largest
    count of one joint), the largest excess [N m] and its joint. None without a
    balancer."""
    ex = result.torque_limit_excess
    st = result.station
    if ex is None or st.balancer is None:
        return None
    names = st.balancer.model.joint_names()
    n = len(names)
    count, worst = ex[:n], ex[n:]
    index = {name: k for k, name in enumerate(names)}
    out: dict[str, Any] = {}
    for group, joints in joint_groups(st).items():
        ks = [index[j] for j in joints]
        if not ks:
            continue
        k = max(ks, key=lambda j: worst[j])
        out[group] = {
            "ticks": int(max(count[j] for j in ks)),
            "max_excess_Nm": float(worst[k]),
            "joint": names[k] if worst[k] > 0 else None,
        }
    return out


def _columns(x: np.ndarray, cols: slice | int) -> np.ndarray:
    """A copy of ``x[:, cols]``, read in chunks (``release`` after each)."""
    out = np.empty((x.shape[0],) + np.empty((1, x.shape[1]))[:, cols].shape[1:])
    for c in _chunks(x.shape[0]):
        out[c] = x[c, cols]
        release(x)
    return out


def _stat(x: np.ndarray, f: Callable[[np.ndarray], Any]) -> float | None:
    return float(f(x)) if x.size else None


def summarize(result: RunResult) -> dict[str, Any]:
    """The summary JSON of design.md section 6 (values that do not apply are None)."""
    st = result.station
    sc = st.scenario
    assert sc is not None
    settle = sc.analysis.settle_time
    T = result.duration_s
    ts, com, des = com_trajectory(result)
    e = np.linalg.norm(com - des, axis=1)
    after = ts >= settle
    last = _window(ts, T - 0.5, T)
    th, hip = hip_error_deg(result)

    contacts: dict[str, Any] = {}
    tw, W = result.logs["contact_wrenches"]
    after_w = tw >= settle
    last_w = _window(tw, T - 0.5, T)
    fz_all = _columns(W, slice(2, None, 6))
    for i, name in enumerate(st.ee_names):
        Fi = W[:, 6 * i : 6 * i + 6]
        fz = fz_all[:, i]
        entry: dict[str, Any] = {
            "fz_min": _stat(fz[after_w], np.min),
            "fz_max": _stat(fz[after_w], np.max),
            "fz_final": _stat(fz[last_w], np.mean),
            "cop_final": None,
        }
        Fl = Fi[last_w].mean(axis=0) if last_w.any() else None
        if Fl is not None and Fl[2] > 1.0:
            entry["cop_final"] = [float(-Fl[4] / Fl[2]), float(Fl[3] / Fl[2])]
        contacts[name] = entry

    est_pos = est_rot = None
    ee = estimator_errors(result)
    if ee is not None:
        te, pe, re_ = ee
        est_pos = _stat(pe[te >= settle], np.max)
        est_rot = _stat(re_[te >= settle], np.max)

    qp_failures = None
    contacts_lost = contacts_reacquired = None
    tick = {"p50": None, "p99": None}
    if "diagnostics" in result.logs:
        _, D = result.logs["diagnostics"]
        if len(D):
            qp_failures = int(D[-1, DIAG.index("qp_failures_total")])
            contacts_lost = int(D[-1, DIAG.index("contacts_lost_total")])
            contacts_reacquired = int(D[-1, DIAG.index("contacts_reacquired_total")])
            ticks = _columns(D, DIAG.index("tick_time_s")) * 1e6
            ticks = ticks[ticks > 0]
            if ticks.size:
                tick = {
                    "p50": float(np.percentile(ticks, 50)),
                    "p99": float(np.percentile(ticks, 99)),
                }

    if "wrench_command" in result.logs:
        tc, Wc = result.logs["wrench_command"]
        last_c = _window(tc, T - 0.5, T)
        for i, name in enumerate(st.ee_names):
            Fc = Wc[last_c, 6 * i : 6 * i + 6].mean(axis=0) if last_c.any() else None
            contacts[name]["fz_command_final"] = None if Fc is None else float(Fc[2])
            contacts[name]["cop_command_final"] = (
                [float(-Fc[4] / Fc[2]), float(Fc[3] / Fc[2])]
                if Fc is not None and Fc[2] > 1.0
                else None
            )

    release(*(x for _, x in result.logs.values()))
    return {
        "scenario": sc.description,
        "controller": sc.controller.type,
        "duration_s": float(T),
        "fell": bool(result.fell),
        "fall_reason": result.fall_reason,
        "error": result.error,
        "com_error_max_m": _stat(e[after], np.max),
        "com_error_rms_m": _stat(e[after], lambda x: np.sqrt(np.mean(x**2))),
        "com_error_final_m": _stat(e[last], np.mean),
        "hip_error_max_deg": _stat(hip[th >= settle], np.max),
        "estimator_position_error_max_m": est_pos,
        "estimator_orientation_error_max_deg": est_rot,
        "qp_failures": qp_failures,
        "contacts_lost": contacts_lost,
        "contacts_reacquired": contacts_reacquired,
        "torque_limit_excess": torque_limit_excess(result),
        "contacts": contacts,
        "contact_transitions": contact_transitions(result),
        "controller_tick_us": tick,
        "real_time_factor": float(T / result.wall_s) if result.wall_s > 0 else None,
    }


def _frame_poses(result: RunResult, frame_name: str, times: np.ndarray) -> list[Any]:
    """The true world pose of the robot's frame ``frame_name`` at the state log's
    samples nearest ``times``."""
    st = result.station
    ts, X = result.logs["state"]
    plant = st.plant
    ctx = plant.CreateDefaultContext()
    frame = plant.GetFrameByName(frame_name, st.robot)
    out = []
    for t in np.atleast_1d(times):
        k = min(int(np.searchsorted(ts, t)), len(ts) - 1)
        plant.SetPositionsAndVelocities(ctx, st.robot, X[k])
        out.append(frame.CalcPoseInWorld(ctx))
    return out


def contact_transitions(result: RunResult) -> list[dict[str, Any]]:
    """Each scheduled contact change of the planner (``planner.end_effectors[*]``), in
    schedule order: a release (an assignment change to all-interaction: start, end, the
    measured normal load before and after) and each touch-down (its start, the contact
    time, after a release the swing's clearance: how far it rose along its initial
    contact normal n0; where it landed against its target (the start position plus the
    last waypoint offset) across n0, and its tilt from n0; the load's rise time (contact
    to 90 % of the settled value: the mean over the 0.5 s after the blend) and its
    overshoot over that value during the blend). For a foot on flat ground n0 is the
    vertical: the clearance is a height, the landing error horizontal. Measured values
    come from the simulator (the frames' true poses, the contact wrenches)."""
    st = result.station
    sc = st.scenario
    names = st.ee_names
    tw, W = result.logs["contact_wrenches"]
    T = result.duration_s

    def load(i: int, t0: float, t1: float) -> np.ndarray:
        return W[_window(tw, t0, t1), 6 * i + 2]

    out: list[dict[str, Any]] = []
    k_td = 0
    for sched in sc.planner.end_effectors:
        i = names.index(sched.name)
        frame = st.ee_frames[i]
        release_end = 0.0
        for c in sched.assignment:
            if max(c.balance) > 0.0:
                continue
            release_end = c.time + c.duration
            before, after = load(i, c.time - 0.05, c.time), load(i, release_end, release_end + 0.05)
            out.append(
                {
                    "end_effector": sched.name,
                    "kind": "release",
                    "start_s": float(c.time),
                    "end_s": float(release_end),
                    "load_before_N": _stat(before, np.mean),
                    "load_after_N": _stat(after, np.mean),
                }
            )
        for td in sched.touchdowns:
            tc = (
                float(result.touchdown_times[k_td])
                if result.touchdown_times is not None
                else math.nan
            )
            k_td += 1
            entry: dict[str, Any] = {
                "end_effector": sched.name,
                "kind": "touchdown",
                "start_s": float(td.time),
                "contact_s": None if math.isnan(tc) else tc,
            }
            ts = result.logs["state"][0]
            swing = ts[_window(ts, release_end, min(td.time, T))]
            X0 = _frame_poses(result, frame, np.array([0.0]))[0]
            n0 = X0.rotation().matrix()[:, 2]
            if release_end > 0.0 and len(swing):
                rise_n = [
                    float(n0 @ (X.translation() - X0.translation()))
                    for X in _frame_poses(result, frame, swing[::4])
                ]
                entry["clearance_m"] = max(rise_n)
            if not math.isnan(tc):
                settle0 = tc + td.duration
                X1, tilt, settled = _settled(result, i, settle0, n0)
                rise = load(i, tc, settle0)
                t_rise = tw[_window(tw, tc, settle0)]
                target = X0.translation() + (
                    np.asarray(sched.waypoints[-1].offset_W) if sched.waypoints else 0.0
                )
                d = X1.translation() - target
                entry["landed_error_m"] = float(np.linalg.norm(d - (n0 @ d) * n0))
                entry["tilt_deg"] = tilt
                entry["settled_load_N"] = settled
                if settled and settled > 1.0 and len(rise):
                    above = np.flatnonzero(rise >= 0.9 * settled)
                    entry["force_rise_s"] = float(t_rise[above[0]] - tc) if len(above) else None
                    entry["force_overshoot"] = float(rise.max() / settled - 1.0)
            out.append(entry)
    return out + _supervision_events(result)


def _supervision_events(result: RunResult) -> list[dict[str, Any]]:
    """The contact supervision's losses and re-acquisitions, from the diagnostics: each
    as ``{"end_effector": name, "kind": "loss" | "reacquisition", "time_s": t}`` (the
    diagnostics' sample at which its count rose; the end effector whose ``contact_lost``
    flag changed by then, None if none did between the two samples), in time order."""
    if "diagnostics" not in result.logs:
        return []
    td, D = result.logs["diagnostics"]
    flags = result.logs.get("contact_lost", (None, None))[1]
    names = result.station.ee_names
    blend = result.station.scenario.controller.balancer.contact_reacquire_blend_time
    events = []
    for kind, name, rise in (
        ("loss", "contacts_lost_total", 1.0),
        ("reacquisition", "contacts_reacquired_total", -1.0),
    ):
        n = D[:, DIAG.index(name)]
        for k in np.flatnonzero(np.diff(n) > 0.5):
            who = None
            if flags is not None and k + 1 < len(flags):
                changed = np.flatnonzero(rise * (flags[k + 1] - flags[k]) > 0.5)
                who = names[int(changed[0])] if len(changed) else None
            e: dict[str, Any] = {"end_effector": who, "kind": kind, "time_s": float(td[k + 1])}
            if kind == "reacquisition" and who is not None:
                i = names.index(who)
                X0 = _frame_poses(result, result.station.ee_frames[i], np.array([0.0]))[0]
                _, e["tilt_deg"], e["settled_load_N"] = _settled(
                    result, i, e["time_s"] + blend, X0.rotation().matrix()[:, 2]
                )
            events.append(e)
    return sorted(events, key=lambda e: e["time_s"])


def _settled(
    result: RunResult, i: int, t_end: float, n0: np.ndarray
) -> tuple[Any, float, float | None]:
    """After a blend ending at ``t_end``: end effector ``i``'s true pose 0.5 s later (the
    run's end at most), its tilt [deg] from the contact normal ``n0`` then, and its mean
    measured normal load [N] over those 0.5 s."""
    t1 = min(t_end + 0.5, result.duration_s)
    X = _frame_poses(result, result.station.ee_frames[i], np.array([t1]))[0]
    tilt = float(np.degrees(np.arccos(np.clip(X.rotation().matrix()[:, 2] @ n0, -1.0, 1.0))))
    tw, W = result.logs["contact_wrenches"]
    return X, tilt, _stat(W[_window(tw, t_end, t1), 6 * i + 2], np.mean)


def save_log(result: RunResult, path: str) -> None:
    """All logged signals as an ``.npz`` (``<name>_t`` times, ``<name>`` samples x k),
    compressed as ``numpy.savez_compressed`` writes it; one array at a time, the pages of
    the mapped logs given back after each (``release``)."""
    import zipfile  # noqa: PLC0415

    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as zf:
        for name, (t, x) in result.logs.items():
            for key, a in ((f"{name}_t", t), (name, x)):
                with zf.open(key + ".npy", "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.asarray(a), allow_pickle=False)
                release(a)
