"""``toro-balance sweep pushes``: the largest survived push per direction, against the
ankle-strategy capture-point bound computed from the model.

For each horizontal direction d, a push of impulse J at the pelvis (over
``push_duration``) is survived when the robot has not fallen ``settle`` seconds later;
bisection on J finds the largest survived impulse. The bound (ankle strategy, linear
inverted pendulum): the impulse gives the CoM at rest over c the velocity v = J d / m,
and puts the instantaneous capture point at c + v / omega0 = c + J d / (m omega0),
omega0 = sqrt(g / z_com). The robot is capturable without stepping while that point lies
in the set of CoPs the feet can produce with each foot keeping f_min:
S = {lam a + (1 - lam) b : a in sole A, b in sole B, lam in [f_min/mg, 1 - f_min/mg]}, a
convex polygon (the hull of those combinations of the rectangles' corners). So
J_bound = m omega0 s(d), s(d) the distance from c along d to the boundary of S. (The
support function max_{p in S} d . p - d . c would overestimate it wherever the ray
leaves S through an edge rather than at the extreme corner, e.g. diagonally.)

Runs are independent simulations executed in parallel on Dask distributed: an embedded
``LocalCluster`` by default, or ``--scheduler ADDRESS`` to use a running cluster.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .core.contact import convex_hull_2d

G = 9.81


def support_geometry(scenario_name: str, overrides: list[str] | None = None) -> dict[str, Any]:
    """CoM, mass, the balancing feet's rectangle corners (world; one point for a point
    contact) and f_min of the scenario's standing posture, for any robot the scenario
    runs (its station's plant at the default state)."""
    from .config import load_scenario
    from .diagram import build_diagram
    from .resources import scenario_path

    scenario = load_scenario(scenario_path(scenario_name), overrides or [])
    station = build_diagram(scenario)
    plant = station.plant
    ctx = plant.CreateDefaultContext()
    cfg = scenario.controller.balancer
    feet = [e for e in cfg.end_effectors if min(e.balance) >= 1.0]
    corners = []
    for e in feet:
        X = plant.GetFrameByName(e.frame, station.robot).CalcPoseInWorld(ctx)
        pts = [(0.0, 0.0)] if e.contact == "point" else [(x, y) for x in e.cop_x for y in e.cop_y]
        corners.append([X @ np.array([x, y, 0.0]) for x, y in pts])
    return {
        "com": plant.CalcCenterOfMassPositionInWorld(ctx, [station.robot]),
        "mass": plant.CalcTotalMass(ctx, [station.robot]),
        "corners": corners,
        "f_min": max(e.f_min for e in feet),
        "base_body": station.base_body,
    }


def capture_point_bound(
    scenario_name: str,
    angle_deg: float,
    overrides: list[str] | None = None,
    geometry: dict | None = None,
) -> float:
    """J_bound [N s] of the module docstring for the direction ``angle_deg`` from +x."""
    geo = geometry or support_geometry(scenario_name, overrides)
    com, m, f_min = geo["com"], geo["mass"], geo["f_min"]
    d = np.array([math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))])
    lam = f_min / (m * G)
    if len(geo["corners"]) == 2:
        A, B = ([np.asarray(p, dtype=float)[0:2] for p in pts] for pts in geo["corners"])
        combos = [w * a + (1.0 - w) * b for a in A for b in B for w in (lam, 1.0 - lam)]
    else:  # (more than two feet: the hull of all their points, without the f_min shrink)
        combos = [np.asarray(p, dtype=float)[0:2] for pts in geo["corners"] for p in pts]
    hull = convex_hull_2d(np.array(combos))
    s = ray_exit_distance(np.asarray(com, dtype=float)[0:2], d, hull)
    omega0 = math.sqrt(G / com[2])
    return float(m * omega0 * s)


def ray_exit_distance(c: np.ndarray, d: np.ndarray, hull: np.ndarray) -> float:
    """Distance from ``c`` (inside the ccw convex polygon ``hull``) along the unit
    direction ``d`` to the polygon's boundary (0 if ``c`` is outside)."""
    best = math.inf
    n = len(hull)
    for i in range(n):
        a, b = hull[i], hull[(i + 1) % n]
        e = b - a
        normal = np.array([e[1], -e[0]])  # outward for a ccw polygon
        gap = float(normal @ (a - c))  # > 0 when c is inside this edge
        if gap < 0:
            return 0.0
        rate = float(normal @ d)
        if rate > 1e-12:
            best = min(best, gap / rate)
    return best


def survives(
    scenario_name: str,
    angle_deg: float,
    impulse: float,
    push_duration: float,
    settle: float,
    overrides: list[str],
    body: str,
) -> bool:
    """One simulation: does the robot stay up after a push at ``body`` (the base)?"""
    from .analysis import simulate
    from .config import load_scenario
    from .diagram import build_diagram
    from .resources import scenario_path

    f = impulse / push_duration
    fx, fy = f * math.cos(math.radians(angle_deg)), f * math.sin(math.radians(angle_deg))
    start = 0.5
    push = f"disturbances.pushes=[{{body: {body}, start_time: {start}, duration: {push_duration}, force_W: [{fx}, {fy}, 0.0]}}]"
    scenario = load_scenario(
        scenario_path(scenario_name),
        [*overrides, push, f"duration={start + push_duration + settle}"],
    )
    result = simulate(build_diagram(scenario), scenario.duration)
    return not result.fell and result.error is None


