"""Shared fixtures and helpers for the test suite."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
PARAMS = json.loads((ROOT / "models" / "toro" / "parameters.json").read_text())


CLI = [sys.executable, "-m", "toro_balance.cli"]


def run_cli(*args: str, cwd=None, timeout: float = 600) -> subprocess.CompletedProcess:
    """``toro-balance ARGS`` in a subprocess (text output captured)."""
    return subprocess.run([*CLI, *args], capture_output=True, text=True, cwd=cwd, timeout=timeout)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20161201)


def run_scenario(name: str, *overrides: str, duration: float | None = None):
    """Load ``diagrams/NAME.yaml`` with overrides, build, simulate; return (result, summary)."""
    from toro_balance.analysis import simulate, summarize
    from toro_balance.config import load_scenario
    from toro_balance.diagram import build_diagram
    from toro_balance.resources import scenario_path

    ov = list(overrides)
    if duration is not None:
        ov.append(f"duration={duration}")
    scenario = load_scenario(scenario_path(name), ov)
    station = build_diagram(scenario)
    result = simulate(station, scenario.duration)
    return result, summarize(result)
