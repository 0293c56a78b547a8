"""Shared-memory primitives of the daemon: arena, seqlock slots, SPSC ring (incl. two-process stress)."""

from __future__ import annotations

import multiprocessing as mp
import os
import time

import numpy as np
import pytest

from kpid.daemon.ring import Ring
from kpid.daemon.seqlock import Layout, RecordSlot, SeqlockSlot
from kpid.daemon import seqlock as sl
from kpid.daemon.shm import Arena, ShmError, plan_regions, remove_stale

N_WORDS = 2048  # 16 KiB payload: a copy takes long enough for writers to interleave


def _name(tag: str) -> str:
    return f"kpidtest-{tag}-{os.getpid()}"


def test_regions_are_cache_line_aligned_and_disjoint():
    """Every region starts on a 64-byte boundary and does not overlap the next."""
    regs, total = plan_regions({"a": 10, "b": 64, "c": 1})
    assert [o for o, _ in regs.values()] == [0, 64, 128]
    assert total == 192


def test_attach_sees_what_create_wrote_and_missing_segment_raises():
    """A second attachment maps the same bytes; attaching a missing name raises ShmError."""
    a = Arena.create(_name("att"), {"x": 64})
    try:
        b = Arena.attach(a.name, {"x": 64})
        a.array("x", np.int64)[3] = 42
        assert b.array("x", np.int64)[3] == 42
        b.close()
    finally:
        a.close()
    with pytest.raises(ShmError):
        Arena.attach(_name("missing"), {"x": 64})


def test_remove_stale_unlinks_segments_of_dead_pids_only():
    """Segments named after a pid that no longer runs are removed; ours stays."""
    dead = 2**22 + 12345  # above pid_max on most systems
    stale = Arena.create(f"kpid-stalebot-{dead}", {"x": 8})
    live = Arena.create(f"kpid-stalebot-{os.getpid()}", {"x": 8})
    stale.owner = False
    try:
        removed = remove_stale("stalebot")
        assert f"kpid-stalebot-{dead}" in removed and f"kpid-stalebot-{os.getpid()}" not in removed
    finally:
        stale.close()
        live.close()


def test_seqlock_roundtrip_and_counter():
    """A write is read back whole; the counter is even after each write and grows by 2."""
    buf = bytearray(SeqlockSlot.size_for(64))
    s = SeqlockSlot(buf)
    out = np.zeros(64, dtype=np.uint8)
    assert s.read_into(out) == 0  # never written
    assert s.write(b"hello") == 2
    assert s.read_into(out) == 2 and out[:5].tobytes() == b"hello"
    assert s.write(np.arange(8, dtype=np.uint8)) == 4
    assert s.read_bytes() == (4, bytes(range(8)))
    assert s.read_bytes(min_seq=4) == (4, None)
    with pytest.raises(ValueError):
        s.write(b"x" * 65)


def test_seqlock_reader_refuses_a_write_in_progress():
    """While the counter is odd a reader gets no copy (-1 after its retries), never a half-written one."""
    buf = bytearray(SeqlockSlot.size_for(8))
    s = SeqlockSlot(buf)
    s.write(b"AAAAAAAA")
    p = s.begin_write()
    p[:4] = np.frombuffer(b"BBBB", dtype=np.uint8)
    s.max_tries = 5
    out = np.zeros(8, dtype=np.uint8)
    assert s.read_into(out) == -1
    s.end_write(8)
    assert s.read_into(out) == 4 and out.tobytes() == b"BBBBAAAA"


def test_checksummed_slot_rejects_a_copy_torn_by_reordered_stores():
    """What a weakly ordered CPU can show a reader: the counter even and unchanged, but payload
    bytes that are not the ones published with it. With the checksum (the default off x86) the
    copy is refused (-1 after the retries) until a consistent one is there; without it (x86,
    which cannot reorder stores) it would be returned."""
    for checksum in (True, False):
        buf = bytearray(SeqlockSlot.size_for(16))
        s = SeqlockSlot(buf, checksum=checksum)
        s.write(b"A" * 16)
        s.payload[:8] = np.frombuffer(b"B" * 8, dtype=np.uint8)  # half of a write seen early
        s.max_tries = 5
        out = np.zeros(16, dtype=np.uint8)
        if checksum:
            assert s.read_into(out) == -1 and s.read_bytes() == (-1, None)
            s.write(b"B" * 8 + b"A" * 8)  # the rest arrives: the same bytes, now with their CRC
            assert s.read_into(out) == 4 and out.tobytes() == b"B" * 8 + b"A" * 8
        else:
            assert s.read_into(out) == 2 and out.tobytes() == b"B" * 8 + b"A" * 8  # torn, undetected
    assert SeqlockSlot(bytearray(64)).checksum == sl.CHECKSUM_DEFAULT


