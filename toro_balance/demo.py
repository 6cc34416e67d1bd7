"""The demo: every scenario in ``diagrams/`` headless, into one output folder.

``python -m toro_balance.demo [--out out/demo] [--duration S]`` writes, per scenario,
``NAME.json`` (summary), ``NAME.png`` (the paper-style figure) and ``NAME.html`` (a
self-contained Meshcat replay), then prints a short table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from pydrake.geometry import Meshcat, MeshcatParams

from .analysis import simulate, summarize
from .config import load_scenario
from .diagram import build_diagram
from .plots import plot_result
from .resources import scenario_names, scenario_path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="toro_balance.demo")
    ap.add_argument("--out", default="out/demo")
    ap.add_argument("--duration", type=float, default=None, help="cap each scenario's duration [s]")
    ap.add_argument("--only", nargs="*", default=None, help="scenario names (default: all)")
    ap.add_argument("--no-replay", action="store_true", help="skip the Meshcat replays")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in args.only or scenario_names():
        scenario = load_scenario(scenario_path(name))
        if args.duration is not None:
            scenario.duration = min(scenario.duration, args.duration)
        t0 = time.perf_counter()
        print(f"[{name}] {scenario.description} ({scenario.duration:g} s)", flush=True)
        meshcat = Meshcat(MeshcatParams(port=0)) if not args.no_replay else None
        station = build_diagram(scenario, meshcat=meshcat)
        if meshcat is not None:
            meshcat.StartRecording(set_visualizations_while_recording=False)
        result = simulate(station, scenario.duration)
        if meshcat is not None:
            meshcat.StopRecording()
            meshcat.PublishRecording()
            (out / f"{name}.html").write_text(meshcat.StaticHtml())
        summary = summarize(result)
        summary["scenario"] = name
        (out / f"{name}.json").write_text(json.dumps(summary, indent=2) + "\n")
        plot_result(result, str(out / f"{name}.png"))
        rows.append((name, summary, time.perf_counter() - t0))
    print()
    print(
        f"{'scenario':22s} {'fell':5s} {'CoM err max [mm]':>17s} {'final [mm]':>11s} {'RTF':>6s} {'wall [s]':>9s}"
    )
    for name, s, wall in rows:

        def mm(v):
            return f"{v * 1e3:.2f}" if v is not None else "-"

        rtf = s["real_time_factor"]
        print(
            f"{name:22s} {'yes' if s['fell'] else 'no':5s} {mm(s['com_error_max_m']):>17s} "
            f"{mm(s['com_error_final_m']):>11s} {rtf:6.2f} {wall:9.1f}"
        )
    print(f"\noutputs in {out.resolve()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
