"""What a killed daemon leaves in ``/dev/shm``, and how the next start removes it.

A daemon stopped normally removes its shared memory. One killed with ``kill -9`` (or by a
crash, or the OOM killer) leaves

- its arena ``/dev/shm/kpid-<robot>-<pid>`` (about 20 MB; ``pid`` is the supervisor's), and
- the shared-memory files of its Zenoh session (``/dev/shm/<id>.zenoh``, up to 16 MB each,
  named by Zenoh, not after the daemon).

The gateway writes the Zenoh files its process holds into the arena's ``zenoh_shm`` slot (a JSON
list, refreshed once a second: :func:`zenoh_files_held`). At start the supervisor calls
:func:`clean`: for every ``kpid-<name>-<pid>`` arena whose pid no longer runs (or runs a process
that does not have the arena mapped: the pid was reused), it reads that list, removes each
listed Zenoh file that no running process has open or mapped, then removes the arena. Nothing
else is touched: no live daemon's files, no Zenoh file another program made.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

SHM_DIR = Path("/dev/shm")


@dataclass
class Cleaned:
    """What :func:`clean` removed: per dead daemon pid, the files, and the bytes freed."""

    files: dict[int, list[str]] = field(default_factory=dict)
    bytes: int = 0

    def __bool__(self) -> bool:
        return bool(self.files)

    def text(self) -> str:
        parts = [f"pid {pid}: {', '.join(Path(f).name for f in fs)}" for pid, fs in sorted(self.files.items())]
        return (f"removed what {len(self.files)} killed daemon(s) left in {SHM_DIR} ({self.bytes / 1e6:.1f} MB): "
                + "; ".join(parts))


def zenoh_files_held(pid: int | str = "self") -> list[str]:
    """The ``/dev/shm/*.zenoh`` files process ``pid`` has open (its ``/proc/<pid>/fd``)."""
    out = []
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return out
    for fd in fds:
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith(str(SHM_DIR) + "/") and target.endswith(".zenoh") and target not in out:
            out.append(target)
    return sorted(out)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process: alive
    return True


def _maps(pid: int, path: str) -> bool | None:
    """Whether process ``pid`` has ``path`` mapped (None: cannot tell)."""
    try:
        with open(f"/proc/{pid}/maps") as fh:
            return any(path in line for line in fh)
    except OSError:
        return None


def daemon_gone(pid: int, arena_path: str) -> bool:
    """The daemon whose supervisor had ``pid`` no longer runs: the pid is dead, or its process does
    not map the arena (the pid was reused by another program)."""
    if not _pid_alive(pid):
        return True
    return _maps(pid, arena_path) is False


def held_by_anyone(paths: list[str]) -> set[str]:
    """Those of ``paths`` that a running process (one this user may inspect) has open or mapped."""
    wanted = set(paths)
    held: set[str] = set()
    for d in os.listdir("/proc"):
        if not d.isdigit() or not wanted - held:
            continue
        try:
            for fd in os.listdir(f"/proc/{d}/fd"):
                try:
                    t = os.readlink(f"/proc/{d}/fd/{fd}")
                except OSError:
                    continue
                if t in wanted:
                    held.add(t)
        except OSError:
            pass
        try:
            with open(f"/proc/{d}/maps") as fh:
                for line in fh:
                    parts = line.split(maxsplit=5)  # address perms offset dev inode [path]
                    if len(parts) == 6 and parts[5].rstrip("\n") in wanted:
                        held.add(parts[5].rstrip("\n"))
        except OSError:
            pass
    return held


def _listed_zenoh_files(arena_name: str) -> list[str]:
    """The ``zenoh_shm`` list of a (dead daemon's) arena; [] when it cannot be read."""
    from kpid.daemon import layout as L
    from kpid.daemon.shm import Arena, ShmError

    try:
        a = Arena.attach(arena_name, L.regions())
    except (ShmError, OSError, ValueError):
        return []  # another version's layout, or not an arena: the arena alone goes
    try:
        _, data = L.Shared(a).zenoh_shm.read_bytes()
        files = json.loads(data) if data else []
        return [str(f) for f in files if isinstance(f, str) and f.startswith(str(SHM_DIR) + "/") and f.endswith(".zenoh")]
    except (ValueError, TypeError, KeyError):
        return []
    finally:
        a.close()


def clean(shm_dir: Path = SHM_DIR) -> Cleaned:
    """Remove the arenas of daemons that no longer run and the Zenoh files they listed that no
    running process holds (see the module docstring). Never raises for a file it cannot remove."""
    out = Cleaned()
    if not shm_dir.is_dir():
        return out
    uid = os.getuid()
    for p in sorted(shm_dir.glob("kpid-*-*")):
        head, _, tail = p.name.rpartition("-")
        if not tail.isdigit() or not head.startswith("kpid-") or len(head) <= len("kpid-"):
            continue
        try:
            st = p.stat()
        except OSError:
            continue
        if st.st_uid != uid:
            continue
        pid = int(tail)
        if pid == os.getpid() or not daemon_gone(pid, str(p)):
            continue
        removed = []
        zfiles = [f for f in _listed_zenoh_files(p.name) if Path(f).exists()]
        held = held_by_anyone(zfiles) if zfiles else set()
        for f in zfiles:
            if f in held:
                continue
            try:
                size = os.stat(f).st_size
                os.unlink(f)
                removed.append(f)
                out.bytes += size
            except OSError:
                pass
        try:
            p.unlink()
            removed.append(str(p))
            out.bytes += st.st_size
        except OSError:
            pass
        if removed:
            out.files[pid] = removed
    return out
