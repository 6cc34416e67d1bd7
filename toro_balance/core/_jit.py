"""The compiler of ``core``'s hot functions: numba's ``njit``, cached on disk.

Every function decorated with :func:`jit` is plain numpy-style Python; numba compiles it
on its first call with a given argument signature and keeps the machine code in its
cache (next to the source in ``__pycache__``, or in the user's cache directory when
the installed package is read-only; ``NUMBA_CACHE_DIR`` overrides both). With
``NUMBA_DISABLE_JIT=1`` the same functions run as Python.

The cache is keyed on every source file of the function's folder, not only its own:
numba's own key (the function's file) lets a caller in one file keep the machine code it
inlined from a callee in another file after that callee changed, a stale caller that
can return wrong values or crash in numba's runtime. Here an edit of any file of
``core/`` invalidates every cached function of ``core/`` (:func:`folder_stamp`).

Floating-point semantics follow numpy's: ``error_model="numpy"`` makes a division by
zero give inf or NaN instead of raising, and no ``fastmath`` reassociation is allowed.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any, TypeVar, cast

import numba
from numba.core import caching

F = TypeVar("F", bound=Callable[..., Any])


@cache
def folder_stamp(folder: str) -> bytes:
    """SHA-256 over the names and contents of every ``*.py`` file in ``folder`` (sorted):
    the cache key of the functions compiled from that folder."""
    h = hashlib.sha256()
    for path in sorted(Path(folder).glob("*.py")):
        h.update(path.name.encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.digest()


class _FolderStamp:
    """A numba cache locator's source stamp: the folder's (:func:`folder_stamp`)."""

    _py_file: str

    def get_source_stamp(self) -> bytes:
        return folder_stamp(os.path.dirname(os.path.abspath(self._py_file)))


# numba's three locators for functions in regular source files, in numba's order (a user
# directory NUMBA_CACHE_DIR, next to the source, the user's cache directory), each keyed
# on the folder.
class _UserProvided(_FolderStamp, caching.UserProvidedCacheLocator):
    pass


class _InTree(_FolderStamp, caching.InTreeCacheLocator):
    pass


class _UserWide(_FolderStamp, caching.UserWideCacheLocator):
    pass


class _FolderCacheImpl(caching.CompileResultCacheImpl):
    _locator_classes = [_UserProvided, _InTree, _UserWide]


class _FolderCache(caching.FunctionCache):
    _impl_class = _FolderCacheImpl


def jit(fn: F) -> F:
    """Compile ``fn`` with numba in nopython mode, cached on disk under the key of its
    folder's sources."""
    dispatcher: Any = numba.njit(error_model="numpy")(fn)
    if isinstance(dispatcher, numba.core.dispatcher.Dispatcher):  # (not under DISABLE_JIT)
        # numba's Dispatcher.enable_caching, with this cache class.
        cache: Any = _FolderCache(dispatcher.py_func)  # type: ignore[no-untyped-call]
        setattr(dispatcher, "_cache", cache)  # noqa: B010
    return cast(F, dispatcher)
