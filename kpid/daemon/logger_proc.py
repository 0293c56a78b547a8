"""The logger process: drains every producer's ring into one MCAP file per run (rotated by size).

Every 100 ms (:data:`DRAIN_HZ`, 10 Hz) it empties the rings (binary records are turned into the
lockstep runtime's dicts, JSON ones are written as they are). The logger is not a real-time loop
(normal scheduler, never pinned): its only deadline is to empty the rings before they fill, and the
rings hold seconds of data. 10 Hz is a rate it keeps on a busy machine (at 50 Hz, its old target,
it ran at 30 Hz there: every tick paid its fixed cost and waited for the scheduler); it beats
after each ring it empties, so a long drain is not taken for a hung process; every :data:`FLUSH_S` it ends the chunk being filled so a
``kill -9`` loses at most that much; once a second it writes one aggregated ``/loop_timing``
record per loop (``kind: "second"``: ticks, misses, stalls, step cost and lateness
percentiles over that second, and the loop's whole-run histograms as sparse ``[bin, count]``
pairs, bins of :mod:`kpid.daemon.timing`) — individual missed deadlines are logged by the loops
themselves (``kind: "miss"``). Ring drops are counted per producer and logged once a second on
``/log_stats`` (the writer's own drops go into the ``kpid.dropped`` metadata on close). At shutdown (phase FINAL, after the supervisor has joined every
producer) it drains what is left and closes the file.
"""

from __future__ import annotations

import json
import time

import numpy as np

from kpid.daemon import layout as L
from kpid.daemon import logrec
from kpid.daemon import timing as T
from kpid.daemon.proc import Child

FLUSH_S = 0.5
LOG_STATS = "/log_stats"
LOG_STATS_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "LogStats",
    "description": "Once a second: what the daemon's logger has taken from its rings, and what they dropped.",
    "type": "object",
    "properties": {
        "records": {"type": "integer", "minimum": 0, "description": "Records written so far (all topics)"},
        "ring_dropped": {"type": "object", "description": "Per producer process: records its ring dropped (full)",
                         "additionalProperties": {"type": "integer", "minimum": 0}},
        "ring_pushed": {"type": "object", "description": "Per producer process: records pushed into its ring",
                        "additionalProperties": {"type": "integer", "minimum": 0}},
        "bad_records": {"type": "integer", "minimum": 0, "description": "Ring records that could not be decoded"},
        "bytes": {"type": "integer", "minimum": 0, "description": "Bytes written to the log so far"},
        "drain_cpu_s": {"type": "number", "minimum": 0,
                        "description": "CPU time the logger has spent draining so far (decode, encode, write) [s]"},
    },
    "required": ["records", "ring_dropped"],
}
#: drains per second: the logger's target rate (what ``kpid status`` compares it with)
DRAIN_HZ = 10.0
DRAIN_PERIOD_NS = int(round(1e9 / DRAIN_HZ))


def sparse(hist: np.ndarray) -> list[list[int]]:
    nz = np.flatnonzero(hist)
    return [[int(b), int(hist[b])] for b in nz]


