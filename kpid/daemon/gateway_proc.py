"""The gateway process: kpid's Zenoh face (key expressions of :mod:`kpid.wire.keys`).

- ``contract`` (subscriber) and ``contract/submit`` (queryable): :func:`kpid.wire.accept_contract`;
  an accepted contract (normalised) goes into the ``contract`` slot with a new sequence number
  and its accept time, plus an ``accepted`` event; otherwise a ``rejected`` event (and reply)
  listing every {path, reason}. Contracts are refused while the daemon is idle or in fault.
- ``reference/left|right`` (subscriber): validated targets into the ``ref_<hand>`` slots.
- ``state`` (publisher, 100 Hz): InteractionState from the slots; ``events``: every event of
  every process (drained from their event rings).
- ``status`` (queryable): :func:`kpid.daemon.views.status`.
- ``mode/*`` (queryables): relayed to the supervisor (``mode_req`` slot), answered with its
  reply (``mode_rep``) as a ModeReply.
- ``alive``: liveliness token, declared once the daemon is ready.

Queries are served from worker threads (the queryables' own channels), so no Zenoh callback and
no loop ever waits; the 100 Hz publishing loop reads only shared memory.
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


class GatewayChild(Child):
    name = "gateway"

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

        try:
            conf = zenoh.Config.from_file(str(cfg.zenoh_config_path()))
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
        workers = [threading.Thread(target=self._serve, args=(qs[n], fn), name=f"gw-{n}", daemon=True)
                   for n, fn in (("submit", self._q_submit), ("status", self._q_status), ("mode", self._q_mode))]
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

    def _serve(self, queryable, fn) -> None:
        while True:
            try:
                q = queryable.recv()
            except Exception:  # noqa: BLE001 - undeclared at shutdown
                return
            try:
                fn(q)
            except Exception as exc:  # noqa: BLE001 - a bad query must not kill the gateway
                try:
                    q.reply_err(json.dumps({"error": str(exc)}).encode())
                except Exception:  # noqa: BLE001
                    pass
            finally:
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
        body = encode(contract)
        with self.lock:
            self.contract_seq += 1
            seq = self.contract_seq
            write_contract(self.sh.contract, seq, now, body)
            self.contracts[seq] = contract
            for old in [s for s in self.contracts if s <= seq - _KEEP_CONTRACTS]:
                del self.contracts[old]
            push_json(self.log, "/contract", now, body)
        self._event("accepted", now, contract_id=contract.id, reason=f"contract accepted ({source})",
                    detail={"seq": seq, "accepted_ns": now, "source": source})
        return reply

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
    def _q_status(self, q) -> None:
        from kpid.wire import encode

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
        if rec is None:  # this query thread's own copy (the loop thread refreshes sh.lowstate.local)
            rec = self._status_lowstate = L.LOWSTATE.record()
        temps = rec["temperature_c"] if sh.lowstate.slot.read_record(rec) > 0 else None
        st = status(self.cfg, sh, self.mode(), cid, self.rates, self.started_ns, self.spec.model_label, log_file, self.vers,
                    binfo, temps, streams=self._stream_counts(imp.get("streams")), references_invalid=self.refs_dropped)
        q.reply(self.keys.status, encode(st))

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
        from kpid.errors import ValidationError
        from kpid.wire import ModeCommand, ModeReply, decode, encode

        key = str(q.key_expr)
        cmd = self.keys.parse_mode_command(key)
        if cmd is None:
            q.reply(key, encode(ModeReply(ok=False, mode=self.mode(), reason=f"unknown mode command key {key!r}")))
            return
        data = _payload(q)
        reason = None
        if data.strip():
            try:
                reason = decode(data, ModeCommand).reason
            except ValidationError as e:
                q.reply(key, encode(ModeReply(ok=False, mode=self.mode(),
                                              reason="bad ModeCommand payload: " + "; ".join(f"{p}: {r}" for p, r in e.issues))))
                return
        self.req_seq = max(self.req_seq, self._last_req_seq()) + 1
        seq = self.req_seq
        self.sh.mode_req.write(json.dumps({"seq": seq, "cmd": cmd, "reason": reason}).encode())
        t_end = time.monotonic() + MODE_REPLY_TIMEOUT_S
        rep = None
        while time.monotonic() < t_end:
            _, data = self.sh.mode_rep.read_bytes()
            if data:
                r = json.loads(data)
                if r.get("seq") == seq:
                    rep = r
                    break
            time.sleep(0.002)
        if rep is None:
            q.reply(key, encode(ModeReply(ok=False, mode=self.mode(), reason="the supervisor did not answer in time")))
            return
        q.reply(key, encode(ModeReply(ok=bool(rep["ok"]), mode=rep["mode"], reason=rep.get("reason"))))

    def _last_req_seq(self) -> int:
        _, data = self.sh.mode_req.read_bytes()
        return int(json.loads(data).get("seq", 0)) if data else 0
