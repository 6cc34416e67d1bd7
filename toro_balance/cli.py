"""The ``toro-balance`` command line.

Exit codes: 0 success, 1 the run itself failed (the simulation failed: one line naming
what and when, the outputs written with what was reached and the summary's ``error``
set; or the robot fell with ``--require-up``),
2 bad input (unknown scenario, unknown key, bad value, malformed YAML, an output file
that cannot be written), 141 the reader of the output went away (a closed pipe).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .errors import ConfigError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit code 2
        sys.stderr.write(f"toro-balance: error: {message}\n")
        raise SystemExit(2)


def _fail(msg: str) -> int:
    sys.stderr.write(f"toro-balance: error: {msg}\n")
    return 2


def _unwritable(args: argparse.Namespace, flags: tuple[str, ...]) -> str | None:
    """Why an output file named by one of ``flags`` could not be written, or None. Checked
    before any simulation, so a mistyped path does not cost the run."""
    for flag in flags:
        value = getattr(args, flag.lstrip("-").replace("-", "_"), None)
        if not value:
            continue
        path = Path(value)
        parent = path.parent if str(path.parent) else Path(".")
        if path.is_dir():
            return f"{flag}: '{value}' is a directory"
        if not parent.is_dir():
            return f"{flag}: no directory '{parent}' for '{value}'"
        if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
            return f"{flag}: '{value}' cannot be written"
    return None


def _writing(write: Callable[[], int | None]) -> int:
    """``write()``, which writes a command's output files once its work is done, and its
    exit code (None: 0); an OSError there (a full disk, say: the paths were checked
    before the work) is one line."""
    try:
        rc = write()
    except OSError as e:
        return _fail(f"could not write an output file: {e}")
    return 0 if rc is None else rc


def _strict(value: Any) -> Any:
    """``value`` with every NaN or infinite float replaced by None (strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _strict(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_strict(v) for v in value]
    return value


def _yaml_number(x: float) -> str:
    """``x`` as YAML writes it (``.nan``, ``.inf``: Python's ``nan`` is a string there)."""
    if math.isnan(x):
        return ".nan"
    if math.isinf(x):
        return ".inf" if x > 0 else "-.inf"
    return repr(x)


def _write_json(path: str | None, data: dict[str, Any]) -> None:
    """``data`` as strict JSON (no NaN or Infinity: null where a value is undefined)."""
    if path:
        Path(path).write_text(json.dumps(_strict(data), indent=2, allow_nan=False) + "\n")


def _plot_format(path: str | None) -> str | None:
    """Why matplotlib could not write a figure to ``path`` (its extension), or None."""
    if not path:
        return None
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    from matplotlib.figure import Figure  # noqa: PLC0415

    known = Figure().canvas.get_supported_filetypes()
    ext = Path(path).suffix.lstrip(".").lower()
    if ext not in known:
        return f"--plot: cannot write '{path}': the extension must be one of {', '.join(sorted(known))}"
    return None


def _cmd_list(args: argparse.Namespace) -> int:
    from .config import load_scenario
    from .resources import scenario_names, scenario_path

    for name in scenario_names():
        try:
            desc = load_scenario(scenario_path(name)).description
        except ConfigError as e:
            desc = f"(invalid: {e})"
        print(f"{name:20s} {desc}")
    return 0


def _cmd_info() -> int:
    """What a bug report or a benchmark needs to say about this installation."""
    import platform
    from importlib import metadata

    from . import compiled

    def ver(dist: str) -> str:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return "not installed"

    rows = [
        ("toro-balance", ver("toro-balance")),
        ("python", f"{platform.python_version()} ({sys.executable})"),
        ("drake", ver("drake")),
        ("numpy", ver("numpy")),
        ("daqp", ver("daqp")),
        ("numba", ver("numba")),
        ("platform", platform.platform()),
        ("compiled", compiled.status()),
    ]
    for name, value in rows:
        print(f"{name:13s} {value}")
    return 0


def _fmt(v: Any, unit: str = "", scale: float = 1.0, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return f"{v * scale:.{digits}g}{unit}"


def _excess_text(excess: dict[str, Any] | None) -> str:
    """The torque-limit excess per joint group, or "none"."""
    if excess is None:
        return "-"
    hit = [
        f"{g} {e['ticks']} ticks, {e['max_excess_Nm']:.3g} N m ({e['joint']})"
        for g, e in excess.items()
        if e["ticks"] > 0
    ]
    return "; ".join(hit) if hit else "none"


def print_summary(summary: dict[str, Any], out=sys.stdout) -> None:
    rows = [
        ("scenario", summary["scenario"]),
        ("controller", summary.get("controller")),
        ("simulated", _fmt(summary["duration_s"], " s")),
        ("fell", _fmt(summary["fell"])),
        (
            "CoM error max / rms / final",
            " / ".join(
                _fmt(summary[k], " mm", 1e3, 3)
                for k in ("com_error_max_m", "com_error_rms_m", "com_error_final_m")
            ),
        ),
        ("hip error max", _fmt(summary["hip_error_max_deg"], " deg", 1.0, 3)),
        (
            "estimator error pos / rot",
            f"{_fmt(summary['estimator_position_error_max_m'], ' mm', 1e3, 3)} / {_fmt(summary['estimator_orientation_error_max_deg'], ' deg', 1.0, 3)}",
        ),
        ("QP failures", _fmt(summary["qp_failures"])),
        (
            "contacts lost / re-acquired",
            f"{_fmt(summary['contacts_lost'])} / {_fmt(summary.get('contacts_reacquired'))}",
        ),
        ("torque limit excess", _excess_text(summary.get("torque_limit_excess"))),
        (
            "controller tick p50 / p99",
            f"{_fmt(summary['controller_tick_us']['p50'], ' us', 1.0, 3)} / {_fmt(summary['controller_tick_us']['p99'], ' us', 1.0, 3)}",
        ),
        ("real-time factor", _fmt(summary["real_time_factor"], "x", 1.0, 3)),
    ]

    def cop_text(cop: list[float] | None) -> str:
        return "-" if cop is None else f"({cop[0] * 1e3:.1f}, {cop[1] * 1e3:.1f}) mm"

    for name, c in summary["contacts"].items():
        rows.append(
            (
                f"{name} fz min/max/final, CoP",
                f"{_fmt(c['fz_min'], ' N', 1, 4)} / {_fmt(c['fz_max'], ' N', 1, 4)} / {_fmt(c['fz_final'], ' N', 1, 4)}, {cop_text(c['cop_final'])}",
            )
        )
        if "fz_command_final" in c:
            rows.append(
                (
                    f"{name} commanded final",
                    f"{_fmt(c['fz_command_final'], ' N', 1, 4)}, {cop_text(c['cop_command_final'])}",
                )
            )
    for e in summary.get("contact_transitions") or []:
        name = e["end_effector"]
        if e["kind"] in ("loss", "reacquisition"):
            what = "lost" if e["kind"] == "loss" else "re-acquired"
            text = f"{e['time_s']:.3f} s"
            if "settled_load_N" in e:
                text += f", then load {_fmt(e['settled_load_N'], ' N', 1, 3)}, tilt {_fmt(e['tilt_deg'], ' deg', 1, 2)}"
            rows.append((f"{name or 'a contact'} {what}", text))
            continue
        if e["kind"] == "release":
            rows.append(
                (
                    f"{name} release",
                    f"{e['start_s']:.2f} - {e['end_s']:.2f} s, load {_fmt(e['load_before_N'], ' N', 1, 3)} -> {_fmt(e['load_after_N'], ' N', 1, 3)}",
                )
            )
            continue
        if e["contact_s"] is None:
            late = e["start_s"] >= summary["duration_s"]
            text = (
                f"scheduled at {e['start_s']:.2f} s, after the run's end"
                if late
                else f"from {e['start_s']:.2f} s: no contact made"
            )
            rows.append((f"{name} touch-down", text))
            continue
        rows.append(
            (
                f"{name} touch-down",
                f"contact {e['contact_s']:.3f} s, clearance {_fmt(e.get('clearance_m'), ' mm', 1e3, 3)}, "
                f"landed {_fmt(e['landed_error_m'], ' mm', 1e3, 2)} off, tilt {_fmt(e['tilt_deg'], ' deg', 1, 2)}, "
                f"load rise {_fmt(e.get('force_rise_s'), ' s', 1, 2)}, overshoot {_fmt(e.get('force_overshoot'), ' %', 100, 2)}",
            )
        )
    width = max(len(r[0]) for r in rows)
    for name, value in rows:
        out.write(f"  {name:<{width}}  {value}\n")


def _progress(stream):
    def report(t: float, duration: float, rtf: float) -> None:
        stream.write(f"\r  t = {t:6.2f} / {duration:.2f} s   real-time factor {rtf:5.2f}x ")
        stream.flush()

    return report


_RUN_OUTPUTS = ("--summary", "--log", "--plot", "--html")


def _cmd_run(args: argparse.Namespace) -> int:
    from .analysis import simulate
    from .config import load_scenario
    from .diagram import build_diagram
    from .resources import scenario_path

    why = _unwritable(args, _RUN_OUTPUTS) or _plot_format(args.plot)
    if why:
        return _fail(why)
    if args.port is not None and not 0 <= args.port <= 65535:
        return _fail(f"--port must be in 0..65535, got {args.port}")
    try:
        path = scenario_path(args.scenario)
        flags = {}
        if args.duration is not None:
            flags["--duration"] = f"duration={_yaml_number(args.duration)}"
        scenario = load_scenario(path, list(args.set or []), flags)
        if not scenario.description:
            scenario.description = Path(path).stem
        meshcat = None
        if args.meshcat or args.html:
            from pydrake.geometry import Meshcat, MeshcatParams

            meshcat = Meshcat(MeshcatParams(port=args.port)) if args.port is not None else Meshcat()
        station = build_diagram(scenario, meshcat=meshcat, interactive=args.meshcat)
    except (ConfigError, LookupError) as e:
        return _fail(str(e))
    except RuntimeError as e:  # e.g. no free Meshcat port
        return _fail(str(e).splitlines()[0])
    progress = _progress(sys.stderr) if sys.stderr.isatty() else None
    for note in station.notes:  # (what loading a described robot's model changed)
        print(f"note: {note}", file=sys.stderr, flush=True)
    if args.meshcat:
        print(f"Meshcat: {meshcat.web_url()}  (open it in a browser; Ctrl-C stops)", flush=True)
    print(f"running {scenario.description} for {scenario.duration:g} s", flush=True)
    if args.html:
        meshcat.StartRecording(set_visualizations_while_recording=bool(args.meshcat))
    try:
        result = simulate(
            station,
            scenario.duration,
            progress=progress,
            realtime_rate=1.0 if args.meshcat else 0.0,
            stop_on_fall=not args.meshcat,
        )
    except KeyboardInterrupt:
        sys.stderr.write("\ninterrupted\n")
        return 130
    if progress is not None:
        sys.stderr.write("\n")
    return _writing(lambda: _finish_run(args, path, result, meshcat))


def _finish_run(args: argparse.Namespace, path: Any, result: Any, meshcat: Any) -> int:
    """The summary table and the output files of a finished run; its exit code."""
    from .analysis import save_log, summarize

    if args.html:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        Path(args.html).write_text(meshcat.StaticHtml())
        print(f"replay written to {args.html}")
    summary = summarize(result)
    summary["scenario"] = Path(path).stem
    print_summary(summary)
    _write_json(args.summary, summary)
    if args.log:
        save_log(result, args.log)
    if args.plot:
        from .plots import plot_result

        plot_result(result, args.plot)
    if result.error:  # (the outputs hold what was reached)
        sys.stderr.write(f"toro-balance: error: {result.error}\n")
        return 1
    return 1 if (args.require_up and summary["fell"]) else 0


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(argv)
    except BrokenPipeError:
        # The reader went away (``toro-balance list | head``): stop quietly, and keep
        # Python from failing again when it flushes stdout at exit.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # as a shell reports a process ended by SIGPIPE


def _main(argv: list[str] | None) -> int:
    parser = _Parser(
        prog="toro-balance",
        description="Passivity-based multi-contact balancing of the humanoid TORO on Drake "
        "(Henze, Roa, Ott, IJRR 2016): scenarios, benchmarks, sweeps.",
        epilog="exit codes: 0 done, 1 the run failed (the simulation failed, or --require-up "
        "and a fall), 2 bad input, "
        "141 the output's reader went away. `toro-balance COMMAND --help` for a "
        "command's options.",
    )
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    sub.add_parser("list", help="scenarios with one-line descriptions")
    sub.add_parser("info", help="versions and the compiled core's cache")
    run = sub.add_parser("run", help="simulate a scenario headless")
    run.add_argument("scenario", help="a name from `toro-balance list` or a YAML file")
    run.add_argument("--duration", type=float, help="simulated time [s]")
    run.add_argument("--set", action="append", metavar="KEY=YAML", help="override a scenario key")
    run.add_argument("--summary", metavar="OUT.json", help="write the summary JSON")
    run.add_argument("--log", metavar="RUN.npz", help="write every logged signal")
    run.add_argument("--plot", metavar="FIG.png", help="draw the scenario's figure")
    run.add_argument("--require-up", action="store_true", help="exit 1 if the robot fell")
    run.add_argument(
        "--meshcat",
        action="store_true",
        help="watch live in Meshcat (real time, sliders, push button)",
    )
    run.add_argument("--html", metavar="REPLAY.html", help="write a self-contained Meshcat replay")
    run.add_argument(
        "--port", type=int, default=None, help="Meshcat port (default: first free from 7000)"
    )
    bench = sub.add_parser(
        "bench", help="performance figures (controller tick, QP, real-time factor)"
    )
    bench.add_argument("--json", metavar="OUT.json", help="write the figures as JSON")
    bench.add_argument("--quick", action="store_true", help="shorter runs (smoke test)")
    bench.add_argument(
        "--scenario",
        metavar="NAME_OR_YAML",
        help="only this scenario's controller tick and real-time factor (any robot), "
        "against the same robot under the plant's joint PD",
    )
    bench.add_argument(
        "--set", action="append", metavar="KEY=YAML", help="override a key of --scenario"
    )
    sweep = sub.add_parser(
        "sweep", help="parameter sweeps (pushes: largest survived push per direction)"
    )
    sweep.add_argument("what", choices=["pushes"])
    sweep.add_argument("--scenario", default="stand")
    sweep.add_argument("--directions", type=int, default=8)
    sweep.add_argument("--steps", type=int, default=6, help="bisection steps per direction")
    sweep.add_argument("--set", action="append", metavar="KEY=YAML")
    sweep.add_argument(
        "--scheduler", metavar="ADDRESS", help="a running Dask scheduler (default: a local cluster)"
    )
    sweep.add_argument("--workers", type=int, default=2, help="local cluster worker processes")
    sweep.add_argument(
        "--verify",
        type=int,
        default=0,
        metavar="K",
        help="also run K smaller pushes per direction (k/(K+1) of the largest survived)",
    )
    sweep.add_argument("--json", metavar="OUT.json")
    sweep.add_argument("--plot", metavar="POLAR.png")
    args = parser.parse_args(argv)
    why = (
        _unwritable(args, ("--json", "--plot")) or _plot_format(getattr(args, "plot", None))
        if args.command in ("bench", "sweep")
        else None
    )
    if why:
        return _fail(why)
    if args.command == "sweep":
        from .sweep import main as sweep_main

        if args.directions < 1 or args.steps < 1 or args.workers < 1:
            return _fail("--directions, --steps and --workers must be >= 1")
        if args.verify < 0:
            return _fail("--verify must be >= 0")
        try:
            from .config import load_scenario
            from .resources import scenario_path

            load_scenario(scenario_path(args.scenario), args.set or [])
        except (ConfigError, LookupError) as e:
            return _fail(str(e))
        try:
            result = sweep_main(args)
        except ConfigError as e:  # (what only the model can check: frames, joints)
            return _fail(str(e))

        def write_sweep() -> None:
            from .sweep import plot_sweep

            _write_json(args.json, result)
            if args.plot:
                plot_sweep(result, args.plot)

        return _writing(write_sweep)
    if args.command == "bench":
        from .bench import SimulationFailed
        from .bench import main as bench_main

        if args.set and args.scenario is None:
            return _fail("bench: --set needs --scenario")
        if args.scenario is not None:
            from .config import load_scenario
            from .resources import scenario_path

            try:
                load_scenario(scenario_path(args.scenario), args.set or [])
            except (ConfigError, LookupError) as e:
                return _fail(str(e))
        try:
            result = bench_main(args.quick, args.scenario, args.set)
        except ConfigError as e:
            return _fail(str(e))
        except SimulationFailed as e:
            sys.stderr.write(f"toro-balance: error: {e}\n")
            return 1
        return _writing(lambda: _write_json(args.json, result))
    if args.command == "list":
        return _cmd_list(args)
    if args.command == "info":
        return _cmd_info()
    if args.command == "run":
        return _cmd_run(args)
    parser.print_help()
    return 2


if __name__ == "__main__":
    sys.exit(main())
