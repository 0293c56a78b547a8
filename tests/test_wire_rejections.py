"""Every bad payload gets a rejection naming the deepest field it can (issue 15 §4): a lone
surrogate or bad UTF-8 in a string, NaN/Infinity tokens, excessive nesting, an unknown nested
field, a malformed byte; at the wire layer and through the gateway (reply and ``rejected`` event,
on put as well as submit), without an exception escaping."""

from __future__ import annotations

import copy
import json
import threading
from pathlib import Path
from types import SimpleNamespace

import msgspec
import pytest

from kpid.wire import accept_contract, encode
from kpid.wire import limits as L

EXAMPLES = Path(__file__).resolve().parents[1] / "schemas" / "examples"


def _winch() -> dict:
    return json.loads((EXAMPLES / "winch_contract.json").read_text())


def _text(d: dict | None = None) -> str:
    return json.dumps(_winch() if d is None else d)


def _reject(data) -> dict[str, str]:
    c, reply = accept_contract(data)
    assert c is None and not reply.accepted
    encode(reply)  # a rejection can always be sent
    return {e.path: e.reason for e in reply.errors}


def _with_timeout(token: str) -> bytes:
    d = _winch()
    return _text(d).replace(f'"timeout_s": {json.dumps(d["timeout_s"])}', f'"timeout_s": {token}').encode()


# -- payloads ------------------------------------------------------------------------------

def _lone_surrogate_id() -> bytes:
    return _text().replace('"winch-1"', '"winch\\ud800"').encode()


def _bad_utf8_description() -> bytes:
    return _text().encode().replace(b'"Turn the', b'"\xff Turn the')


def _deep(n: int) -> bytes:
    return _text().replace('"timeout_s": ', '"timeout_s": ' + "[" * n + "]" * n + ', "x": ').encode()


def _unknown_nested() -> bytes:
    d = _winch()
    d["specs"][0]["direction"]["bogus"] = 1
    return _text(d).encode()


# -- the wire layer ------------------------------------------------------------------------

def test_a_lone_surrogate_in_id_names_id_and_the_reply_encodes():
    errs = _reject(_lone_surrogate_id())
    assert "surrogate" in errs["id"]


def test_a_lone_surrogate_in_a_field_name_names_that_field():
    errs = _reject(_text().replace('"timeout_s"', '"time\\udc00"').encode())
    (path, reason), = errs.items()
    assert path.startswith("time") and "surrogate" in reason


def test_bytes_that_are_not_utf8_name_the_string_field():
    errs = _reject(_bad_utf8_description())
    assert "UTF-8" in errs["description"]


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity"])
def test_a_non_finite_token_names_its_field(token):
    errs = _reject(_with_timeout(token))
    assert token in errs["timeout_s"] and "byte" in errs["timeout_s"]


def test_a_nan_beside_an_unknown_field_is_still_named():
    d = _winch()
    d["specs"][0]["bogus"] = 1
    data = _text(d).replace('"bogus": 1', '"bogus": 1, "max_n": NaN').encode()
    errs = _reject(data)
    assert "NaN" in errs["specs[0].max_n"]


@pytest.mark.parametrize("n", [L.MAX_NESTING + 1, 1000, 100_000])
def test_deep_nesting_is_refused_with_a_reason_not_a_recursion_error(n):
    errs = _reject(_deep(n))
    (path, reason), = errs.items()
    assert path == "timeout_s" and f"nested deeper than {L.MAX_NESTING}" in reason


def test_a_deep_message_that_is_only_nesting_is_refused_at_the_root():
    errs = _reject(b"[" * 1000 + b"]" * 1000)
    assert "nested deeper" in errs["$"]


def test_nesting_within_the_limit_is_an_ordinary_type_error():
    errs = _reject(_deep(3))
    assert "timeout_s" in errs and "nested" not in errs["timeout_s"]


def test_an_unknown_nested_field_is_named_at_its_path():
    errs = _reject(_unknown_nested())
    assert "unknown field" in errs["specs[0].direction.bogus"]


def test_a_malformed_byte_names_the_field_it_falls_in():
    data = _text().replace('"timeout_s": ', '"timeout_s": 1.2.3, "x": ').encode()
    errs = _reject(data)
    assert "timeout_s" in errs and "not valid JSON" in errs["timeout_s"]


def test_a_valid_contract_is_still_accepted():
    c, reply = accept_contract(_text().encode())
    assert c is not None and reply.accepted


# -- single-field mutations: accepted, or rejected naming the field or an ancestor -------------

def _nested(n: int):
    v: list = []
    for _ in range(n):
        v = [v]
    return v


_BAD_VALUES = [None, True, -1, 1e300, "x", "\ud800", [], {}, _nested(L.MAX_NESTING + 2)]


def _leaves(v, p="$"):
    if isinstance(v, dict):
        for k, x in v.items():
            yield from _leaves(x, k if p == "$" else f"{p}.{k}")
    elif isinstance(v, list) and v:
        for i, x in enumerate(v):
            yield from _leaves(x, f"{p}[{i}]")
    else:
        yield p


def _set(d, path, value):
    import re

    toks = [int(i) if i else n for i, n in re.findall(r"\[(\d+)\]|([^.\[\]]+)", path)]
    cur = d
    for t in toks[:-1]:
        cur = cur[t]
    cur[toks[-1]] = value


