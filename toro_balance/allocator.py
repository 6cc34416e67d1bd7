"""The command line's memory allocator: mimalloc, preloaded, where it is installed.

Drake's contact solver allocates and frees about 2,600 heap blocks in every 1 ms step of
the plant. Under glibc's allocator that is 11 % of all the instructions a closed-loop
``stand`` runs; under mimalloc (the ``cmeel-mimalloc`` package, a dependency on Linux
x86_64) the same simulation runs about 13 % faster, with the same results bit for bit
(docs/performance.md). An allocator has to be in place before the process starts, so
the command line (``toro-balance``, ``python -m toro_balance.demo``) starts itself once
more with ``LD_PRELOAD`` naming the library, before it imports anything heavy. The
restarted process puts ``LD_PRELOAD`` back as it was, so the programs it starts (a
compiler, a browser) do not inherit the allocator; the sweep's local Dask workers,
Python processes that simulate, are started under it (:func:`preload_for_children`).

``TORO_BALANCE_ALLOCATOR`` chooses:

- ``auto`` (default): mimalloc when its library is installed, else the system's
  allocator, silently. An ``LD_PRELOAD`` that already names an allocator (a library
  with ``malloc`` in its name) is left as it is: the user chose.
- ``mimalloc``: mimalloc or a one-line error (exit code 2).
- ``system``: the system's allocator.

Your own scripts get it with ``LD_PRELOAD=$(python -m toro_balance.allocator) python
script.py``; ``python -m toro_balance.allocator`` prints the library's path (exit code 1
and nothing on stdout where it is not installed). A tool that follows the process it
started (a profiler, valgrind) sees the restart as an ``exec``: preload the library
yourself that way (nothing restarts then), or set ``TORO_BALANCE_ALLOCATOR=system``.

Standard library only: this runs before the rest of the package is imported.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

ENV = "TORO_BALANCE_ALLOCATOR"
CHOICES = ("auto", "mimalloc", "system")
_DIST = "cmeel-mimalloc"
# Set in the environment of the restarted process: it never restarts again, even where
# the dynamic loader could not preload the library (it warns, and the process goes on).
# Its value is LD_PRELOAD as it was before ("" for unset).
_RESTARTED = "_TORO_BALANCE_ALLOCATOR_RESTARTED"


class AllocatorError(RuntimeError):
    """``TORO_BALANCE_ALLOCATOR`` asks for what cannot be had; the message says why."""


def choice(environ: dict[str, str] | os._Environ[str] | None = None) -> str:
    """The validated ``TORO_BALANCE_ALLOCATOR`` (``auto`` when unset or empty)."""
    env = os.environ if environ is None else environ
    value = env.get(ENV, "").strip().lower() or "auto"
    if value not in CHOICES:
        raise AllocatorError(f"{ENV}={env.get(ENV)!r}: must be one of {', '.join(CHOICES)}")
    return value


def library_path() -> str | None:
    """The installed mimalloc shared library (``cmeel-mimalloc`` puts it in
    ``cmeel.prefix/lib`` of its site-packages), or None. Found by a look at the paths,
    not through ``importlib.metadata``: its import alone took 40 ms, at every start of
    the command line and again in the restarted process."""
    if not sys.platform.startswith("linux"):
        return None
    for entry in sys.path:
        lib = os.path.join(entry or ".", "cmeel.prefix", "lib")
        try:
            names = sorted(os.listdir(lib))
        except OSError:
            continue
        for name in names:  # libmimalloc.so.N (not the unversioned link, nor .so.N.M)
            if name.startswith("libmimalloc.so.") and name.count(".") == 2:
                path = os.path.join(lib, name)
                if os.path.isfile(path):
                    return os.path.realpath(path)
    return None


def version() -> str | None:
    from importlib import metadata  # (only for reports: see library_path)

    try:
        return metadata.version(_DIST)
    except metadata.PackageNotFoundError:
        return None


def _maps() -> list[str]:
    """The paths of the files mapped into this process (Linux), [] where unknown."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as f:
            fields = [line.split(None, 5) for line in f]
    except OSError:
        return []
    return [x[5].strip() for x in fields if len(x) == 6]  # (anonymous maps have no path)


def _mapped(path: str) -> bool:
    """Whether ``path`` (a real path) is mapped into this process."""
    return path in _maps()


# Allocators that serve a process when preloaded: a name in the file name -> reported.
_KNOWN = ("mimalloc", "jemalloc", "tcmalloc")


