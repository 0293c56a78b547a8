"""The gateway process: kpid's Zenoh face (key expressions of :mod:`kpid.wire.keys`).

- ``contract`` (subscriber) and ``contract/submit`` (queryable): :func:`kpid.wire.accept_contract`;
  an accepted contract (normalised) goes into the ``contract`` slot with a new sequence number
  and its accept time, plus an ``accepted`` event; otherwise a ``rejected`` event (and reply)
  listing every {path, reason}. Contracts are refused while the daemon is idle or in fault.
- ``reference/left|right`` (subscriber): validated targets into the ``ref_<hand>`` slots.
- ``state`` (publisher, 100 Hz): InteractionState from the slots; ``events``: every event of
  every process (drained from their event rings).
- ``status`` (queryable): :func:`kpid.daemon.views.status`, answered by :data:`STATUS_WORKERS`
  threads from one snapshot recomputed at most every :data:`STATUS_MAX_AGE_S` (sooner when the
  mode or the impedance process's info changed), so N clients do not cost N computations.
- ``mode/*`` (queryables): queued (at most :data:`MODE_QUEUE_MAX` unanswered; one more is refused
  at once with ``busy: N mode requests pending``) and relayed in order, one at a time, to the
  supervisor (``mode_req`` slot), answered with its reply (``mode_rep``) as a ModeReply. A run
  of identical commands costs two executions, not one each: the first answers the first request,
  a second one (the command repeated: what each of them would have got, e.g. ``already
  holding``) answers all the others queued by then, and while the same command keeps coming each
  further execution answers every one queued since (:class:`ModeQueue`, :meth:`_mode_worker`).
- ``alive``: liveliness token, declared once the daemon is ready.

Queries are served from worker threads (the queryables' own channels), so no Zenoh callback and
no loop ever waits; the 100 Hz publishing loop reads only shared memory. The request threads run
at nice :data:`REQUEST_NICE` (the gateway is on the normal scheduler, the loops on SCHED_FIFO where
permitted; where not, a request flood still yields to the loops and to the 100 Hz state).
"""

from __future__ import annotations

import json
import threading
import time


from kpid.daemon import layout as L
from kpid.daemon.contract_slot import last_seq, read_contract, write_contract
from kpid.daemon.events import event_bytes
from kpid.daemon.leftovers import zenoh_files_held
from kpid.daemon.logrec import push_json
from kpid.daemon.proc import Child
from kpid.daemon.views import RateMeter, interaction_state, status, versions
from kpid.wire.limits import STALENESS_MAX_S

MODE_REPLY_TIMEOUT_S = 60.0
#: mode requests waiting for their answer (queued or being executed) at most; beyond: refused as busy
MODE_QUEUE_MAX = 64
#: status snapshots are at most this old [s] (recomputed sooner when the mode or imp_info changes)
STATUS_MAX_AGE_S = 0.1
STATUS_WORKERS = 4
#: the nice value of the request-serving threads (Linux: per thread)
REQUEST_NICE = 5
#: how often the mode relay looks for the supervisor's reply [s]
MODE_POLL_S = 0.001
#: For this long after a streamed target was written to its hand's slot, an older one (lower seq or
#: earlier t_ns) is dropped here: the loop reads the slot every tick, so by then it has taken the
#: newer one and the stream core judges what follows itself. Bounded, so a target the core drops
#: (future-dated, stale) cannot block the stream for longer.
REORDER_GUARD_NS = 100_000_000
STALENESS_MAX_NS = int(STALENESS_MAX_S * 1e9)
_KEEP_CONTRACTS = 8


def _payload(sample_or_query) -> bytes:
    p = sample_or_query.payload
    return b"" if p is None else p.to_bytes()