def test_layout_record_fields_and_record_slot():
    """Int and float fields share one buffer; a RecordSlot carries a record through shared bytes."""
    lay = Layout([("tick", 1, "i"), ("q", 3, "f"), ("flags", 2, "i")])
    assert lay.nbytes == 48
    buf = bytearray(RecordSlot.size_for(lay))
    w, r = RecordSlot(buf, lay), RecordSlot(buf, lay)
    v = w.begin()
    v["tick"][0] = 7
    v["q"][:] = (1.5, 2.5, 3.5)
    v["flags"][:] = (-1, 2**40)
    w.publish()
    assert r.read_new() and not r.read_new()
    assert r.local.get_int("tick") == 7 and r.local["q"].tolist() == [1.5, 2.5, 3.5]
    assert r.local["flags"].tolist() == [-1, 2**40]
    with pytest.raises(ValueError):
        Layout([("a", 1, "x")])


def test_ring_fifo_wraps_and_drops_when_full():
    """Records come out in order across the wrap; a full ring drops and counts, never blocks."""
    buf = bytearray(Ring.size_for(256))
    prod, cons = Ring(buf), Ring(buf)
    got = []
    for k in range(40):
        assert prod.push(k % 7, 1000 + k, bytes([k]) * (k % 13))
        got += cons.pop_all()
    assert [g[2] for g in got] == [1000 + k for k in range(40)]
    assert all(g[3] == bytes([k]) * (k % 13) and g[0] == k % 7 for k, g in enumerate(got))
    n_ok = 0
    while prod.push(1, 0, b"x" * 40):
        n_ok += 1
    assert n_ok >= 3 and prod.dropped == 1
    assert not prod.push(1, 0, b"y" * 200)  # larger than half the ring
    assert prod.dropped == 2
    assert len(cons.pop_all()) == n_ok and cons.used() == 0


# ---------------------------------------------------------------------------- two processes


def _seq_writer(name: str, regions: dict, seconds: float, checksum: bool = False) -> None:
    a = Arena.attach(name, regions)
    s = SeqlockSlot(a.buf("slot"), checksum=checksum)
    rec = np.zeros(N_WORDS, dtype=np.int64)
    k = 0
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        k += 1
        p = s.begin_write()
        view = np.ndarray((N_WORDS,), dtype=np.int64, buffer=p)
        for j in range(0, N_WORDS, 256):  # several stores, so a reader can land in between
            view[j : j + 256] = k
        s.end_write(N_WORDS * 8)
    rec[0] = k
    a.array("done", np.int64)[0] = k


def _ring_producer(name: str, regions: dict, n: int) -> None:
    a = Arena.attach(name, regions)
    r = Ring(a.buf("ring"))
    for k in range(n):
        payload = np.full(1 + k % 50, k, dtype=np.int64)
        while not r.push(k % 3, k, payload):
            pass  # the test wants every record; the daemon's producers drop instead
    a.array("done", np.int64)[0] = 1


@pytest.mark.parametrize("checksum", [False, True], ids=["plain", "checksummed"])
def test_seqlock_two_processes_reader_never_sees_a_torn_value(checksum):
    """A writer process rewrites a 16 KiB payload (all words = k) as fast as it can; the reader
    in this process checks that every copy it gets has all words equal and that k never goes back
    (plain, as on x86, and with the CRC the slots carry on weakly ordered CPUs)."""
    regions = {"slot": SeqlockSlot.size_for(N_WORDS * 8), "done": 8}
    a = Arena.create(_name("seqstress"), regions)
    try:
        s = SeqlockSlot(a.buf("slot"), checksum=checksum)
        ctx = mp.get_context("spawn")
        p = ctx.Process(target=_seq_writer, args=(a.name, regions, 1.5, checksum))
        p.start()
        out = np.zeros(N_WORDS * 8, dtype=np.uint8)
        words = out.view(np.int64)
        good = torn = last = retries = 0
        t_end = time.monotonic() + 20
        while p.is_alive() and time.monotonic() < t_end:
            seq = s.read_into(out)
            if seq <= 0:
                continue
            if words.min() != words.max():
                torn += 1
            if words[0] < last:
                torn += 1
            last = int(words[0])
            good += 1
        p.join(10)
        retries = s.retries
        assert p.exitcode == 0
        assert torn == 0
        assert good > 100 and last > 100
        assert retries > 0, "the stress did not make reader and writer overlap (no retry seen)"
    finally:
        a.close()


def test_ring_two_processes_every_record_arrives_in_order():
    """A producer process pushes 20,000 variable-length records (retrying when full); the consumer
    gets them all, in order, with intact payloads."""
    n = 20_000
    regions = {"ring": Ring.size_for(1 << 14), "done": 8}
    a = Arena.create(_name("ringstress"), regions)
    try:
        r = Ring(a.buf("ring"))
        p = mp.get_context("spawn").Process(target=_ring_producer, args=(a.name, regions, n))
        p.start()
        k = 0
        t_end = time.monotonic() + 60
        while k < n and time.monotonic() < t_end:
            for topic, flags, t_ns, payload in r.pop_all():
                w = np.frombuffer(payload, dtype=np.int64)
                assert t_ns == k and topic == k % 3 and w.size == 1 + k % 50 and np.all(w == k)
                k += 1
        p.join(10)
        assert k == n and p.exitcode == 0
    finally:
        a.close()