def active() -> str:
    """The allocator serving this process: ``"mimalloc"``, ``"jemalloc"`` or
    ``"tcmalloc"`` when such a library is mapped (it was preloaded: it serves every
    allocation), else ``"system"``."""
    return _serving(_maps())


def _serving(maps: list[str]) -> str:
    for path in maps:
        name = os.path.basename(path)
        for known in _KNOWN:
            if name.startswith(f"lib{known}"):
                return known
    return "system"


def describe() -> dict[str, str | None]:
    """For reports: the allocator in use; the version and library of this package's
    mimalloc when that is the one."""
    maps = _maps()
    ours = library_path()
    own = ours is not None and ours in maps
    return {
        "allocator": _serving(maps),
        "version": version() if own else None,
        "library": ours if own else None,
        "choice": os.environ.get(ENV, "") or "auto",
    }


def _prepended(path: str, preload: str | None) -> str:
    """LD_PRELOAD naming ``path`` first, then what ``preload`` named."""
    return f"{path}:{preload}" if preload else path


def restart_command(
    environ: dict[str, str] | os._Environ[str] | None = None, restarted: bool = False
) -> tuple[list[str], dict[str, str]] | None:
    """The argv and environment to restart this process with mimalloc preloaded, or None
    when it goes on as it is: mimalloc already in place, not wanted, not installed, an
    allocator preloaded by the user, or ``restarted`` (this is the restarted process).

    Raises:
        AllocatorError: ``TORO_BALANCE_ALLOCATOR`` is not one of :data:`CHOICES`, or is
            ``mimalloc`` where it cannot be had.
    """
    env = dict(os.environ if environ is None else environ)
    want = choice(env)
    if want == "system":
        return None
    path = library_path()
    if path is not None and _mapped(path):
        return None
    preload = env.get("LD_PRELOAD", "")
    if want == "mimalloc":
        if path is None:
            raise AllocatorError(
                f"{ENV}=mimalloc: the {_DIST} package is not installed (Linux only)"
            )
        if restarted:
            raise AllocatorError(f"{ENV}=mimalloc: the dynamic loader did not preload {path}")
        if "malloc" in preload:
            raise AllocatorError(
                f"{ENV}=mimalloc: LD_PRELOAD already names an allocator ({preload})"
            )
    if path is None or restarted or "malloc" in preload:
        return None
    argv = list(getattr(sys, "orig_argv", []))
    if not sys.executable or not argv:
        return None
    env["LD_PRELOAD"] = _prepended(path, preload)
    env[_RESTARTED] = preload
    return argv, env


def use_mimalloc(prog: str = "toro-balance") -> None:
    """Restart this process under mimalloc when :func:`restart_command` says so (the
    call does not return then); otherwise return. Call it first thing in a program's
    entry point, never from a library: it replaces the process. Where
    ``TORO_BALANCE_ALLOCATOR`` asks for what cannot be had (:class:`AllocatorError`)
    the program stops with one line, ``PROG: error: ...``, and exit code 2.
    """
    try:
        _use_mimalloc()
    except AllocatorError as e:
        sys.stderr.write(f"{prog}: error: {e}\n")
        raise SystemExit(2) from None


def _use_mimalloc() -> None:
    before = os.environ.pop(_RESTARTED, None)
    restarted = before is not None
    if restarted:  # LD_PRELOAD as it was: what this process starts does not inherit it
        if before:
            os.environ["LD_PRELOAD"] = before
        else:
            os.environ.pop("LD_PRELOAD", None)
    cmd = restart_command(restarted=restarted)
    if cmd is None:
        return
    argv, env = cmd
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        os.execve(sys.executable, argv, env)
    except OSError:
        return  # (not restartable here: go on with the system's allocator)


@contextlib.contextmanager
def preload_for_children() -> Iterator[None]:
    """Within the block, processes started from this one inherit mimalloc when it
    serves this process (``LD_PRELOAD`` set for the block, then put back)."""
    path = library_path()
    if path is None or not _mapped(path):
        yield
        return
    before = os.environ.get("LD_PRELOAD")
    os.environ["LD_PRELOAD"] = _prepended(path, before)
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("LD_PRELOAD", None)
        else:
            os.environ["LD_PRELOAD"] = before


def main() -> int:
    path = library_path()
    if path is None:
        sys.stderr.write(f"toro_balance.allocator: {_DIST} is not installed (Linux only)\n")
        return 1
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