def sweep_pushes(
    scenario_name: str = "stand",
    directions: int = 8,
    steps: int = 6,
    push_duration: float = 0.05,
    settle: float = 2.5,
    overrides: list[str] | None = None,
    scheduler: str | None = None,
    workers: int = 2,
    verify: int = 0,
) -> dict[str, Any]:
    """Bisect the survived impulse in ``directions`` directions, in parallel on Dask.

    Bisection assumes that every push below a survived one is survived too. ``verify``
    > 0 tests that: each direction's pushes at k / (verify + 1) of its largest survived
    impulse (k = 1..verify) are run as well, and ``monotonic`` (per direction and
    overall) says whether all of them stayed up, ``lowest_fall_Ns`` the smallest that
    fell (null if none).
    """
    from dask.distributed import Client, LocalCluster

    overrides = list(overrides or [])
    angles = [360.0 * k / directions for k in range(directions)]
    geometry = support_geometry(scenario_name, overrides)
    bounds = {a: capture_point_bound(scenario_name, a, overrides, geometry) for a in angles}
    lo = {a: 0.0 for a in angles}
    hi = {a: 1.5 * bounds[a] for a in angles}
    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
        )
        client = Client(cluster)
    try:
        for _ in range(steps):
            mids = {a: 0.5 * (lo[a] + hi[a]) for a in angles}
            futures = {
                a: client.submit(
                    survives,
                    scenario_name,
                    a,
                    mids[a],
                    push_duration,
                    settle,
                    overrides,
                    geometry["base_body"],
                    pure=False,
                )
                for a in angles
            }
            for a, fut in futures.items():
                if fut.result():
                    lo[a] = mids[a]
                else:
                    hi[a] = mids[a]
        checks = {
            (a, impulse): client.submit(
                survives,
                scenario_name,
                a,
                impulse,
                push_duration,
                settle,
                overrides,
                geometry["base_body"],
                pure=False,
            )
            for a in angles
            if lo[a] > 0
            for impulse in (lo[a] * k / (verify + 1) for k in range(1, verify + 1))
        }
        falls: dict[float, list[float]] = {a: [] for a in angles}
        for (a, impulse), fut in checks.items():
            if not fut.result():
                falls[a].append(impulse)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    rows = [
        {"angle_deg": a, "max_impulse_Ns": lo[a], "bound_Ns": bounds[a], "ratio": lo[a] / bounds[a]}
        for a in angles
    ]
    out: dict[str, Any] = {
        "scenario": scenario_name,
        "push_duration_s": push_duration,
        "bisection_steps": steps,
        "directions": rows,
        "ratio_min": min(r["ratio"] for r in rows),
    }
    if verify > 0:
        for r in rows:
            f = falls[r["angle_deg"]]
            r["monotonic"] = not f
            r["lowest_fall_Ns"] = min(f) if f else None
        out["verify_points"] = verify
        out["monotonic"] = all(r["monotonic"] for r in rows)
    return out


def plot_sweep(result: dict[str, Any], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["directions"]
    th = np.radians([r["angle_deg"] for r in rows] + [rows[0]["angle_deg"]])
    got = [r["max_impulse_Ns"] for r in rows] + [rows[0]["max_impulse_Ns"]]
    bound = [r["bound_Ns"] for r in rows] + [rows[0]["bound_Ns"]]
    fig = plt.figure(figsize=(5, 5))
    ax = fig.add_subplot(projection="polar")
    ax.plot(th, bound, "k--", label="capture-point bound")
    ax.plot(th, got, "r-o", label="largest survived")
    ax.set_title("pelvis push impulse [N s]")
    ax.legend(loc="lower right", fontsize=7)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(args) -> dict[str, Any]:
    """Run the sweep that ``args`` asks for and print its figures; returns them (the
    command line writes ``--json`` and ``--plot``)."""
    result = sweep_pushes(
        args.scenario,
        args.directions,
        args.steps,
        overrides=args.set or [],
        scheduler=args.scheduler,
        workers=args.workers,
        verify=args.verify,
    )
    for r in result["directions"]:
        check = ""
        if "monotonic" in r:
            check = (
                ", smaller pushes all survived"
                if r["monotonic"]
                else f", but {r['lowest_fall_Ns']:.1f} N s fell"
            )
        print(
            f"{r['angle_deg']:6.1f} deg: survived {r['max_impulse_Ns']:6.1f} N s, bound {r['bound_Ns']:6.1f} N s, ratio {r['ratio']:.2f}{check}"
        )
    print(f"ratio_min {result['ratio_min']:.2f}")
    if "monotonic" in result and not result["monotonic"]:
        print("note: survival is not monotonic in the impulse in some direction (see above)")
    return result
