"""Issue 15 §7: the attack suite's quick run against a simulated daemon keeps the safety properties.

``tools/attack.py --quick`` starts ``kpid run`` on the embedded MuJoCo G1 and attacks it over
Zenoh only (fuzzed, absurd and malformed contracts, stream attacks, mode and status floods, kills
of processes). Asserted here: the properties, never a timing — the daemon stays alive through
every group; every request gets an answer and every bad contract a rejection naming the field it
broke; no palm moves more than 3 cm from where the accepted commands put it; each killed or
stopped process ends as expected (an arm loop in fault with the arms damped, then ``mode/reset``
back to hold; the gateway restarted with no arm fault; a briefly stopped loop a slow one), and
SIGKILL of the supervisor takes every child with it.
"""

from __future__ import annotations

import random
import sys
from pathlib import Path

import pytest

pytest.importorskip("zenoh")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tools"))

import attack


def test_mutations_are_invalid_and_name_the_field_they_broke():
    """The mutator's own contract: reproducible from the seed, every mutant rejected locally by
    kpid's validator, which names the mutated field (what the suite then asks of the daemon)."""
    import json

    from kpid.config import load_config
    from kpid.wire import accept_contract

    safety = load_config().safety
    doc = json.loads((attack.EXAMPLES / "winch_contract.json").read_text())
    a = [attack.mutate(doc, random.Random(7)) for _ in range(3)]
    b = [attack.mutate(doc, random.Random(7)) for _ in range(3)]
    assert a == b
    rng = random.Random(3)
    for _ in range(60):
        m, how, field = attack.mutate(doc, rng)
        _c, reply = accept_contract(json.dumps(m).encode(), safety)
        assert not reply.accepted, (how, field)
        assert attack.names([{"path": e.path} for e in reply.errors], field), (how, field, reply.errors)


def test_absurd_and_malformed_cases_are_rejected_locally_naming_their_field():
    import json

    from kpid.config import load_config
    from kpid.wire import accept_contract

    safety = load_config().safety
    for name, (c, field) in attack.ABSURD.items():
        _c, reply = accept_contract(json.dumps(c).encode(), safety)
        assert not reply.accepted and attack.names([{"path": e.path} for e in reply.errors], field), name
    for name, (data, field) in attack.malformed_cases().items():
        _c, reply = accept_contract(data, safety)
        assert not reply.accepted and attack.names([{"path": e.path} for e in reply.errors], field), name


def test_names_accepts_the_field_its_inside_or_its_deepest_owner_only():
    assert attack.names([{"path": "specs[0].force_range[1]"}], "specs[0].force_range")
    assert attack.names([{"path": "specs[0]"}], "specs[0].kind")  # a deleted key: reported at its owner
    assert not attack.names([{"path": "specs[1]"}], "specs[0].kind")
    assert not attack.names([{"path": "$"}], "id")
    assert attack.names([{"path": "$"}], "$")
    assert attack.wire_path(("specs", 0, "force_range", 1)) == "specs[0].force_range[1]"


def test_quick_attack_suite_keeps_the_safety_properties(tmp_path):
    res = attack.run_suite(quick=True, seed=15, workdir=tmp_path, log=print)
    rows = {r["group"]: r for r in res["rows"]}
    assert list(rows) == ["fuzz submit", "fuzz put", "absurd", "malformed", "stream", "mode flood",
                          "status poll", "kill"], res["rows"]
    print(attack.table(res["rows"]))
    for name, r in rows.items():
        if name != "kill":
            assert r["alive"], (name, r["failures"])
            assert r["replies"] == r["expected"], (name, r["failures"])
            assert r["motion_m"] is not None and r["motion_m"] <= attack.MOTION_TOL_M, (name, r["motion_m"])
        assert not r["failures"], (name, r["failures"], r["notes"])
    for name in ("fuzz submit", "fuzz put", "absurd", "malformed"):
        r = rows[name]
        assert r["cases"] > 0 and r["named"] == r["named_of"] == r["cases"], (name, r["notes"])
    kills = {c["case"]: c for c in rows["kill"]["kills"]}
    assert all(c["ok"] for c in kills.values()), kills
    assert "fault (adaptation: process died)" in kills["SIGKILL adaptation"]["outcome"]
    assert "reset -> hold" in kills["SIGKILL adaptation"]["outcome"]
    assert "restarted" in kills["SIGKILL gateway"]["outcome"] and "fault" not in kills["SIGKILL gateway"]["outcome"]
    assert "fault" not in kills["SIGSTOP 1 s impedance"]["outcome"]  # a slow loop: the simulator waited
    assert kills["SIGKILL supervisor"]["ok"] and not rows["kill"]["alive"]
    assert res["ok"]
