"""A wheel built from the repository carries models/ and diagrams/ and runs a scenario
from outside the checkout."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import venv
import zipfile

import pytest
from conftest import ROOT

from toro_balance._native.build import find_compiler


@pytest.mark.slow
def test_wheel_installs_and_runs_outside_checkout(tmp_path):
    dist = tmp_path / "dist"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert build.returncode == 0, build.stderr
    (wheel,) = dist.glob("*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "toro_balance/_data/models/toro/toro.sdf" in names
    assert "toro_balance/_data/models/package.xml" in names
    assert "toro_balance/_data/diagrams/stand.yaml" in names
    # With a C compiler on the machine the wheel carries the compiled kernel.
    if find_compiler() is not None:
        assert "toro_balance/_native/libtorotick.so" in names

    # A fresh venv; its dependencies (drake, numpy, ...) come from the test venv through a
    # .pth file so the test does not download them again.
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    site = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    with open(os.path.join(site, "outer.pth"), "w") as f:
        f.write(sysconfig.get_paths()["purelib"] + "\n")
    inst = subprocess.run(
        [str(py), "-m", "pip", "install", "-q", "--no-deps", str(wheel)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert inst.returncode == 0, inst.stderr
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    run = subprocess.run(
        [
            str(env_dir / "bin" / "toro-balance"),
            "run",
            "stand",
            "--duration",
            "0.3",
            "--summary",
            "s.json",
        ],
        capture_output=True,
        text=True,
        cwd=work,
        env=env,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr
    s = json.loads((work / "s.json").read_text())
    assert s["fell"] is False

    # It really ran the installed copy, not the checkout ...
    def installed(code):
        return subprocess.run(
            [str(py), "-c", code], capture_output=True, text=True, cwd=work, env=env
        ).stdout

    assert str(ROOT) not in installed("import toro_balance; print(toro_balance.__file__)")
    # ... and that copy runs the compiled kernel it carries.
    if find_compiler() is not None:
        kernel = installed("from toro_balance import kernel; print(kernel.status())")
        assert kernel.startswith("native:") and str(ROOT) not in kernel, kernel