class LoggerChild(Child):
    name = "logger"

    def run(self) -> int:
        from kpid.log import McapLogWriter, default_registry

        cfg, sh, spec = self.cfg, self.sh, self.spec
        log_dir = spec.log_dir or str(cfg.log_dir())
        meta = {k: str(v) for k, v in (spec.metadata or {}).items()}
        reg = default_registry(cfg.logging.high_rate)
        self.binary = frozenset(spec.topic for spec in reg if spec.binary)
        self.drain_ns = 0  # CPU time spent draining (decode + encode + write), for /log_stats
        reg.register(LOG_STATS, LOG_STATS_SCHEMA, name="kpid.LogStats")
        w = McapLogWriter(log_dir, chunk_size_bytes=cfg.logging.chunk_kb * 1024, compression=cfg.logging.compression,
                          rotate_bytes=int(cfg.logging.rotate_mb * 1e6), metadata=meta, prefix=f"kpid-{cfg.robot}",
                          channels=reg)
        self.w = w
        self.realtime()
        rings = {p: sh.log[p] for p in L.LOG_PRODUCERS}
        self.bad = 0
        self.records = 0
        next_flush = next_sec = 0
        prev = {n: None for n in L.TIMED}
        self._info(w, rings)
        for now in self.loop(DRAIN_PERIOD_NS, stop_phase=L.FINAL):
            self._drain(rings)
            if now >= next_sec:
                if next_sec:
                    self._timing(now, prev)
                    self._stats(now, rings)
                next_sec = now + 1_000_000_000
                self._info(w, rings)
            if now >= next_flush:
                w.flush()
                next_flush = now + int(FLUSH_S * 1e9)
        # the supervisor has joined the producers before FINAL: take what is left
        self._drain(rings)
        self._timing(time.monotonic_ns(), prev)
        self._stats(time.monotonic_ns(), rings)
        self._info(w, rings, closing=True)
        w.close()
        self._info(w, rings, closing=True, closed=True)
        return 0

    def _drain(self, rings) -> int:
        w = self.w
        n = 0
        c0 = time.thread_time_ns()
        for ring in rings.values():
            for topic_id, flags, t_ns, payload in ring.pop_all(4096):
                try:
                    topic, data = logrec.decode(topic_id, flags, payload, self.binary)
                except (KeyError, ValueError, IndexError):
                    self.bad += 1
                    continue
                w.write(topic, t_ns if t_ns > 0 else 0, data)
                n += 1
            self.heartbeat(time.monotonic_ns())  # busy, not hung
        self.records += n
        self.drain_ns += time.thread_time_ns() - c0
        return n

    def _timing(self, now: int, prev: dict) -> None:
        for name in L.TIMED:
            b = self.sh.timing[name]
            tv = T.TimingView(b)
            ticks = tv.ticks
            if ticks == 0:
                continue
            dur, late = tv.recent()
            last = prev.get(name)
            n_new = ticks - (last["ticks"] if last else 0)
            n_new = max(0, min(n_new, dur.size))
            d, l_ = (dur[-n_new:], late[-n_new:]) if n_new else (dur[:0], late[:0])
            hd, hl = tv.hist()
            rec = {
                "loop": name, "kind": "second", "tick": ticks, "period_ns": tv.period_ns,
                "missed": tv.stalls - (last["stalls"] if last else 0),
                "ticks": ticks, "deadline_misses": tv.misses, "stalls": tv.stalls,
                "misses_in_window": tv.misses - (last["misses"] if last else 0),
                "n": int(n_new),
                "duration_ns": int(np.percentile(d, 50)) if n_new else 0,
                "duration_p99_ns": int(np.percentile(d, 99)) if n_new else 0,
                "duration_max_ns": int(d.max()) if n_new else 0,
                "lateness_p50_ns": int(np.percentile(l_, 50)) if n_new else 0,
                "lateness_p99_ns": int(np.percentile(l_, 99)) if n_new else 0,
                "lateness_max_ns": int(l_.max()) if n_new else 0,
                "slack_ns": int(b[T.LAST_SLACK]), "start_ns": int(b[T.LAST_START]),
                "deadline_ns": int(b[T.LAST_RELEASE]) + tv.period_ns,
                "hist_duration": sparse(hd), "hist_lateness": sparse(hl),
                "bins_per_octave": T.BINS_PER_OCTAVE,
            }
            prev[name] = {"ticks": ticks, "stalls": tv.stalls, "misses": tv.misses}
            self.w.write("/loop_timing", now, rec)

    def _stats(self, now: int, rings) -> None:
        self.w.write(LOG_STATS, now, {
            "records": self.records, "ring_dropped": {p: r.dropped for p, r in rings.items()},
            "ring_pushed": {p: r.pushed for p, r in rings.items()}, "bad_records": self.bad,
            "bytes": self.w.bytes_written, "drain_cpu_s": round(self.drain_ns * 1e-9, 4),
        })

    def _info(self, w, rings, closing: bool = False, closed: bool = False) -> None:
        self.sh.loginfo.write(json.dumps({
            "file": str(w.path), "files": [str(p) for p in w.files], "records": self.records,
            "bytes": w.bytes_written, "ring_dropped": {p: r.dropped for p, r in rings.items()},
            "writer_dropped": sum(w.dropped.values()), "bad_records": self.bad, "closing": closing, "closed": closed,
        }).encode())
