"""Time series read out of one kpid MCAP log, as numpy arrays (one pass over the file).

Times are seconds on one axis for the whole run (:attr:`LogSeries.t_end` is its end), so every
figure of a run shares it: simulated time for a lockstep log (``kpid try``, ``kpid eval``: the
clock starts at 0), the time since the first record for a daemon log (``kpid run``: its clock is
the monotonic clock, whose origin means nothing).

A run can hold several contracts (a task's stages, a contract sent while another ran, a revision):
:attr:`LogSeries.spans` says when each ran (from the contract id every ``/reference`` record
carries, else from the ``applied`` events), and the per-spec series (:attr:`LogSeries.specs`) are
cut to their contract's span, so a spec is only ever drawn under its own contract's names.
Any stream may be missing (a run that faulted before any contract has no ``/adaptation``, an
empty log has nothing): the series is then empty and :mod:`kpid.plot.figures` says so.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kpid.log.reader import LogReader
from kpid.plot.timeline import (
    ContractSpan,
    Marker,
    spans_from_events,
    spans_from_references,
)

_TOPICS = ("/reference/left", "/reference/right", "/theta", "/wrench_estimate", "/wrench_ground_truth",
           "/adaptation", "/contract", "/events")
HANDS = ("left", "right")


@dataclass
class SpecSeries:
    """One spec of one contract over that contract's span (``t`` in s on the run's axis)."""

    contract_id: str
    index: int
    name: str
    hand: str
    requirement: str
    space: str
    f_min: float | None
    f_max: float | None
    subspace: bool = False  # a 2-D direction: the force is the norm of its projection
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    force: np.ndarray = field(default_factory=lambda: np.zeros(0))  # measured (the estimate) [N | N·m]
    predicted: np.ndarray = field(default_factory=lambda: np.zeros(0))  # the adaptation's prediction
    stiffness: np.ndarray = field(default_factory=lambda: np.zeros(0))  # along the direction [N/m | N·m/rad]

    @property
    def key(self) -> tuple[str, str, str, str]:
        """Specs of different contracts with this key are one row of the bands figure."""
        return (self.name, self.hand, self.requirement, self.space)

    def __getitem__(self, k: str):
        return getattr(self, k)


@dataclass
class LogSeries:
    """The streams the plots need, per hand where it applies. Times in s on the run's axis."""

    path: Path
    metadata: dict = field(default_factory=dict)
    clock: str = "simulated"  # "simulated" (lockstep, from 0) or "daemon" (since the first record)
    t0_ns: int = 0  # the log time that is t = 0
    t_end: float = 0.0  # the last record's time [s]
    ref_t: dict = field(default_factory=dict)  # hand -> (n,)
    palm: dict = field(default_factory=dict)  # hand -> (n, 3) measured palm position [m], world frame
    conditioned: dict = field(default_factory=dict)  # hand -> (n, 3) conditioned reference [m]
    nominal: dict = field(default_factory=dict)  # hand -> (n, 3) nominal reference [m]
    ref_contract: dict = field(default_factory=dict)  # hand -> (n,) contract id of each sample (None in hold)
    rho: dict = field(default_factory=dict)  # hand -> (n,)
    theta_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    stiffness_diag: dict = field(default_factory=dict)  # hand -> (n, 6) diagonal of Kp (world)
    wrench_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wrench_est: dict = field(default_factory=dict)  # hand -> (n, 6)
    wrench_true: dict = field(default_factory=dict)  # hand -> (n, 6)
    adapt_t: np.ndarray = field(default_factory=lambda: np.zeros(0))  # every /adaptation record
    specs: list = field(default_factory=list)  # SpecSeries, per contract span, in order
    contracts: dict = field(default_factory=dict)  # id -> the /contract message (dict)
    spans: list = field(default_factory=list)  # ContractSpan, in time order
    markers: list = field(default_factory=list)  # Marker: faults, contracts applied, contract ends
    contract_id: str = ""  # the last contract of the log

    def hands_moving(self, span: ContractSpan | None = None) -> list[str]:
        """Hands whose nominal reference moved more than 1 cm (within ``span``), the most moving
        first; at least one when there are reference records at all."""
        span_of = {}
        for h, p in self.nominal.items():
            sel = self.in_span(h, span)
            if sel.sum():
                span_of[h] = float(np.ptp(p[sel], axis=0).max())
        out = sorted((h for h, v in span_of.items() if v > 0.01), key=lambda h: -span_of[h])
        return out or sorted(span_of, key=lambda h: -span_of[h])[:1]

    def in_span(self, hand: str, span: ContractSpan | None) -> np.ndarray:
        """Mask of ``hand``'s reference samples within ``span`` (all of them for None)."""
        t = self.ref_t.get(hand, np.zeros(0))
        if span is None:
            return np.ones(len(t), dtype=bool)
        return span.contains(t)