def fallback_errors(data: bytes, exc: BaseException) -> list:
    """Rejection reasons when kpid.wire's validator itself failed: msgspec's first error (with its
    field path) if it finds one, else the exception, at ``$``."""
    import re

    import msgspec

    from kpid.wire import Contract, FieldError
    from kpid.wire.scan import decode_error_at, printable, scan

    try:
        early = scan(data)  # NaN, bad UTF-8, lone surrogates, too deep: by field
        if early:
            return [FieldError(path=printable(p), reason=printable(r)) for p, r in early]
        msgspec.json.decode(data, type=Contract)
    except msgspec.ValidationError as e:
        m = re.match(r"^(?P<msg>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", str(e), re.S)
        path = (m.group("path") or "").lstrip(".") if m else ""
        return [FieldError(path=printable(path or "$"), reason=printable(m.group("msg") if m else str(e)))]
    except msgspec.DecodeError as e:
        return [FieldError(path=printable(decode_error_at(data, str(e))), reason=printable(f"not valid JSON: {e}"))]
    except Exception as e:  # noqa: BLE001 - RecursionError, a bad payload type: still a rejection
        exc = e
    return [FieldError(path="$", reason=printable(f"could not be validated ({type(exc).__name__}: {exc})"))]


def sendable_reply(reply):
    """``reply`` if it encodes; else the same rejection without what cannot be encoded (an id or a
    reason holding a lone surrogate), so the sender always gets a SubmitReply."""
    from kpid.wire import FieldError, SubmitReply, encode
    from kpid.wire.scan import printable

    try:
        encode(reply)
        return reply
    except Exception:  # noqa: BLE001
        pass
    ident = reply.id if isinstance(reply.id, str) and printable(reply.id) == reply.id else None
    errors = [FieldError(path=printable(str(e.path)), reason=printable(str(e.reason))) for e in (reply.errors or [])]
    return SubmitReply(accepted=reply.accepted, id=ident, errors=errors)


class ModeQueue:
    """The gateway's mode requests waiting for an answer, in arrival order, at most ``limit``.

    ``offer(cmd, item)`` queues (None) or refuses (the reason: ``busy: N mode requests pending``;
    ``daemon is stopping`` once closed). The one worker thread takes the first request
    (:meth:`next`), has it executed, then takes every request queued right behind it with the same
    command (:meth:`take_same`: one more execution answers them all, since a mode command repeated
    is what the first left behind, e.g. ``hold`` then ``already holding``), and calls :meth:`done`
    for each request answered. Requests taken count against ``limit`` until done."""

    def __init__(self, limit: int):
        from collections import deque

        if int(limit) < 1:
            raise ValueError(f"ModeQueue limit {limit!r}: must be at least 1")
        self.limit = int(limit)
        self._q = deque()
        self._cv = threading.Condition()
        self.outstanding = 0  # queued + taken, not yet answered
        self.closed = False
        self.refused = 0

    def offer(self, cmd: str, item) -> str | None:
        with self._cv:
            if self.closed:
                return "daemon is stopping"
            if self.outstanding >= self.limit:
                self.refused += 1
                return f"busy: {self.outstanding} mode requests pending (at most {self.limit}); try again"
            self._q.append((cmd, item))
            self.outstanding += 1
            self._cv.notify()
            return None

    def next(self, timeout: float | None = None):
        """The first queued (cmd, item); None when closed (or nothing came within ``timeout``)."""
        with self._cv:
            if not self._cv.wait_for(lambda: self._q or self.closed, timeout):
                return None
            if self.closed:
                return None
            return self._q.popleft()

    def take_same(self, cmd: str) -> list:
        """Every item queued at the front with command ``cmd`` (removed)."""
        out = []
        with self._cv:
            while self._q and self._q[0][0] == cmd:
                out.append(self._q.popleft()[1])
        return out

    def done(self, n: int = 1) -> None:
        with self._cv:
            self.outstanding = max(0, self.outstanding - n)

    def close(self) -> list:
        """Stop: refuse from now on; returns the items still queued (to be answered as stopping)."""
        with self._cv:
            self.closed = True
            left = [item for _, item in self._q]
            self._q.clear()
            self._cv.notify_all()
            return left


def lower_thread_priority(nice: int = REQUEST_NICE) -> None:
    """This thread at nice ``nice`` (Linux: setpriority on the thread id; best effort)."""
    import os

    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), int(nice))
    except (OSError, AttributeError):  # best effort
        pass


