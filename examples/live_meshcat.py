"""Watch a scenario live in Meshcat from the Python API.

    python examples/live_meshcat.py [--scenario stand] [--duration 30]

Prints the Meshcat URL. The page has sliders for the desired CoM offset and a push
button (direction, impulse). Layers under /toro_balance (commanded wrenches, CoM, CoPs,
support polygon) can be toggled in the scene tree. Ctrl-C stops.
"""

from __future__ import annotations

import argparse

from pydrake.all import Meshcat, Simulator

from toro_balance.config import load_scenario
from toro_balance.diagram import build_diagram
from toro_balance.resources import scenario_path


def main() -> None:
    ap = argparse.ArgumentParser(description="TORO balancing live in Meshcat")
    ap.add_argument("--scenario", default="stand")
    ap.add_argument("--duration", type=float, default=30.0)
    args = ap.parse_args()
    meshcat = Meshcat()
    scenario = load_scenario(scenario_path(args.scenario), [f"duration={args.duration}"])
    station = build_diagram(scenario, meshcat=meshcat, interactive=True)
    print(f"open {meshcat.web_url()}")
    sim = Simulator(station.diagram)
    sim.set_target_realtime_rate(1.0)
    try:
        sim.AdvanceTo(args.duration)
    except KeyboardInterrupt:
        print("stopped")


if __name__ == "__main__":
    main()