def _related(err: str, field: str) -> bool:
    """``err`` is ``field``, an ancestor, or inside it."""
    if err == "$" or err == field:
        return True
    return field.startswith(err + ".") or field.startswith(err + "[") or err.startswith(field + ".") \
        or err.startswith(field + "[")


@pytest.mark.parametrize("example", ["winch_contract.json", "box_contract.json", "writing_contract.json",
                                     "teleop_contract.json"])
def test_single_field_mutations_name_the_mutated_field(example):
    """Every leaf of a valid contract replaced by each of a few bad values (a deterministic sweep,
    hypothesis is not installed): accepted, or rejected naming that field, an ancestor or a part of
    it (or, for a rule on a pair of fields, a reason that names it) - never only ``$``."""
    base = json.loads((EXAMPLES / example).read_text())
    unnamed = []
    for field in list(_leaves(base)):
        for bad in _BAD_VALUES:
            d = copy.deepcopy(base)
            _set(d, field, bad)
            data = json.dumps(d, ensure_ascii=True).encode()  # the surrogate as a \\ud800 escape
            c, reply = accept_contract(data)
            encode(reply)
            if reply.accepted:
                continue
            name = field.rsplit(".", 1)[-1]
            if not any((_related(e.path, field) and (e.path != "$" or field == "$"))
                       or name in e.reason  # a rule on a pair ("give exactly one of speed_m_s or duration_s")
                       for e in reply.errors):
                unnamed.append((field, repr(bad)[:20], [(e.path, e.reason[:60]) for e in reply.errors][:3]))
    assert not unnamed, unnamed[:10]


# -- the gateway -----------------------------------------------------------------------------

class _Pub:
    def __init__(self):
        self.sent: list[bytes] = []

    def put(self, data: bytes) -> None:
        self.sent.append(data)


class _Ring:
    def push(self, *a, **k):
        return True


def _gateway():
    from kpid.daemon.gateway_proc import GatewayChild

    gw = GatewayChild.__new__(GatewayChild)  # no daemon: only what a rejection touches
    gw.cfg = SimpleNamespace(safety=None)
    gw.pub_events = _Pub()
    gw.lock = threading.Lock()
    gw.log = _Ring()
    gw.keys = SimpleNamespace(contract_submit="kpi/test/contract/submit")
    return gw


class _Sample:
    def __init__(self, data: bytes):
        self.payload = SimpleNamespace(to_bytes=lambda: data)
        self.replies: list[tuple[str, bytes]] = []

    def reply(self, key, data):
        self.replies.append((key, data))


_GATEWAY_CASES = {
    "surrogate": (_lone_surrogate_id, "id"),
    "utf8": (_bad_utf8_description, "description"),
    "nan": (lambda: _with_timeout("NaN"), "timeout_s"),
    "deep": (lambda: _deep(1000), "timeout_s"),
    "unknown": (_unknown_nested, "specs[0].direction.bogus"),
}


@pytest.mark.parametrize("case", sorted(_GATEWAY_CASES))
def test_the_gateway_replies_with_a_rejection_naming_the_field(case):
    from kpid.wire import SubmitReply

    make, field = _GATEWAY_CASES[case]
    gw = _gateway()
    q = _Sample(make())
    gw._q_submit(q)
    (_key, body), = q.replies
    reply = msgspec.json.decode(body, type=SubmitReply)
    assert not reply.accepted and field in [e.path for e in reply.errors]
    (ev,) = [json.loads(x) for x in gw.pub_events.sent]
    assert ev["kind"] == "rejected" and field in [e["path"] for e in ev["errors"]]


@pytest.mark.parametrize("case", sorted(_GATEWAY_CASES))
def test_a_put_of_a_bad_contract_emits_a_rejected_event_naming_the_field(case):
    make, field = _GATEWAY_CASES[case]
    gw = _gateway()
    gw._on_contract_put(_Sample(make()))
    (ev,) = [json.loads(x) for x in gw.pub_events.sent]
    assert ev["kind"] == "rejected" and ev["detail"]["source"] == "put"
    assert field in [e["path"] for e in ev["errors"]]


def test_a_validator_crash_is_still_a_rejection_with_an_event(monkeypatch):
    import kpid.wire

    def boom(data, safety=None):
        raise RuntimeError("bug \ud800")

    monkeypatch.setattr(kpid.wire, "accept_contract", boom)
    gw = _gateway()
    q = _Sample(_lone_surrogate_id())
    gw._q_submit(q)
    (_key, body), = q.replies
    assert json.loads(body)["accepted"] is False
    assert [json.loads(x)["kind"] for x in gw.pub_events.sent] == ["rejected"]


def test_a_failing_accept_is_still_a_rejection_not_an_exception(monkeypatch):
    gw = _gateway()

    def boom(data, source="submit"):
        raise RuntimeError("unexpected")

    monkeypatch.setattr(gw, "accept", boom)
    q = _Sample(b"{}")
    gw._q_submit(q)
    (_key, body), = q.replies
    got = json.loads(body)
    assert got["accepted"] is False and "unexpected" in got["errors"][0]["reason"]
    gw._on_contract_put(_Sample(b"{}"))
    assert [json.loads(x)["kind"] for x in gw.pub_events.sent] == ["rejected", "rejected"]
