"""Meshcat: live page, scene paths of the balancer's layers, self-contained replays,
and a real browser rendering a replay."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys

import numpy as np
import pytest
from conftest import CLI, ROOT, run_cli
from pydrake.geometry import Meshcat, MeshcatParams

from toro_balance.analysis import simulate
from toro_balance.config import load_scenario
from toro_balance.diagram import build_diagram
from toro_balance.resources import scenario_path

LAYERS = [
    "/toro_balance/com",
    "/toro_balance/com_desired",
    "/toro_balance/wrench_cmd/r_foot",
    "/toro_balance/wrench_cmd/l_foot",
    "/toro_balance/cop/r_foot",
    "/toro_balance/cop/l_foot",
    "/toro_balance/support_polygon",
]


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    meshcat = Meshcat(MeshcatParams(port=0))
    st = build_diagram(
        load_scenario(scenario_path("stand"), ["duration=0.3"]), meshcat=meshcat, interactive=True
    )
    meshcat.StartRecording()
    # Another process fetches the page while the scenario runs (the simulation holds
    # this process's GIL).
    code = f"import urllib.request, time; time.sleep(0.2); print(urllib.request.urlopen({meshcat.web_url()!r}, timeout=20).status)"
    fetch = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    simulate(st, 0.6)
    out, _ = fetch.communicate(timeout=60)
    status = int(out.strip() or 0)
    paths = {p: meshcat.HasPath(p) for p in LAYERS}
    sliders = meshcat.GetSliderNames()
    buttons = meshcat.GetButtonNames()
    meshcat.StopRecording()
    meshcat.PublishRecording()
    html = tmp_path_factory.mktemp("replay") / "stand.html"
    html.write_text(meshcat.StaticHtml())
    return status, paths, sliders, buttons, html


def test_page_is_served_and_layers_exist(replay):
    status, paths, sliders, buttons, _ = replay
    assert status == 200
    assert all(paths.values()), paths
    assert "CoM offset y [m]" in sliders and "push impulse [N s]" in sliders
    assert "Push" in buttons


def test_replay_is_self_contained(replay):
    text = replay[4].read_text()
    # No script, stylesheet, model or module fetched from the network.
    assert not re.search(r"<script[^>]+src=[\"']https?://", text)
    assert not re.search(r"<link[^>]+href=[\"']https?://", text)
    assert not re.search(r"import[^;]*from\s+[\"']https?://", text)
    assert not re.search(r"fetch\([\"']https?://", text)
    assert "animation" in text.lower()


def test_cli_writes_a_replay(tmp_path):
    out = tmp_path / "r.html"
    p = run_cli("run", "stand", "--duration", "0.2", "--html", str(out))
    assert p.returncode == 0, p.stderr
    assert out.stat().st_size > 100_000


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def test_headless_chromium_renders_the_robot(replay, tmp_path):
    browser = _chromium()
    if browser is None:
        pytest.skip(
            "chromium is not installed here (.ci/run installs Debian's chromium; apt failed or was skipped)"
        )
    shot = tmp_path / "shot.png"

    def command(attempt):
        return [
            browser,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--use-gl=swiftshader",
            "--enable-unsafe-swiftshader",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-extensions",
            "--disable-breakpad",
            "--disable-crash-reporter",
            "--mute-audio",
            "--disable-features=Translate,MediaRouter,OptimizationHints",
            # A fresh profile per attempt: a stalled first attempt's leftovers would
            # hold the profile's lock and stall the retry too.
            f"--user-data-dir={tmp_path / f'profile{attempt}'}",
            "--window-size=800,600",
            "--virtual-time-budget=5000",
            "--timeout=30000",
            f"--screenshot={shot}",
            replay[4].as_uri(),
        ]

    # Chromium occasionally stalls on this machine (seen in 2 of ~6 fresh-clone CI runs,
    # never when run alone, where it takes ~7 s): up to three attempts of 80 s, each
    # with a fresh profile and its whole process group killed on a stall.
    p = None
    stalls = []
    for attempt in range(3):
        proc = subprocess.Popen(
            command(attempt),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        try:
            out, err = proc.communicate(timeout=80)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            _, err = proc.communicate()
            stalls.append((err or "")[-600:])
            continue
        p = subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
        break
    assert p is not None, "headless chromium stalled three times (80 s each); stderr tails:\n" + (
        "\n---\n".join(stalls)
    )
    assert shot.exists(), p.stderr[-2000:]
    from matplotlib import image

    img = image.imread(str(shot))[:, :, :3]
    # A rendered 3D canvas: many distinct colours (not a blank page), and a region in
    # the middle (where the robot stands) that differs from the background colour.
    colours = np.unique((img * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 50
    h, w, _ = img.shape
    centre = img[h // 4 : 3 * h // 4, 2 * w // 5 : 3 * w // 5]
    corner = img[5:40, 5:40].reshape(-1, 3).mean(axis=0)
    assert np.abs(centre - corner).sum(axis=2).max() > 0.3
    # The default camera frames the robot (front left, 3 m): its blue legs and dark
    # joints (nothing else in the scene has those colours) span over a quarter of the
    # picture's height, around its middle; from 10 m they would span less than 10 %.
    r, b = img[..., 0], img[..., 2]
    robot = ((b > 0.45) & (b - r > 0.25)) | (img.max(axis=2) < 0.3)
    robot[:25] = False  # (Meshcat's "Open Controls" bar)
    ys, xs = np.nonzero(robot)
    assert robot.mean() > 0.002
    assert (ys.max() - ys.min()) / h > 0.25
    assert 0.2 < ys.mean() / h < 0.8 and 0.2 < xs.mean() / w < 0.8


def test_force_arrows_draw_the_weight_shorter_than_the_robot():
    """Measured (Drake's ContactVisualizer) and commanded forces share one scale, at
    which TORO's weight is less than its height (1.7 m)."""
    from toro_balance.systems import visualization as vis

    assert vis.FORCE_SCALE == 1.0 / vis.NEWTONS_PER_METER
    assert 76.4 * 9.81 / vis.NEWTONS_PER_METER < 1.7


def test_live_example_is_importable():
    p = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "live_meshcat.py"), "--help"],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0 and "meshcat" in p.stdout.lower()


def test_live_mode_prints_the_url_and_ctrl_c_exits_cleanly():
    import signal
    import time

    p = subprocess.Popen(
        [
            *CLI,
            "run",
            "stand",
            "--meshcat",
            "--port",
            "0",
            "--duration",
            "30",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    lines = []
    for line in p.stdout:  # wait until the simulation runs
        lines.append(line)
        if line.startswith("running"):
            break
    # (3 s for the simulation loop to start: with 1 s the test once failed under the
    # full suite's load with exit code 1; its cause was not found.)
    time.sleep(3.0)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    out = "".join(lines) + out
    assert "Meshcat: http://" in out
    assert p.returncode == 130
    assert "interrupted" in err and "Traceback" not in err
