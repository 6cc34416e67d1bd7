"""A wheel built from the repository is pure Python, carries models/ and diagrams/, and
runs a scenario from outside the checkout, also from a read-only site-packages."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile

import pytest
from conftest import ROOT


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
    assert wheel.name.endswith("-py3-none-any.whl"), wheel.name
    names = zipfile.ZipFile(wheel).namelist()
    # Pure Python: no compiled code and no C source (core is compiled by numba at run time).
    assert not [n for n in names if n.endswith((".c", ".so", ".pyd", ".dll"))]
    assert "toro_balance/_data/models/toro/toro.sdf" in names
    assert "toro_balance/_data/models/package.xml" in names
    assert "toro_balance/_data/diagrams/stand.yaml" in names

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
    # ... with core compiled: numba cached it beside the installed sources.
    info = installed("from toro_balance import compiled; print(compiled.status())")
    assert info.startswith("numba") and site in info, info

    # A read-only site-packages (a system install): numba caches in the user's cache
    # directory instead, and the run still works. Emulated with a read-only bind mount in
    # a private mount namespace (root can write anywhere else).
    if not (shutil.which("unshare") and os.geteuid() == 0):
        pytest.skip("no unshare as root for a read-only site-packages")
    home = tmp_path / "home"
    home.mkdir()
    ro_env = {**env, "HOME": str(home)}
    ro_env.pop("NUMBA_CACHE_DIR", None)
    script = (
        f"mount --bind {site} {site} && mount -o remount,bind,ro {site} && "
        f"! touch {site}/probe 2>/dev/null && "
        f"{env_dir / 'bin' / 'toro-balance'} run stand --duration 0.05 --summary ro.json && "
        f"{py} -c 'from toro_balance import compiled; print(compiled.status())'"
    )
    ro = subprocess.run(
        ["unshare", "-m", "sh", "-c", script],
        capture_output=True,
        text=True,
        cwd=work,
        env=ro_env,
        timeout=900,
    )
    if ro.returncode != 0 and "mount" in ro.stderr:
        pytest.skip(f"no private read-only mount here: {ro.stderr.strip()}")
    assert ro.returncode == 0, ro.stderr
    assert json.loads((work / "ro.json").read_text())["fell"] is False
    status = ro.stdout.strip().splitlines()[-1]
    assert status.startswith("numba") and site not in status and str(home) in status, status