def _arr(rows, dtype=float) -> np.ndarray:
    return np.array(rows, dtype=dtype)


def _vec(x, n: int) -> list:
    """A logged vector (null = not finite) as n floats."""
    if not isinstance(x, (list, tuple)) or len(x) != n:
        return [np.nan] * n
    return [np.nan if v is None else float(v) for v in x]


def _num(x) -> float:
    return np.nan if x is None else float(x)


def load_series(path: str | Path | list) -> LogSeries:
    """Read the plotted streams of one log, or of a rotated log's parts given in order."""
    parts = [Path(p) for p in path] if isinstance(path, (list, tuple)) else [Path(path)]
    s = LogSeries(path=parts[0])
    raw: list[tuple[str, int, dict]] = []
    for i, part in enumerate(parts):
        reader = LogReader(part)
        raw.extend((topic, t_ns, msg) for topic, t_ns, msg in reader.messages(_TOPICS) if isinstance(msg, dict))
        if i == 0:
            s.metadata = dict(reader.info.metadata)
    daemon = "backend" in (s.metadata.get("kpid.run") or {})  # the daemon names its backend; try/eval do not
    s.clock = "daemon" if daemon else "simulated"
    s.t0_ns = min((t for _, t, _ in raw), default=0) if daemon else 0
    sec = 1e-9
    refs: dict[str, list] = {h: [] for h in HANDS}
    theta, west, wtrue, adapt, events = [], [], [], [], []
    t_last = 0.0
    for topic, t_ns, msg in raw:
        t = (t_ns - s.t0_ns) * sec
        t_last = max(t_last, t)
        if topic.startswith("/reference/"):
            h = msg.get("hand") or topic.rsplit("/", 1)[-1]
            if h in refs and "pos_m" in msg:
                nominal = msg.get("nominal_pos_m") or msg["pos_m"]
                refs[h].append((t, _vec(msg.get("palm_pos_m"), 3), _vec(msg["pos_m"], 3), _vec(nominal, 3),
                                msg.get("contract_id")))
        elif topic == "/theta":
            theta.append((t, msg))
        elif topic == "/wrench_estimate":
            west.append((t, _vec(msg.get("left"), 6), _vec(msg.get("right"), 6)))
        elif topic == "/wrench_ground_truth":
            wtrue.append((t, _vec(msg.get("left"), 6), _vec(msg.get("right"), 6)))
        elif topic == "/adaptation":
            adapt.append((t, msg.get("specs") or []))
        elif topic == "/contract":
            if isinstance(msg.get("id"), str):
                s.contracts[msg["id"]] = msg
                s.contract_id = msg["id"]
        elif topic == "/events":
            events.append((_event_t(msg, t_ns, s.t0_ns), msg))
    s.t_end = t_last
    for h, rows in refs.items():
        if rows:
            s.ref_t[h] = _arr([r[0] for r in rows])
            s.palm[h] = _arr([r[1] for r in rows])
            s.conditioned[h] = _arr([r[2] for r in rows])
            s.nominal[h] = _arr([r[3] for r in rows])
            s.ref_contract[h] = np.array([r[4] for r in rows], dtype=object)
    _theta(s, theta)
    _wrenches(s, west, wtrue)
    events.sort(key=lambda e: e[0])
    s.spans = spans_from_references(s.ref_t, s.ref_contract, events, s.t_end) if s.ref_t else \
        spans_from_events(events, s.t_end)
    s.markers = _markers(events, s.spans)
    if adapt:
        s.adapt_t = _arr([r[0] for r in adapt])
    s.specs = _spec_series(adapt, s.spans, s.contracts)
    if not s.contract_id and s.spans:
        s.contract_id = s.spans[-1].id
    return s


def _event_t(msg: dict, t_ns: int, t0_ns: int) -> float:
    t = msg.get("t_ns")
    return ((t if isinstance(t, int) else t_ns) - t0_ns) * 1e-9


def _theta(s: LogSeries, theta: list) -> None:
    if not theta:
        return
    s.theta_t = _arr([r[0] for r in theta])
    for h in HANDS:
        s.rho[h] = _arr([_num((m.get(h) or {}).get("rho")) for _, m in theta])
        diag = []
        for _, m in theta:
            k = (m.get(h) or {}).get("stiffness")
            ok = isinstance(k, list) and len(k) == 6 and all(isinstance(r, list) and len(r) == 6 for r in k)
            diag.append([_num(k[i][i]) for i in range(6)] if ok else [np.nan] * 6)
        s.stiffness_diag[h] = _arr(diag)


