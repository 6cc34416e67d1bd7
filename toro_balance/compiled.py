"""Where the compiled ``core`` functions come from: numba's on-disk cache.

``core._jit.jit`` compiles each hot function on its first call and caches the machine
code; :func:`status` says whether compilation is on and where the cache lives, for
``toro-balance info`` and the bench.
"""

from __future__ import annotations

import os


def cache_dir() -> str:
    """The directory numba caches ``core``'s machine code in (numba's own choice: next
    to the source when writable, else the user's cache directory; ``NUMBA_CACHE_DIR``
    overrides both)."""
    from .core import rotation  # noqa: PLC0415

    return str(rotation.quat_to_matrix._cache._cache_path)


def status() -> str:
    """'numba X: cache DIR', or 'python: NUMBA_DISABLE_JIT=1' when compilation is off."""
    if os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        return "python: NUMBA_DISABLE_JIT=1 (core runs uncompiled)"
    import numba  # noqa: PLC0415

    return f"numba {numba.__version__}: cache {cache_dir()}"
