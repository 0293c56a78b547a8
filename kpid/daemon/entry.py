"""The entry point of every daemon child process (the target the supervisor gives multiprocessing).

Kept apart from :mod:`kpid.daemon.proc` (the base every child class derives from) so that the
module graph has no cycle: this module imports :mod:`kpid.daemon.children`, which imports the
child classes, which import :mod:`kpid.daemon.proc`.
"""

from __future__ import annotations

import os
import signal
import sys
import traceback

from kpid.daemon.proc import ChildSpec


def set_process_name(name: str, title: str | None = None) -> None:
    """Name this process after its role, best effort: the command line ``ps -ef``/``ps aux`` show
    becomes ``title`` (setproctitle, a dependency: without it the forkserver's ``python3 -B -c from
    multiprocessing.forkserver …`` stays) and the kernel's name (``ps -o comm``, ``top``,
    ``/proc/<pid>/comm``: 15 bytes) is ``name`` exactly (prctl ``PR_SET_NAME``, Linux)."""
    try:
        import setproctitle

        setproctitle.setproctitle(title or name)
    except Exception:  # noqa: BLE001 - not installed, or a platform without it: the comm name still works
        pass
    try:
        import ctypes

        ctypes.CDLL(None).prctl(15, ctypes.c_char_p(name.encode()[:15]), 0, 0, 0)  # PR_SET_NAME, after setproctitle
    except Exception:  # noqa: BLE001
        pass


def set_parent_death_signal(sig: int) -> bool:
    """Ask the kernel for ``sig`` when this process's parent dies (prctl ``PR_SET_PDEATHSIG``,
    Linux; the parent is the forkserver, which exits with the supervisor). Set after the
    handler; if the parent died before, the loop's parent-pid check sees it. False where it failed."""
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl(1, ctypes.c_ulong(int(sig)), 0, 0, 0) == 0  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - not Linux: the per-tick checks remain
        return False


def child_main(spec: ChildSpec) -> None:
    """Entry point of every child process (the target given to multiprocessing)."""
    from kpid.daemon import children

    cls = children.CLASSES[spec.name]
    code = 0
    child = None
    robot = (spec.metadata or {}).get("robot", "")
    pid = (spec.metadata or {}).get("kpid_pid", "")
    set_process_name(f"kpid-{spec.name}", f"kpid-{spec.name} (robot {robot}, kpid run pid {pid})" if robot else None)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        child = cls(spec)
        signal.signal(signal.SIGTERM, child._on_term)  # noqa: SLF001
        set_parent_death_signal(signal.SIGTERM)
        prof = os.environ.get("KPID_PROFILE", "")
        if spec.name in prof.split(","):  # developer aid: KPID_PROFILE=impedance,backend
            import cProfile

            pr = cProfile.Profile()
            code = int(pr.runcall(child.run) or 0)
            pr.dump_stats(f"/tmp/kpid-{spec.name}-{os.getpid()}.prof")
        else:
            code = int(child.run() or 0)
    except Exception as exc:  # noqa: BLE001 - report and die; the supervisor decides what it means
        print(f"kpid[{spec.name}]: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        from kpid.errors import KpidError

        if not isinstance(exc, KpidError):  # kpid's own errors carry their explanation
            traceback.print_exc(file=sys.stderr)
        code = 1
    finally:
        if child is not None:
            child.close()
    sys.exit(code)
