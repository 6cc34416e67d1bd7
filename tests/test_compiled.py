"""The compiled core is the core: ``NUMBA_DISABLE_JIT=1`` runs the same functions as
Python and a closed loop gives the same results (core/_jit.py)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import CLI

# Compiled and interpreted code evaluate the same expressions, but numba's BLAS and
# numpy's may sum in another order (a few ulps per product), and the stiff contact of the
# closed loop amplifies that: over 0.25 s of tracking the logs differed by up to 5e-7 of
# each signal's scale (measured; actuation, 5e-5 N m). A semantic difference between the
# two (a branch taken differently) shows at the scale of the signal itself.
REL = 1e-5


def _log(tmp_path, name: str, disable_jit: bool) -> dict[str, np.ndarray]:
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1" if disable_jit else "0"}
    out = tmp_path / f"{name}_{int(disable_jit)}.npz"
    p = subprocess.run(
        [*CLI, "run", name, "--duration", "0.25", "--log", str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    assert p.returncode == 0, p.stderr
    with np.load(out) as data:
        return {k: data[k] for k in data.files}


@pytest.mark.slow
@pytest.mark.parametrize("name", ["tracking", "box_lift"])
def test_uncompiled_core_gives_the_same_closed_loop(tmp_path, name):
    """``tracking`` runs the feed-forward, ``box_lift`` a free end effector (its pinned
    wrench) and the torque rows: every logged signal but the tick's wall time agrees."""
    compiled = _log(tmp_path, name, disable_jit=False)
    python = _log(tmp_path, name, disable_jit=True)
    assert compiled.keys() == python.keys()
    timing = {"diagnostics"}  # holds tick_time_s and the QP's solve time
    compared = 0
    for key, a in compiled.items():
        b = python[key]
        assert a.shape == b.shape, key
        if key in timing:
            continue
        scale = max(1.0, float(np.abs(a).max()))
        np.testing.assert_allclose(b, a, rtol=0, atol=REL * scale, err_msg=key)
        compared += 1
    assert compared >= 5


def test_the_jit_switch_is_numbas():
    """Under NUMBA_DISABLE_JIT=1 the core functions are the plain Python ones."""
    code = (
        "from toro_balance.core import rotation, balance\n"
        "from toro_balance import compiled\n"
        "print(type(rotation.quat_to_matrix).__name__, type(balance.balance_qp).__name__)\n"
        "print(compiled.status())\n"
    )
    for flag, kind in (("1", "function"), ("0", "CPUDispatcher")):
        p = subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            env={**os.environ, "NUMBA_DISABLE_JIT": flag},
            check=True,
        )
        first, status = p.stdout.splitlines()
        assert first == f"{kind} {kind}"
        assert status.startswith("python:" if flag == "1" else "numba")


def _run_pkg(root, env_extra: dict[str, str]) -> str:
    env = {**os.environ, "PYTHONPATH": str(root), "NUMBA_DISABLE_JIT": "0", **env_extra}
    env.pop("NUMBA_CACHE_DIR", None)
    p = subprocess.run(
        [sys.executable, "-c", "from pkg.caller import g; print(g(1.0))"],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    return p.stdout.strip()


def test_an_edited_callee_in_another_file_invalidates_its_callers_cache(tmp_path):
    """A caller compiled and cached with a callee from another file of its folder is
    recompiled after the callee's file changes (core/_jit.py keys the cache on the
    folder's sources). The control: numba's own ``cache=True``, keyed on the caller's file
    only, keeps the stale machine code (the mechanism of the failure it replaces)."""
    for kind, decorator in (
        ("folder", "from toro_balance.core._jit import jit"),
        ("numba", "import numba\njit = numba.njit(cache=True)"),
    ):
        pkg = tmp_path / kind / "pkg"
        pkg.mkdir(parents=True)
        (pkg / "__init__.py").write_text("")
        (pkg / "deco.py").write_text(decorator + "\n")
        (pkg / "callee.py").write_text(
            "from .deco import jit\n\n@jit\ndef f(x):\n    return x + 1.0\n"
        )
        (pkg / "caller.py").write_text(
            "from .deco import jit\nfrom .callee import f\n\n@jit\ndef g(x):\n    return f(x) * 10.0\n"
        )
        assert _run_pkg(tmp_path / kind, {}) == "20.0"
        assert list(pkg.glob("__pycache__/caller.g-*.nbi")), "the caller was not cached"
        (pkg / "callee.py").write_text(
            "from .deco import jit\n\n@jit\ndef f(x):\n    return x + 2.0\n"
        )
        expected = "30.0" if kind == "folder" else "20.0"
        assert _run_pkg(tmp_path / kind, {}) == expected, kind