class GatewayChild(Child):
    name = "gateway"
    _mode_lock = threading.Lock()

    def run(self) -> int:
        import zenoh

        from kpid.wire import Keys

        cfg, sh = self.cfg, self.sh
        self.keys = keys = Keys.for_robot(cfg.robot)
        self.lock = threading.Lock()
        self.log = sh.log["gateway"]
        self.contracts: dict[int, object] = {}
        self.contract_seq = self._last_contract_seq()
        self.ref_count = {"left": 0, "right": 0}
        self.refs_dropped = 0
        # per hand: (contract_seq, seq, t_ns, arrival_ns) of the newest target written to its slot,
        # and the targets dropped here for being older: the slot keeps one target, so an older one
        # put right after a newer one would replace it before the loop reads it, and the stream
        # core, which sees only what the slot holds, would take it (issue 15 §3, tools/attack.py)
        self.ref_newest: dict[str, tuple[int, int, int, int]] = {}
        self.refs_reordered = {"left": 0, "right": 0}
        self.state_seq = 0
        self.started_ns = int(sh.beat_row("supervisor")[L.BEAT_STARTED_NS]) or time.monotonic_ns()
        self.rates = RateMeter()
        self.vers = versions()
        self.req_seq = 0
        from kpid.errors import KpidError
        from kpid.zenoh_session import read_zenoh_config

        try:
            conf = read_zenoh_config(cfg.zenoh_config_path(), "router")  # TLS paths relative to the file
            self.session = session = zenoh.open(conf)
        except zenoh.ZError as exc:
            raise KpidError(f"cannot open the Zenoh session from {cfg.zenoh_config_path()}: {exc}") from None
        self.pub_state = session.declare_publisher(keys.state)
        self.pub_events = session.declare_publisher(keys.events)
        subs = [session.declare_subscriber(keys.contract, self._on_contract_put),
                session.declare_subscriber(keys.reference_any, self._on_reference)]
        qs = {"submit": session.declare_queryable(keys.contract_submit),
              "status": session.declare_queryable(keys.status),
              "mode": session.declare_queryable(keys.mode_any)}
        workers = [threading.Thread(target=self._serve, args=(qs["submit"], self._q_submit), name="gw-submit", daemon=True)]
        workers += self._request_workers(qs)
        for w in workers:
            w.start()
        self.realtime()
        token = None
        demo_seen = sh.demo.seq
        kst, th, wr, ls = sh.kstate.local, sh.theta.local, sh.wrench.local, sh.lowstate.local
        ev_rings = [sh.events[p] for p in L.EVENT_PRODUCERS]
        next_shm, shm_files = 0, None
        try:
            for now in self.loop(10_000_000, miss_lock=self.lock):
                if token is None and self.ctl.get_int("ready"):
                    token = session.liveliness().declare_token(keys.alive)
                for ring in ev_rings:
                    for _t, _f, _ts, data in ring.pop_all(256):
                        self.pub_events.put(data)
                if sh.demo.seq != demo_seen:
                    demo_seen, data = sh.demo.read_bytes()
                    if data:
                        self._guarded_accept(data, source="demo")
                sh.kstate.read()
                if kst.get_int("t_ns"):
                    sh.theta.read()
                    sh.wrench.read()
                    mode = self.mode()
                    c = self.contracts.get(kst.get_int("applied_seq"))
                    if c is None and kst.get_int("applied_seq"):
                        c = self._load_contract(kst.get_int("applied_seq"))
                    self.state_seq += 1
                    temps = ls["temperature_c"] if sh.lowstate.read() > 0 else None
                    msg = interaction_state(kst, th, wr, mode, c, self.state_seq, cfg.adaptation.solver, temps)
                    from kpid.wire import encode

                    data = encode(msg)
                    self.pub_state.put(data)
                    with self.lock:
                        push_json(self.log, "/interaction_state", now, data)
                for n in L.TIMED:
                    self.rates.sample(n, int(sh.timing[n][0]), now)
                if now >= next_shm:  # the Zenoh shm files we hold: the next start removes them if we are killed
                    next_shm = now + 1_000_000_000
                    held = zenoh_files_held()
                    if held != shm_files:
                        shm_files = held
                        sh.zenoh_shm.write(json.dumps(held[:100]).encode())  # ~40 bytes each: well inside the slot
        finally:
            self._stop_mode_queue()
            for obj in [token, *subs]:
                try:
                    if obj is not None:
                        obj.undeclare()
                except Exception:  # noqa: BLE001
                    pass
            session.close()  # also ends the query workers' recv()
        return 0

    # -- helpers -----------------------------------------------------------------------------
    def mode(self) -> str:
        with self._mode_lock:  # the loop thread and the request threads share sh.imp.local
            self.sh.imp.read()
            code = self.sh.imp.local.get_int("mode")
        if self.ctl.get_int("damp_override") or self.ctl.get_int("fault_active"):
            return "fault"
        from kpid.wire import MODES

        return MODES[code] if 0 <= code < len(MODES) else "idle"

    def _last_contract_seq(self) -> int:
        return last_seq(self.sh.contract)

    def _load_contract(self, seq: int):
        got = read_contract(self.sh.contract, seq)
        if got is None:
            return None
        self.contracts[seq] = got[2]
        return got[2]

    def _serve(self, queryable, fn, nice: int | None = None, answered_later: bool = False) -> None:
        """Receive queries and hand each to ``fn``; a query ``fn`` raises on gets the error as its
        reply. ``answered_later``: ``fn`` keeps the query (the mode queue answers it), so it is
        dropped here only after an error; otherwise always, once ``fn`` returns."""
        if nice is not None:
            lower_thread_priority(nice)
        while True:
            try:
                q = queryable.recv()
            except Exception:  # noqa: BLE001 - undeclared at shutdown
                return
            failed = False
            try:
                fn(q)
            except Exception as exc:  # noqa: BLE001 - a bad query must not kill the gateway
                failed = True
                try:
                    q.reply_err(json.dumps({"error": str(exc)}).encode())
                except Exception:  # noqa: BLE001
                    pass
            finally:
                if failed or not answered_later:
                    try:
                        q.drop()
                    except Exception:  # noqa: BLE001
                        pass

    def _event(self, kind: str, now: int, **kw) -> None:
        data = event_bytes(kind, now, **kw)
        self.pub_events.put(data)
        with self.lock:
            push_json(self.log, "/events", now, data)

    # -- contracts -----------------------------------------------------------------------------
    def accept(self, data: bytes, source: str = "submit"):
        """Validate and (if valid and the mode allows) publish a contract; returns the SubmitReply."""
        from kpid.errors import KpidError
        from kpid.wire import FieldError, SubmitReply, accept_contract, encode

        now = time.monotonic_ns()
        try:
            contract, reply = accept_contract(data, self.cfg.safety)  # the config's speed and wrench limits too
        except Exception as exc:  # noqa: BLE001 - a validator bug must still give a rejection
            contract, reply = None, SubmitReply(accepted=False, id=None, errors=fallback_errors(data, exc))
        if contract is None:
            reply = sendable_reply(reply)
            self._rejected_event(now, reply, f"invalid contract ({source})", source)
            return reply
        mode = self.mode()
        if mode in ("idle", "fault") or self.ctl.get_int("shutdown") != L.RUN:
            why = ("daemon is stopping" if self.ctl.get_int("shutdown") != L.RUN
                   else f"daemon is in {mode} mode: " + ("send mode/reset" if mode == "fault" else "send mode/enable") + " first")
            reply = SubmitReply(accepted=False, id=contract.id, errors=[FieldError(path="$", reason=why)])
            self._event("rejected", now, contract_id=contract.id, reason=why, detail={"source": source},
                        errors=reply.errors)
            return reply
        try:
            plan, compile_s = self._compile(contract)
        except KpidError as exc:  # PlanError: cannot run from the current pose; CompileRefused: not yet, too large
            path, why = getattr(exc, "path", "$") or "$", getattr(exc, "reason", str(exc))
            reply = SubmitReply(accepted=False, id=contract.id, errors=[FieldError(path=path, reason=why)])
            self._event("rejected", now, contract_id=contract.id, reason=f"cannot be compiled now: {why}",
                        detail={"source": source}, errors=reply.errors)
            return reply
        body = encode(contract)
        with self.lock:
            self.contract_seq += 1
            seq = self.contract_seq
            write_contract(self.sh.contract, seq, now, body, plan)
            self.contracts[seq] = contract
            for old in [s for s in self.contracts if s <= seq - _KEEP_CONTRACTS]:
                del self.contracts[old]
            push_json(self.log, "/contract", now, body)
        self._event("accepted", now, contract_id=contract.id, reason=f"contract accepted ({source})",
                    detail={"seq": seq, "accepted_ns": now, "source": source, "compile_ms": round(compile_s * 1e3, 3)})
        return reply

    def _compile(self, contract) -> tuple[bytes, float]:
        """The contract compiled here, off the control loops (issue 15 §1), against the pose the
        impedance process last published: (packed plan, compile time [s])."""
        from kpid.daemon.offloop_compile import compile_for_impedance

        tls = self.__dict__.setdefault("_tls", threading.local())
        rec = getattr(tls, "kstate", None)
        if rec is None:  # this thread's own copy (the loop thread refreshes sh.kstate.local)
            rec = tls.kstate = L.KSTATE.record()
        if self.sh.kstate.slot.read_record(rec) <= 0:
            rec["t_ns"][0] = 0
        return compile_for_impedance(contract, rec, self.t_kernel(time.monotonic_ns()))

    def _rejected_event(self, now: int, reply, reason: str, source: str) -> None:
        """The ``rejected`` event of a rejection; never raises (a put has no other answer)."""
        try:
            self._event("rejected", now, contract_id=reply.id, reason=reason, detail={"source": source},
                        errors=reply.errors)
        except Exception:  # noqa: BLE001
            try:
                self._event("rejected", now, contract_id=None, reason=reason, detail={"source": source},
                            errors=sendable_reply(reply).errors)
            except Exception:  # noqa: BLE001
                pass

    def _guarded_accept(self, data: bytes, source: str):
        """:meth:`accept` that always answers with a SubmitReply: an unexpected failure is a
        rejection at ``$`` (with a ``rejected`` event) rather than an exception."""
        from kpid.wire import FieldError, SubmitReply
        from kpid.wire.scan import printable

        try:
            return self.accept(data, source=source)
        except Exception as exc:  # noqa: BLE001 - a bad payload must not escape the gateway
            reply = SubmitReply(accepted=False, id=None, errors=[
                FieldError(path="$", reason=printable(f"could not be handled ({type(exc).__name__}: {exc})"))])
            self._rejected_event(time.monotonic_ns(), reply, f"invalid contract ({source})", source)
            return reply

    def _on_contract_put(self, sample) -> None:
        try:
            self._guarded_accept(_payload(sample), source="put")
        except Exception:  # noqa: BLE001
            pass

    def _q_submit(self, q) -> None:
        from kpid.wire import encode

        try:
            data = _payload(q)
        except Exception:  # noqa: BLE001
            data = b""
        reply = sendable_reply(self._guarded_accept(data, source="submit"))
        q.reply(self.keys.contract_submit, encode(reply))

    # -- references ----------------------------------------------------------------------------
    def _on_reference(self, sample) -> None:
        from kpid.errors import ValidationError
        from kpid.wire import decode_reference

        hand = self.keys.parse_reference_hand(str(sample.key_expr))
        if hand is None:
            return
        now = time.monotonic_ns()
        try:
            r = decode_reference(_payload(sample))
        except ValidationError:
            self.refs_dropped += 1
            return
        if r.hand != hand:
            self.refs_dropped += 1
            return
        with self.lock:
            last = self.ref_newest.get(hand)
            if last is not None and last[0] == self.contract_seq and now - last[3] < REORDER_GUARD_NS and (
                    r.seq <= last[1] or (r.t_ns > 0 and last[2] > 0 and r.t_ns < last[2])):
                self.refs_reordered[hand] += 1  # counted with the stream core's out_of_order
                return
            # a target the stream core will drop as future-dated or long stale is not the newest
            if r.t_ns <= 0 or -REORDER_GUARD_NS < now - r.t_ns < STALENESS_MAX_NS and \
                    r.t_ns - now <= self.cfg.motion.stream_future_s * 1e9:
                self.ref_newest[hand] = (self.contract_seq, r.seq, r.t_ns, now)
            slot = self.sh.ref[hand]
            rec = slot.begin()
            self.ref_count[hand] += 1
            rec["count"][0] = self.ref_count[hand]
            rec["arrival_ns"][0] = now
            rec["sender_t_ns"][0] = r.t_ns
            rec["seq"][0] = r.seq
            rec["frame"][0] = L.FRAME_CODE.get(r.frame, 1)
            rec["pos"][:] = r.pos_m
            rec["quat"][:] = r.quat_wxyz
            slot.publish()

    # -- status and mode -----------------------------------------------------------------------
    def _request_workers(self, qs) -> list:
        """The threads serving status (:data:`STATUS_WORKERS`, one queryable) and mode requests (one
        receiving into :class:`ModeQueue`, one executing in order)."""
        self.mode_q = ModeQueue(MODE_QUEUE_MAX)
        self._status_lock = threading.Lock()
        self._status_snap = None  # (monotonic s, (mode, imp_info seq, references dropped), bytes)
        ws = [threading.Thread(target=self._serve, args=(qs["status"], self._q_status, REQUEST_NICE),
                               name=f"gw-status-{i}", daemon=True) for i in range(STATUS_WORKERS)]
        # mode requests: a bad one answered at once, a good one queued (or refused when MODE_QUEUE_MAX
        # wait already) and answered by the executing worker; never waits for the supervisor here
        ws.append(threading.Thread(target=self._serve, args=(qs["mode"], self._q_mode, REQUEST_NICE, True),
                                   name="gw-mode", daemon=True))
        self._mode_worker_thread = threading.Thread(target=self._mode_worker, name="gw-mode-exec", daemon=True)
        return [*ws, self._mode_worker_thread]

    def _q_status(self, q) -> None:
        q.reply(self.keys.status, self._status_bytes())

    def _status_bytes(self) -> bytes:
        """The encoded Status: the snapshot when it is under :data:`STATUS_MAX_AGE_S` old and the mode,
        the impedance process's info and the dropped-reference count are what it was made from, else
        a new one (one thread computes, the others waiting for it take the same)."""
        from kpid.wire import encode

        mode = self.mode()
        key = (mode, self.sh.imp_info.seq, self.refs_dropped)
        with self._status_lock:
            snap = self._status_snap
            if snap is not None and snap[1] == key and time.monotonic() - snap[0] < STATUS_MAX_AGE_S:
                return snap[2]
            data = encode(self._status_now(mode))
            self._status_snap = (time.monotonic(), key, data)
            return data

    def _status_now(self, mode: str):
        sh = self.sh
        _, info = sh.imp_info.read_bytes()
        imp = json.loads(info) if info else {}
        cid = imp.get("contract_id")
        _, li = sh.loginfo.read_bytes()
        log_file = json.loads(li).get("file") if li else None
        _, bi = sh.backend_info.read_bytes()
        try:
            binfo = {k: v for k, v in json.loads(bi).items() if isinstance(v, (str, int, float, bool)) or v is None} if bi else {}
        except ValueError:
            binfo = {}
        rec = getattr(self, "_status_lowstate", None)
        if rec is None:  # the status threads' own copy (the loop thread refreshes sh.lowstate.local)
            rec = self._status_lowstate = L.LOWSTATE.record()
        temps = rec["temperature_c"] if sh.lowstate.slot.read_record(rec) > 0 else None
        return status(self.cfg, sh, mode, cid, self.rates, self.started_ns, self.spec.model_label, log_file, self.vers,
                      binfo, temps, streams=self._stream_counts(imp.get("streams")), references_invalid=self.refs_dropped)

    def _mode_reply(self, q, key: str, ok: bool, mode: str, reason: str | None) -> None:
        from kpid.wire import ModeReply, encode

        try:
            q.reply(key, encode(ModeReply(ok=ok, mode=mode, reason=reason)))
        except Exception:  # noqa: BLE001, S110 - the client went away, or the session is closing
            pass
        finally:
            try:
                q.drop()
            except Exception:  # noqa: BLE001, S110
                pass

    def _stream_counts(self, streams) -> dict:
        """The impedance process's streamed-target counts, with the targets this process dropped
        as older than the newest one it wrote added to ``out_of_order``."""
        out = {h: dict(c) for h, c in (streams or {}).items() if isinstance(c, dict)}
        for h, n in self.refs_reordered.items():
            if n:
                c = out.setdefault(h, {})
                c["out_of_order"] = int(c.get("out_of_order", 0)) + n
        return out

    def _q_mode(self, q) -> None:
        """Check and queue one mode request (answered here when bad or refused, else by :meth:`_mode_worker`)."""
        from kpid.errors import ValidationError
        from kpid.wire import ModeCommand, decode

        key = str(q.key_expr)
        cmd = self.keys.parse_mode_command(key)
        if cmd is None:
            self._mode_reply(q, key, False, self.mode(), f"unknown mode command key {key!r}")
            return
        data = _payload(q)
        reason = None
        if data.strip():
            try:
                reason = decode(data, ModeCommand).reason
            except ValidationError as e:
                self._mode_reply(q, key, False, self.mode(),
                                 "bad ModeCommand payload: " + "; ".join(f"{p}: {r}" for p, r in e.issues))
                return
        refused = self.mode_q.offer(cmd, (q, key, reason))
        if refused is not None:
            self._mode_reply(q, key, False, self.mode(), refused)

    def _mode_worker(self) -> None:
        """Execute the queued mode requests in order: the first alone, then every identical one
        queued right behind it with one more execution (:class:`ModeQueue`)."""
        lower_thread_priority()
        mq = self.mode_q
        last = None  # the command executed last: executed again, it answers as a repeat
        while True:
            head = mq.next()
            if head is None:
                return
            cmd, item = head
            if cmd != last:  # the first of a run: its own answer (e.g. the mode change)
                self._execute_mode(cmd, [item])
                last, batch = cmd, mq.take_same(cmd)
            else:  # right behind the same command: answered with the others queued behind it
                batch = [item, *mq.take_same(cmd)]
            if batch:
                self._execute_mode(cmd, batch)

    def _execute_mode(self, cmd: str, items: list) -> None:
        """One execution of ``cmd``; its reply answers every request of ``items``."""
        try:
            rep = self._relay_mode(cmd, items[0][2])
        except Exception as exc:  # noqa: BLE001 - answer rather than leave the clients waiting
            rep = {"ok": False, "mode": self.mode(),
                   "reason": f"the request could not be relayed ({type(exc).__name__}: {exc})"}
        for q, key, _ in items:
            self._mode_reply(q, key, bool(rep["ok"]), rep["mode"], rep.get("reason"))
        self.mode_q.done(len(items))

    def _relay_mode(self, cmd: str, reason: str | None) -> dict:
        """One mode command through the supervisor: its reply {ok, mode, reason}."""
        self.req_seq = max(self.req_seq, self._last_req_seq()) + 1
        seq = self.req_seq
        self.sh.mode_req.write(json.dumps({"seq": seq, "cmd": cmd, "reason": reason}).encode())
        t_end = time.monotonic() + MODE_REPLY_TIMEOUT_S
        seen = 0
        while time.monotonic() < t_end:
            if self.mode_q.closed:
                return {"ok": False, "mode": self.mode(), "reason": "daemon is stopping"}
            s, data = self.sh.mode_rep.read_bytes(seen)
            if data:
                seen = s
                r = json.loads(data)
                if r.get("seq") == seq:
                    return {"ok": bool(r["ok"]), "mode": r["mode"], "reason": r.get("reason")}
            time.sleep(MODE_POLL_S)
        return {"ok": False, "mode": self.mode(), "reason": "the supervisor did not answer in time"}

    def _stop_mode_queue(self) -> None:
        """At shutdown: every request still queued gets ``daemon is stopping``; the worker ends."""
        mq = getattr(self, "mode_q", None)
        if mq is None:
            return
        left = mq.close()
        for q, key, _ in left:
            self._mode_reply(q, key, False, self.mode(), "daemon is stopping")
        mq.done(len(left))
        w = getattr(self, "_mode_worker_thread", None)
        if w is not None and w.is_alive():
            w.join(1.0)

    def _last_req_seq(self) -> int:
        _, data = self.sh.mode_req.read_bytes()
        return int(json.loads(data).get("seq", 0)) if data else 0
