"""Replay a kpid MCAP log on Zenoh, as the daemon published it.

A :class:`Replayer` reads a log's ``/interaction_state`` and ``/events`` records (in file order,
one file or a rotated log's parts) and puts them on ``kpi/<robot>/state`` and
``kpi/<robot>/events`` at the pace they were logged (``speed`` × real time; 0 = as fast as
possible), so every client that watches a live daemon — ``kpid state``, a dashboard, an agent
under test — watches the recorded run instead. It also answers ``kpi/<robot>/status`` with a
Status whose ``backend`` is ``"replay"``, whose ``log_file`` is the log and whose mode and
contract are the replayed state's. It accepts no contracts, references or mode commands and
declares no liveliness token: nothing is driving a robot.

Payloads go out as JSON, re-encoded from the log's records (non-finite numbers were logged as
``null`` and stay so). Times inside the messages are the recorded ones.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import msgspec

from kpid.log import read_log
from kpid.wire.keys import Keys

#: Log topic -> the Keys attribute it is published on.
TOPIC_KEYS = {"/interaction_state": "state", "/events": "events"}

_encode = msgspec.json.Encoder().encode


class Replayer:
    """Publish one log's state and events on ``session`` under ``keys`` (see the module docstring).

    ``clock`` (ns) and ``sleep`` (s) are injectable for tests. :meth:`play` returns the number of
    messages published per topic; :meth:`stop` (from another thread) ends it early."""

    def __init__(self, session: Any, keys: Keys, paths: Sequence[str | Path], speed: float = 1.0,
                 clock: Callable[[], int] = time.monotonic_ns, sleep: Callable[[float], None] = time.sleep):
        if not speed >= 0.0:
            raise ValueError(f"speed must be >= 0 (0 = as fast as possible), got {speed!r}")
        self.session, self.keys, self.speed = session, keys, float(speed)
        self.paths = [str(p) for p in paths]
        self.clock, self.sleep = clock, sleep
        self.pubs = {topic: session.declare_publisher(getattr(keys, attr)) for topic, attr in TOPIC_KEYS.items()}
        self.last_state: dict | None = None
        self._stop = threading.Event()
        self._status_q = session.declare_queryable(keys.status, self._on_status)

    def stop(self) -> None:
        self._stop.set()

    def play(self) -> dict[str, int]:
        counts = {t: 0 for t in TOPIC_KEYS}
        t0_log = t0_wall = None
        for topic, t_ns, msg in read_log(self.paths, tuple(TOPIC_KEYS)):
            if self._stop.is_set():
                break
            if t0_log is None:
                t0_log, t0_wall = t_ns, self.clock()
            if self.speed > 0.0:
                due = t0_wall + (t_ns - t0_log) / self.speed
                wait = (due - self.clock()) * 1e-9
                if wait > 0.0:
                    self.sleep(wait)
            self.pubs[topic].put(_encode(msg))
            if topic == "/interaction_state":
                self.last_state = msg
            counts[topic] += 1
        return counts

    def status(self) -> bytes:
        """The Status this replay answers with (JSON): backend "replay", the log as its log file,
        the mode and contract of the last replayed state."""
        from kpid.daemon.views import versions
        from kpid.wire import Status, encode

        st = self.last_state or {}
        mode = st.get("mode") if st.get("mode") in ("idle", "hold", "active", "fault") else "idle"
        return encode(Status(robot=self.keys.robot, mode=mode, backend="replay", model_path="replay",
                             contract_id=st.get("contract_id"), log_file=self.paths[0], versions=versions()))

    def _on_status(self, q) -> None:
        try:
            q.reply(q.key_expr, self.status())
        except Exception:  # noqa: BLE001 - a client that went away must not stop the replay
            pass

    def close(self) -> None:
        self.stop()
        for p in self.pubs.values():
            p.undeclare()
        self._status_q.undeclare()
