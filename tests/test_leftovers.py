"""What a killed daemon leaves in /dev/shm is removed at the next start, and nothing else
(kpid.daemon.leftovers); the daemon's processes carry their names."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from kpid.daemon import layout as L
from kpid.daemon.leftovers import clean, daemon_gone, held_by_anyone, zenoh_files_held
from kpid.daemon.shm import Arena

SHM = Path("/dev/shm")
pytestmark = pytest.mark.skipif(not SHM.is_dir(), reason="needs /dev/shm (Linux)")

DEAD = 2**22 + 4321  # above pid_max on most systems


def _zenoh_file(tag: str) -> Path:
    p = SHM / f"kpidtest{os.getpid()}{tag}.zenoh"
    p.write_bytes(b"\0" * 4096)
    return p


def _arena(robot: str, pid: int, zenoh_files: list[Path]) -> Arena:
    a = Arena.create(f"kpid-{robot}-{pid}", L.regions())
    sh = L.Shared(a)
    sh.zenoh_shm.write(json.dumps([str(f) for f in zenoh_files]).encode())
    a.owner = False  # the test removes it, or clean() does
    return a


def test_a_dead_daemons_arena_and_its_unheld_zenoh_files_are_removed_and_nothing_else():
    """Arena of a dead pid: removed with the Zenoh files it lists that nobody holds; a listed file a
    process still has open stays; the arena of a live daemon (this process, which maps it) and an
    unlisted Zenoh file stay."""
    robot = f"lo{os.getpid() % 100000}"
    free, held, unlisted = _zenoh_file("a"), _zenoh_file("b"), _zenoh_file("c")
    fh = open(held, "rb")  # noqa: SIM115 - held open across clean()
    dead = _arena(robot, DEAD, [free, held])
    live = _arena(robot, os.getpid(), [unlisted])
    try:
        dead.close()
        out = clean()
        assert str(SHM / f"kpid-{robot}-{DEAD}") in out.files[DEAD] and str(free) in out.files[DEAD]
        assert not (SHM / f"kpid-{robot}-{DEAD}").exists() and not free.exists()
        assert held.exists() and unlisted.exists() and (SHM / f"kpid-{robot}-{os.getpid()}").exists()
        assert os.getpid() not in out.files and out.bytes >= 4096
        assert "killed daemon" in out.text() and f"pid {DEAD}" in out.text()
    finally:
        fh.close()
        live.close()
        for p in (free, held, unlisted, SHM / f"kpid-{robot}-{DEAD}", SHM / f"kpid-{robot}-{os.getpid()}"):
            p.unlink(missing_ok=True)


def test_a_reused_pid_does_not_keep_a_dead_daemons_arena():
    """The pid in the arena's name runs again, as another program (it does not map the arena): the
    daemon is gone all the same. The same check keeps an arena its process maps."""
    robot = f"lr{os.getpid() % 100000}"
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    a = _arena(robot, other.pid, [])
    try:
        a.close()
        path = str(SHM / f"kpid-{robot}-{other.pid}")
        assert daemon_gone(other.pid, path)
        out = clean()
        assert other.pid in out.files and not Path(path).exists()
    finally:
        other.kill()
        other.wait()
        (SHM / f"kpid-{robot}-{other.pid}").unlink(missing_ok=True)


def test_a_process_is_found_holding_its_zenoh_files():
    """zenoh_files_held lists the /dev/shm/*.zenoh files a process has open; held_by_anyone finds
    them held (open or mapped) and a file nobody holds not."""
    f, g = _zenoh_file("h"), _zenoh_file("i")
    try:
        with open(f, "rb"):
            assert str(f) in zenoh_files_held() and str(g) not in zenoh_files_held()
            assert held_by_anyone([str(f), str(g)]) == {str(f)}
        import mmap

        with open(g, "r+b") as fh:
            m = mmap.mmap(fh.fileno(), 4096)
        try:  # the file is closed, the mapping stays
            assert held_by_anyone([str(g)]) == {str(g)}
        finally:
            m.close()
        assert held_by_anyone([str(f), str(g)]) == set()
    finally:
        f.unlink(missing_ok=True)
        g.unlink(missing_ok=True)


def test_the_daemons_processes_carry_their_role_in_the_process_list():
    """A daemon child names itself: ``/proc/<pid>/comm`` is ``kpid-<role>`` exactly (prctl), and with
    setproctitle installed (a dependency) its command line — what ``ps -ef`` shows — starts with it."""
    code = ("from kpid.daemon.entry import set_process_name; set_process_name('kpid-testrole', "
            "'kpid-testrole (robot x)'); import os, sys; sys.stdout.write(open('/proc/self/comm').read().strip() "
            "+ '|' + open('/proc/self/cmdline', 'rb').read().replace(b'\\0', b' ').decode().strip())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}).stdout
    comm, cmdline = out.split("|", 1)
    assert comm == "kpid-testrole"
    try:
        import setproctitle  # noqa: F401
    except ImportError:
        pytest.skip("setproctitle is not installed here: only the comm name is set (checked above)")
    assert cmdline.startswith("kpid-testrole (robot x)"), cmdline
