"""KpidClient: one connection to one kpid daemon (robot ``robot``) over Zenoh."""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Literal, Optional, Union

import zenoh

from kpid_client.codec import WIRE_VERSION, Payload, payload_bytes, reply_object
from kpid_client.errors import BadReply, NoReply, zenoh_reason
from kpid_client.keys import HANDS, Keys
from kpid_client.messages import Event, InteractionState, ModeCommand, Status
from kpid_client.reference import reference_message
from kpid_client.replies import ModeReply, SubmitReply
from kpid_client.session import DEFAULT_CONNECT, config_endpoints, endpoint_list, open_session
from kpid_client.subscriptions import Latest, Subscription, subscribe_alive, subscribe_json


class KpidClient:
    """A connection to one kpid daemon (robot ``robot``) over Zenoh.

    ``connect``: endpoint(s) the daemon listens on (default: the ``zenoh_config`` file's
    ``connect.endpoints``, else ``tcp/127.0.0.1:7447``; ``[]`` for none); ``mode``: the Zenoh
    session mode, ``client`` (default) or ``peer``; multicast scouting is off. ``zenoh_config``:
    this client's Zenoh config file (JSON5) with its TLS client certificate or user/password, for
    a daemon that requires them (``configs/zenoh-robot.json5``); a missing or bad file raises
    ConfigFileError naming it.
    ``timeout``: default seconds to wait for a reply. Pass ``session`` to reuse an open Zenoh
    session (it is then not closed by :meth:`close`). Raises ConnectError when the session
    cannot be opened. Use as a context manager, or call :meth:`close`.
    """

    def __init__(
        self,
        robot: str = "g1",
        connect: Union[str, Sequence[str], None] = None,
        *,
        mode: Literal["client", "peer"] = "client",
        timeout: float = 3.0,
        session: Optional[zenoh.Session] = None,
        zenoh_config: Union[str, os.PathLike, None] = None,
    ):
        self.keys = Keys(robot)
        self.robot = robot
        if connect is None:
            connect = (config_endpoints(zenoh_config) if zenoh_config is not None else None) or DEFAULT_CONNECT
        self.endpoints: list[str] = endpoint_list(connect)
        self.zenoh_config = zenoh_config
        self.timeout = float(timeout)
        self._own_session = session is None
        self._lock = threading.Lock()
        self._ref_pubs: dict[str, Any] = {}
        self._ref_seq: dict[str, int] = {h: 0 for h in HANDS}
        self._latest: Optional[Latest] = None
        self.session: zenoh.Session = open_session(self.endpoints, mode, zenoh_config) if session is None else session

    # -- lifetime

    def close(self) -> None:
        """Stop every subscription of this client and close the session (if it opened it)."""
        with self._lock:
            latest, self._latest = self._latest, None
            pubs, self._ref_pubs = self._ref_pubs, {}
        if latest is not None:
            latest.close()
        for pub in pubs.values():
            try:
                pub.undeclare()
            except zenoh.ZError:
                pass
        if self._own_session and not self.session.is_closed():
            self.session.close()

    def __enter__(self) -> "KpidClient":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- queries

    def _query(self, key: str, payload: Optional[bytes], timeout: Optional[float]) -> dict[str, Any]:
        t = self.timeout if timeout is None else float(timeout)
        t0 = time.monotonic()
        try:
            for reply in self.session.get(key, payload=payload, timeout=t):
                if reply.ok is not None:
                    return reply_object(key, reply.ok.payload.to_bytes())
                err = reply.err
                text = err.payload.to_bytes().decode("utf-8", "replace") if err is not None else "unknown error"
                raise BadReply(key, f"error reply: {text}")
        except zenoh.ZError as exc:
            raise BadReply(key, zenoh_reason(exc)) from None
        waited = time.monotonic() - t0
        if waited < 0.5 * t:  # the router ended the query at once: refused (access control) or unserved
            raise NoReply(key, self.endpoints, t, f"no reply (the query was ended after {waited:.2f} s with none: the "
                          "router's access control refuses this key to this client, or nothing serves it)")
        raise NoReply(key, self.endpoints, t)

    def submit(self, contract: Payload, *, timeout: Optional[float] = None) -> SubmitReply:
        """Submit a contract (a dict, or JSON as str/bytes) and return the daemon's verdict.

        A rejection is a normal reply (``accepted=False`` with ``errors``), not an exception.
        Raises NoReply when no daemon answers within ``timeout`` [s].
        """
        key = self.keys.contract_submit
        d = self._query(key, payload_bytes(contract), timeout)
        try:
            return SubmitReply.from_json(d)
        except (KeyError, TypeError, AttributeError) as exc:
            raise BadReply(key, f"not a SubmitReply: {exc!r}") from None

    def put_contract(self, contract: Payload) -> None:
        """Publish a contract on ``kpi/<robot>/contract`` without waiting for a verdict (watch
        :meth:`on_event` for ``accepted`` / ``rejected``)."""
        self.session.put(self.keys.contract, payload_bytes(contract))

    def status(self, *, timeout: Optional[float] = None) -> Status:
        """The daemon's Status (mode, backend, model, loop timing, versions, backend info)."""
        d = self._query(self.keys.status, None, timeout)
        return d  # type: ignore[return-value]

    def mode(self, command: str, *, reason: Optional[str] = None, timeout: Optional[float] = None) -> ModeReply:
        """Send a mode command (``enable``, ``hold``, ``stop`` or ``reset``) and return the reply;
        a refusal is ``ok=False`` with ``reason``."""
        key = self.keys.mode(command)
        cmd: ModeCommand = {"version": WIRE_VERSION, "reason": reason}
        d = self._query(key, payload_bytes(cmd), timeout)
        try:
            return ModeReply.from_json(d)
        except (KeyError, TypeError) as exc:
            raise BadReply(key, f"not a ModeReply: {exc!r}") from None

    def alive(self, *, timeout: float = 1.0) -> bool:
        """True when the daemon's liveliness token ``kpi/<robot>/alive`` is present."""
        try:
            for reply in self.session.liveliness().get(self.keys.alive, timeout=float(timeout)):
                if reply.ok is not None:
                    return True
        except zenoh.ZError:
            return False
        return False

    def on_alive(self, callback: Callable[[bool], None]) -> Subscription:
        """Call ``callback(True)`` when the daemon appears (also at once if it is already up) and
        ``callback(False)`` when it goes away."""
        return subscribe_alive(self.session, self.keys.alive, callback)

    # -- streams

    def on_state(self, callback: Callable[[InteractionState], None]) -> Subscription:
        """Call ``callback(state)`` for every InteractionState (100 Hz, on a Zenoh thread: keep it short)."""
        return subscribe_json(self.session, self.keys.state, callback, "state")

    def on_event(self, callback: Callable[[Event], None]) -> Subscription:
        """Call ``callback(event)`` for every Event the daemon publishes."""
        return subscribe_json(self.session, self.keys.events, callback, "event")

    def state(self, timeout: Optional[float] = 1.0) -> InteractionState:
        """The next InteractionState published after this call. The first call starts a
        background subscription that later calls reuse. Raises NoReply after ``timeout`` [s]
        (None = wait forever)."""
        with self._lock:
            if self._latest is None:
                self._latest = Latest(self.session, self.keys.state)
            latest = self._latest
        st = latest.next(timeout)
        if st is None:
            raise NoReply(self.keys.state, self.endpoints, float(timeout or 0.0), "no state")
        return st

    def states(self, *, timeout: Optional[float] = 1.0, count: Optional[int] = None) -> Iterator[InteractionState]:
        """Iterate over InteractionStates as they arrive (every one, in order; at most 1000 are
        buffered). Stops after ``count`` if given; raises NoReply when none arrives for
        ``timeout`` [s] (None = wait forever). Breaking out of the loop ends the subscription."""
        inbox: queue.Queue[InteractionState] = queue.Queue(maxsize=1000)

        def on_state(st: InteractionState) -> None:
            try:
                inbox.put_nowait(st)
            except queue.Full:
                pass

        n = 0
        with self.on_state(on_state):
            while count is None or n < count:
                try:
                    st = inbox.get(timeout=timeout)
                except queue.Empty:
                    raise NoReply(self.keys.state, self.endpoints, float(timeout or 0.0), "no state") from None
                yield st
                n += 1

    # -- teleoperation

    def send_reference(
        self,
        hand: str,
        pos_m: Sequence[float],
        quat_wxyz: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
        *,
        twist: Optional[Sequence[float]] = None,
        frame: str = "pelvis",
        seq: Optional[int] = None,
        t_ns: Optional[int] = None,
    ) -> int:
        """Stream a palm target for ``hand`` (used while that hand runs a ``stream`` motion).

        ``pos_m`` (x, y, z) [m] and ``quat_wxyz`` (unit, palm -> frame) in ``frame`` (``pelvis``,
        ``torso`` or ``world``); ``twist`` optional (vx, vy, vz [m/s], wx, wy, wz [rad/s]).
        ``seq`` defaults to this client's per-hand counter (+1 per call); ``t_ns`` to
        ``time.monotonic_ns()``, which the daemon reads on its own host's clock: from another
        host pass ``t_ns=0`` (the daemon then stamps the target on arrival), or its targets are
        dropped as stale or future-dated. References get no reply, so obvious mistakes (wrong lengths,
        non-finite numbers, a non-unit quaternion) raise ValueError here, and then nothing is
        sent or counted. Returns the seq sent.
        """
        key = self.keys.reference(hand)
        with self._lock:
            n = self._ref_seq[hand] + 1 if seq is None else int(seq)
            msg = reference_message(
                hand, pos_m, quat_wxyz, twist=twist, frame=frame, seq=n,
                t_ns=time.monotonic_ns() if t_ns is None else int(t_ns),
            )
            self._ref_seq[hand] = n
            pub = self._ref_pubs.get(hand)
            if pub is None:
                pub = self._ref_pubs[hand] = self.session.declare_publisher(key)
        pub.put(payload_bytes(msg))
        return n
