"""The compiler of ``core``'s hot functions: numba's ``njit``, cached on disk.

Every function decorated with :func:`jit` is plain numpy-style Python; numba compiles it
on its first call with a given argument signature and keeps the machine code in its
cache (next to the source in ``__pycache__``, or in the user's cache directory when
the installed package is read-only; ``NUMBA_CACHE_DIR`` overrides both). With
``NUMBA_DISABLE_JIT=1`` the same functions run as Python.

Floating-point semantics follow numpy's: ``error_model="numpy"`` makes a division by
zero give inf or NaN instead of raising, and no ``fastmath`` reassociation is allowed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

F = TypeVar("F", bound=Callable[..., Any])


def jit(fn: F) -> F:
    """Compile ``fn`` with numba in nopython mode, cached on disk."""
    return cast(F, numba.njit(cache=True, error_model="numpy")(fn))
