"""Replay a kpid MCAP log on Zenoh, as the daemon published it.

A :class:`Replayer` reads a log's ``/interaction_state`` and ``/events`` records (in file order,
one file or a rotated log's parts) and puts them on ``kpi/<robot>/state`` and
``kpi/<robot>/events`` at the pace they were logged (``speed`` × real time; 0 = as fast as
possible), so every client that watches a live daemon — ``kpid state``, a dashboard, an agent
under test — watches the recorded run instead. It also answers ``kpi/<robot>/status`` with a
Status whose ``backend`` is ``"replay"``, whose ``log_file`` is the log and whose mode and
contract are the replayed state's, and whose ``uptime_s`` is the time since the replay started.
It accepts no contracts, references or mode commands — a contract submitted on
``contract/submit`` is rejected and a mode command refused, both saying that this is a replay —
and declares no liveliness token: nothing is driving a robot.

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
        self.started_ns = clock()
        #: (log time into the replay [s], messages published per topic) after each message (progress lines)
        self.position_s = 0.0
        self.counts = {t: 0 for t in TOPIC_KEYS}
        self._status_q = session.declare_queryable(keys.status, self._on_status)
        from kpid.wire import MODE_COMMANDS

        self._refusals = [session.declare_queryable(keys.contract_submit, self._on_submit)]
        self._refusals += [session.declare_queryable(keys.mode(c), self._on_mode) for c in MODE_COMMANDS]

    def stop(self) -> None:
        self._stop.set()

    def play(self) -> dict[str, int]:
        counts = self.counts = {t: 0 for t in TOPIC_KEYS}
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
            self.position_s = (t_ns - t0_log) * 1e-9
        return counts

    def status(self) -> bytes:
        """The Status this replay answers with (JSON): backend "replay", the log as its log file,
        the mode and contract of the last replayed state."""
        from kpid.daemon.views import versions
        from kpid.wire import Status, encode

        st = self.last_state or {}
        mode = st.get("mode") if st.get("mode") in ("idle", "hold", "active", "fault") else "idle"
        return encode(Status(robot=self.keys.robot, mode=mode, backend="replay", model_path="replay",
                             contract_id=st.get("contract_id"), log_file=self.paths[0], versions=versions(),
                             uptime_s=max(0.0, (self.clock() - self.started_ns) * 1e-9)))

    def refusal(self) -> str:
        return f"this is kpid replay of {Path(self.paths[0]).name}: a replay accepts no commands or contracts"

    def _on_submit(self, q) -> None:
        from kpid.wire import FieldError, SubmitReply, encode

        try:
            q.reply(q.key_expr, encode(SubmitReply(accepted=False, errors=[FieldError(path="$", reason=self.refusal())])))
        except Exception:  # noqa: BLE001
            pass

    def _on_mode(self, q) -> None:
        from kpid.wire import ModeReply, encode

        st = self.last_state or {}
        mode = st.get("mode") if st.get("mode") in ("idle", "hold", "active", "fault") else "idle"
        try:
            q.reply(q.key_expr, encode(ModeReply(ok=False, mode=mode, reason=self.refusal())))
        except Exception:  # noqa: BLE001
            pass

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
        for r in self._refusals:
            r.undeclare()
