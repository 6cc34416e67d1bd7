"""Compile ``tick.c`` into the shared library that ``toro_balance.kernel`` loads.

Standard library only: ``hatch_build.py`` runs it when the package is built or
installed (``pip install .`` / ``pip install -e .``), and in a checkout
``python -m toro_balance._native.build`` rebuilds it after an edit of ``tick.c``.
The library records a hash of the source it was built from; the loader refuses a
library whose hash differs from the ``tick.c`` beside it (and the numpy path runs).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "tick.c"
LIBRARY = "libtorotick.so"
FLAGS = ["-O3", "-std=c11", "-ffp-contract=off", "-shared", "-fPIC"]


def source_hash(source: Path = SOURCE) -> str:
    """First 16 hex digits of the SHA-256 of ``tick.c``."""
    return hashlib.sha256(source.read_bytes()).hexdigest()[:16]


def find_compiler() -> str | None:
    """``$CC``, else the first of cc, gcc, clang on PATH."""
    cc = os.environ.get("CC")
    if cc:
        return cc
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return path
    return None


def compile_kernel(out_dir: Path = HERE, extra: tuple[str, ...] = ()) -> tuple[Path | None, str]:
    """Build ``LIBRARY`` in ``out_dir`` (``extra``: more compiler flags). Returns (its
    path, the command) or (None, why)."""
    cc = find_compiler()
    if cc is None:
        return None, "no C compiler found (set CC)"
    out = Path(out_dir) / LIBRARY
    tmp = out.with_suffix(".so.tmp")
    cmd = [
        cc,
        *FLAGS,
        *extra,
        f'-DTB_SOURCE_HASH="{source_hash()}"',
        "-o",
        str(tmp),
        str(SOURCE),
        "-lm",
    ]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    except (OSError, subprocess.SubprocessError) as e:
        return None, f"{cc} could not run: {e}"
    if done.returncode != 0 and "-DTB_NO_CLONES" not in extra:
        # A toolchain without function multiversioning (no ifunc, e.g. musl): the
        # baseline build alone, which gives the same results (tick.c, TB_HOT).
        return compile_kernel(out_dir, (*extra, "-DTB_NO_CLONES"))
    if done.returncode != 0:
        return None, f"{' '.join(cmd)} failed: {done.stderr.strip()[:500]}"
    os.replace(tmp, out)  # atomic: a running process keeps its mapped copy
    return out, " ".join(cmd)


if __name__ == "__main__":
    path, message = compile_kernel()
    print(message if path is None else f"built {path}")
    sys.exit(0 if path is not None else 1)