def _wrenches(s: LogSeries, west: list, wtrue: list) -> None:
    if not west:
        return
    s.wrench_t = _arr([r[0] for r in west])
    s.wrench_est = {h: _arr([r[1 + i] for r in west]) for i, h in enumerate(HANDS)}
    if not wtrue:
        return
    # the lockstep logs both at 100 Hz; the daemon logs ground truth at 100 Hz and estimates at
    # 200 Hz: put it on the estimate's times (linear interpolation, each component)
    tt = _arr([r[0] for r in wtrue])
    for i, h in enumerate(HANDS):
        w = _arr([r[1 + i] for r in wtrue])
        if len(tt) == len(s.wrench_t) and np.array_equal(tt, s.wrench_t):
            s.wrench_true[h] = w
        else:
            s.wrench_true[h] = np.column_stack([np.interp(s.wrench_t, tt, w[:, j]) for j in range(w.shape[1])])


def _markers(events: list, spans: list) -> list[Marker]:
    out = []
    for t, e in events:
        kind, cid = e.get("kind"), e.get("contract_id")
        if kind == "fault" and not (e.get("detail") or {}).get("already_in_fault"):
            out.append(Marker(t, "fault", str(e.get("reason") or "fault"), cid))
        elif kind == "applied":
            out.append(Marker(t, "applied", f"{cid} applied", cid))
    for sp in spans:  # spans from the references when the log has no events
        if not any(m.kind == "applied" and m.contract_id == sp.id and abs(m.t - sp.t0) < 0.05 for m in out):
            out.append(Marker(sp.t0, "applied", f"{sp.id} applied", sp.id))
        if sp.end not in ("log end", "fault", "replaced"):
            out.append(Marker(sp.t1, "ended", f"{sp.id} {sp.end}", sp.id))
    out.sort(key=lambda m: m.t)
    return out


def _contract_specs(contract: dict | None) -> list[dict] | None:
    specs = contract.get("specs") if isinstance(contract, dict) else None
    return specs if isinstance(specs, list) else None


def _spec_series(adapt: list, spans: list, contracts: dict) -> list[SpecSeries]:
    """Per span, the series of each of its contract's specs, from the /adaptation records inside it
    (records whose specs are not that contract's are left out: a record at the boundary of two
    contracts, or one the lockstep keeps writing in hold after the contract ended)."""
    from kpid.wire.directions import SUBSPACE_KINDS

    out: list[SpecSeries] = []
    times = np.array([r[0] for r in adapt]) if adapt else np.zeros(0)
    for sp in spans:
        declared = _contract_specs(contracts.get(sp.id))
        idx = np.nonzero(sp.contains(times))[0]
        rows: dict[int, list] = {}
        first: dict[int, dict] = {}
        for k in idx:
            t, specs = adapt[k]
            if not _matches(specs, declared):
                continue
            for x in specs:
                i = x.get("index")
                if isinstance(i, int):
                    rows.setdefault(i, []).append((t, x))
                    first.setdefault(i, x)
        for i in sorted(rows):
            x = first[i]
            d = declared[i] if declared is not None and i < len(declared) else {}
            kind = (d.get("direction") or {}).get("kind") if isinstance(d, dict) else None
            r = rows[i]
            out.append(SpecSeries(
                contract_id=sp.id, index=i, name=str(x.get("name") or d.get("name") or i), hand=str(x.get("hand")),
                requirement=str(x.get("requirement")), space=str(x.get("space") or "translational"),
                f_min=x.get("f_min"), f_max=x.get("f_max"), subspace=kind in SUBSPACE_KINDS,
                t=_arr([a for a, _ in r]), force=_arr([_num(y.get("force_measured")) for _, y in r]),
                predicted=_arr([_num(y.get("force_predicted")) for _, y in r]),
                stiffness=_arr([_num(y.get("stiffness")) for _, y in r]),
            ))
    return out


def _matches(specs: list, declared: list | None) -> bool:
    """The record's specs are the declared contract's (same count, hands and given names)."""
    if declared is None:
        return True
    if len(specs) != len(declared):
        return False
    for x, d in zip(specs, declared):
        if not isinstance(d, dict) or x.get("hand") != d.get("hand"):
            return False
        if d.get("name") is not None and x.get("name") != d.get("name"):
            return False
    return True
