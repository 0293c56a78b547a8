"""When each contract ran in a logged run, and the moments figures mark (faults, contract changes).

A :class:`ContractSpan` is one contract's run: from the first ``/reference`` record that carries
its id to the first one that does not (a completion, a timeout, a fault, a replacement), or, in a
log without reference records, from its ``applied`` event to the next event that ends it.
:func:`mark` draws spans and markers on a time axis; :func:`break_gaps` keeps a line from
bridging a stretch without samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Events that end the running contract (besides another contract being applied).
_ENDS = {"completed": "completed", "fault": "fault"}


@dataclass(frozen=True)
class ContractSpan:
    """Contract ``id`` ran from ``t0`` to ``t1`` [s]; ``end`` says how it ended."""

    id: str
    t0: float
    t1: float
    end: str  # completed, timed out, fault, replaced, hold, log end

    def contains(self, t: np.ndarray) -> np.ndarray:
        """Mask of the times in the span: [t0, t1), and t1 too when the log ended inside it (t1 is
        the first sample of what came next otherwise)."""
        t = np.asarray(t, dtype=float)
        return (t >= self.t0) & ((t < self.t1) | ((t <= self.t1) & (self.end == "log end")))


@dataclass(frozen=True)
class Marker:
    """A moment to mark with a vertical line: ``kind`` is fault, applied or ended."""

    t: float
    kind: str
    label: str
    contract_id: str | None = None


def _end_reason(cid: str, t1: float, next_id: str | None, events: list, last: bool) -> str:
    """How the contract ``cid`` that stopped at ``t1`` ended, from the events around then."""
    for t, e in events:
        if abs(t - t1) > 0.05 or e.get("contract_id") not in (cid, None):
            continue
        kind = e.get("kind")
        if kind in _ENDS:
            return _ENDS[kind]
        if kind == "stalled" and (e.get("detail") or {}).get("cause") == "timeout":
            return "timed out"
    if next_id is not None:
        return "replaced"
    return "log end" if last else "hold"


def spans_from_references(ref_t: dict, ref_contract: dict, events: list, t_end: float) -> list[ContractSpan]:
    """Spans from the contract id of each reference sample (the hand with the most samples)."""
    hand = max(ref_t, key=lambda h: len(ref_t[h]))
    t, ids = ref_t[hand], ref_contract[hand]
    out: list[ContractSpan] = []
    i, n = 0, len(t)
    while i < n:
        cid = ids[i]
        if cid is None:
            i += 1
            continue
        j = i
        while j + 1 < n and ids[j + 1] == cid:
            j += 1
        k = j + 1
        t1 = float(t[k]) if k < n else float(t[j])
        next_id = ids[k] if k < n else None
        out.append(ContractSpan(str(cid), float(t[i]), t1, _end_reason(str(cid), t1, next_id, events, k >= n)))
        i = k
    return _split_reapplied(out, events)


def _split_reapplied(spans: list[ContractSpan], events: list) -> list[ContractSpan]:
    """A span inside which its own contract was applied again is two spans."""
    out = []
    for sp in spans:
        again = [t for t, e in events if e.get("kind") == "applied" and e.get("contract_id") == sp.id
                 and sp.t0 + 0.05 < t < sp.t1 - 1e-9]
        t0 = sp.t0
        for t in again:
            out.append(ContractSpan(sp.id, t0, t, "replaced"))
            t0 = t
        out.append(ContractSpan(sp.id, t0, sp.t1, sp.end))
    return out


def spans_from_events(events: list, t_end: float) -> list[ContractSpan]:
    """Spans from ``applied`` events, each ended by the next event that ends it (or the log's end)."""
    out: list[ContractSpan] = []
    cur: tuple[str, float] | None = None
    for t, e in events:
        kind, cid = e.get("kind"), e.get("contract_id")
        if kind == "applied" and isinstance(cid, str):
            if cur is not None:
                out.append(ContractSpan(cur[0], cur[1], t, "replaced"))
            cur = (cid, t)
        elif cur is not None and (kind in _ENDS or kind == "stalled" and (e.get("detail") or {}).get("cause") == "timeout"
                                  or kind == "mode_changed" and (e.get("detail") or {}).get("to") != "active"):
            out.append(ContractSpan(cur[0], cur[1], t, _ENDS.get(kind, "timed out" if kind == "stalled" else "hold")))
            cur = None
    if cur is not None:
        out.append(ContractSpan(cur[0], cur[1], max(t_end, cur[1]), "log end"))
    return out


def break_gaps(t: np.ndarray, y: np.ndarray, factor: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """``t`` and ``y`` with a NaN row inserted wherever samples are more than ``factor`` times the
    median interval apart, so a plotted line stops there instead of bridging the gap."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if len(t) < 3:
        return t, y
    dt = np.diff(t)
    med = float(np.median(dt[dt > 0])) if np.any(dt > 0) else 0.0
    if med <= 0.0:
        return t, y
    cut = np.nonzero(dt > factor * med)[0] + 1
    if not len(cut):
        return t, y
    nan_row = np.full((len(cut),) + y.shape[1:], np.nan)
    return np.insert(t, cut, t[cut - 1] + med), np.insert(y, cut, nan_row, axis=0)


FAULT_STYLE = {"color": "tab:red", "lw": 1.2, "ls": "-"}
APPLIED_STYLE = {"color": "tab:green", "lw": 0.9, "ls": "--"}
ENDED_STYLE = {"color": "0.45", "lw": 0.8, "ls": ":"}
_STYLE = {"fault": FAULT_STYLE, "applied": APPLIED_STYLE, "ended": ENDED_STYLE}
_LEGEND = {"fault": "fault", "applied": "contract applied", "ended": "contract ended"}


def mark(ax, spans: list[ContractSpan], markers: list[Marker], *, label_spans: bool = False, legend: bool = True) -> None:
    """Shade every other contract span, draw a vertical line at each marker (one legend entry per
    kind); with ``label_spans``, write each contract's id at the top of its span (set the axis'
    time limits first: a span in the last quarter is labelled from its end, leftwards)."""
    x0, x1 = ax.get_xlim()
    for k, sp in enumerate(spans):
        if k % 2 == 1:
            ax.axvspan(sp.t0, sp.t1, color="0.92", zorder=0, lw=0)
        if label_spans:
            late = sp.t0 > x0 + 0.75 * (x1 - x0)
            ax.text(min(sp.t1, x1) if late else sp.t0, 1.0, f"{sp.id} " if late else f" {sp.id}",
                    transform=ax.get_xaxis_transform(), fontsize=6, va="bottom", ha="right" if late else "left",
                    color="tab:green", clip_on=False)
    seen: set[str] = set()
    for m in markers:
        lab = _LEGEND[m.kind] if legend and m.kind not in seen else None
        seen.add(m.kind)
        ax.axvline(m.t, label=lab, zorder=1.5, **_STYLE[m.kind])


def fault_notes(markers: list[Marker], limit: int = 3) -> str:
    """One line naming the first faults (for a figure's footnote), '' without faults."""
    faults = [m for m in markers if m.kind == "fault"]
    if not faults:
        return ""
    text = "; ".join(f"t={m.t:.2f} s {m.label[:70]}" for m in faults[:limit])
    more = f" (+{len(faults) - limit} more)" if len(faults) > limit else ""
    return f"faults: {text}{more}"
