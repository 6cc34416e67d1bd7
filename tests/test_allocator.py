"""The command line's allocator (allocator.py): when it restarts under mimalloc, with what,
and that the restarted program really runs under it."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from conftest import CLI

from toro_balance import allocator
from toro_balance.allocator import ENV, AllocatorError, choice, restart_command

HAVE_MIMALLOC = allocator.library_path() is not None


@pytest.fixture
def fake_library(tmp_path, monkeypatch):
    """A mimalloc library that exists and is not mapped into this process."""
    lib = tmp_path / "libmimalloc.so.3"
    lib.write_bytes(b"")
    monkeypatch.setattr(allocator, "library_path", lambda: str(lib))
    return str(lib)


def test_the_choice_is_validated_and_named():
    assert choice({}) == "auto"
    assert choice({ENV: ""}) == "auto"
    assert choice({ENV: " System "}) == "system"
    with pytest.raises(AllocatorError, match=f"{ENV}='jemalloc': must be one of auto, mimalloc"):
        choice({ENV: "jemalloc"})


def test_auto_restarts_with_the_library_preloaded(fake_library):
    argv, env = restart_command({"PATH": "/bin"})
    assert argv == list(sys.orig_argv)
    assert env["LD_PRELOAD"] == fake_library
    assert env["PATH"] == "/bin"  # the rest of the environment is passed on
    # A preload that is not an allocator stays, after the library.
    _, env = restart_command({"LD_PRELOAD": "/opt/libtrace.so"})
    assert env["LD_PRELOAD"] == f"{fake_library}:/opt/libtrace.so"


def test_no_restart_when_not_wanted_or_already_done(fake_library):
    assert restart_command({ENV: "system"}) is None
    assert restart_command({}, restarted=True) is None  # never twice
    # An allocator the user preloaded is theirs.
    assert restart_command({"LD_PRELOAD": "/usr/lib/libjemalloc.so.2"}) is None


def test_asking_for_mimalloc_where_it_cannot_be_had_is_one_clear_error(fake_library, monkeypatch):
    with pytest.raises(AllocatorError, match="did not preload"):
        restart_command({ENV: "mimalloc"}, restarted=True)
    with pytest.raises(AllocatorError, match="LD_PRELOAD already names an allocator"):
        restart_command({ENV: "mimalloc", "LD_PRELOAD": "/usr/lib/libtcmalloc.so.4"})
    monkeypatch.setattr(allocator, "library_path", lambda: None)
    assert restart_command({}) is None  # auto: the system's allocator, silently
    with pytest.raises(AllocatorError, match="cmeel-mimalloc package is not installed"):
        restart_command({ENV: "mimalloc"})


def _info(**env: str) -> subprocess.CompletedProcess:
    full = {k: v for k, v in os.environ.items() if k not in (ENV, "LD_PRELOAD")}
    return subprocess.run(
        [*CLI, "info"], capture_output=True, text=True, env={**full, **env}, timeout=120
    )


@pytest.mark.skipif(not HAVE_MIMALLOC, reason="cmeel-mimalloc is not installed here")
def test_the_program_restarts_under_mimalloc_once():
    p = _info()
    assert p.returncode == 0, p.stderr
    line = next(x for x in p.stdout.splitlines() if x.startswith("allocator"))
    # "mimalloc" is what /proc/self/maps of the running program says, not the choice.
    assert line.split()[1] == "mimalloc" and allocator.library_path() in line
    assert p.stderr == ""  # (the loader preloaded it without a warning)
    p = _info(**{ENV: "system"})
    assert p.returncode == 0, p.stderr
    assert "allocator     system;" in p.stdout


def test_a_bad_choice_stops_the_program_with_one_line():
    p = _info(**{ENV: "fast"})
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [
        f"toro-balance: error: {ENV}='fast': must be one of auto, mimalloc, system"
    ]
    # The demo checks it first too, before its heavy imports and any simulation.
    env = {**os.environ, ENV: "fast"}
    p = subprocess.run(
        [sys.executable, "-m", "toro_balance.demo", "--out", "unused"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [
        f"toro_balance.demo: error: {ENV}='fast': must be one of auto, mimalloc, system"
    ]


def test_calls_from_python_never_restart(monkeypatch, capsys):
    # cli.main(argv) from a script or a test runs in the caller's process as it is.
    from toro_balance import cli

    monkeypatch.setattr(allocator, "use_mimalloc", lambda *a: pytest.fail("restarted"))
    assert cli.main(["info"]) == 0
    assert "allocator" in capsys.readouterr().out


def test_the_restarted_process_puts_ld_preload_back(fake_library, monkeypatch):
    # What the restarted program starts (a compiler, a browser) does not inherit the
    # allocator: LD_PRELOAD is what it was before the restart.
    monkeypatch.setattr(allocator, "_mapped", lambda path: True)  # (it is in place)
    for before, after in (("", None), ("/opt/libtrace.so", "/opt/libtrace.so")):
        monkeypatch.setenv("LD_PRELOAD", f"{fake_library}:{before}" if before else fake_library)
        monkeypatch.setenv(allocator._RESTARTED, before)
        allocator.use_mimalloc()  # (returns: nothing to restart)
        assert os.environ.get("LD_PRELOAD") == after
        assert allocator._RESTARTED not in os.environ


def test_workers_can_be_started_under_it(fake_library, monkeypatch):
    monkeypatch.setattr(allocator, "_mapped", lambda path: path == fake_library)
    monkeypatch.setenv("LD_PRELOAD", "/opt/libtrace.so")
    with allocator.preload_for_children():
        assert os.environ["LD_PRELOAD"] == f"{fake_library}:/opt/libtrace.so"
    assert os.environ["LD_PRELOAD"] == "/opt/libtrace.so"
    monkeypatch.setattr(allocator, "_mapped", lambda path: False)  # not here: nor there
    with allocator.preload_for_children():
        assert os.environ["LD_PRELOAD"] == "/opt/libtrace.so"


def test_the_allocator_in_use_is_read_off_the_process(monkeypatch):
    maps = ["/usr/lib/x86_64-linux-gnu/libc.so.6", "/usr/bin/python3.11"]
    monkeypatch.setattr(allocator, "_maps", lambda: maps)
    assert allocator.active() == "system"
    maps.append("/usr/lib/x86_64-linux-gnu/libjemalloc.so.2")  # one the user preloaded
    assert allocator.active() == "jemalloc"
    assert allocator.describe()["version"] is None  # (not this package's mimalloc)
