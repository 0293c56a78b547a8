"""Byte layouts of the ``unitree_hg`` messages: the packed C struct and the CDR wire body.

Two layouts of the same fields (:mod:`kpid.backend.g1.idl`):

- **packed**: the C struct with natural alignment capped at 4 bytes, little-endian, as the CRC is
  defined over it (LowCmd_ 1004 bytes, LowState_ 2092 bytes). Given here as numpy structured
  dtypes (:data:`LOWCMD_DTYPE`, :data:`LOWSTATE_DTYPE`) so that fields are numpy views
  (``rec["motor_state"]["q"]`` is a (35,) float32 view).
- **CDR** (what DDS carries after its 4-byte encapsulation header): each primitive aligned to its
  own size from the start of the body, no padding at the end of a nested struct. The two differ by
  a few pad bytes (e.g. ``motor_state[0].mode`` follows the IMU's int16 directly on the wire). With
  no 8-byte primitives, XCDR1 and XCDR2 give the same body.

:class:`WireCodec` converts a CDR sample (header + body, either byte order) into the packed
record and back with one precomputed byte gather each way, which is about 100x faster than
cyclonedds-python's own (de)serialisation of these 35-slot messages (~0.3 ms each).
"""

from __future__ import annotations

import numpy as np

from kpid.backend.g1.idl import N_SLOTS

MOTOR_CMD_DTYPE = np.dtype(
    [("mode", "u1"), ("q", "<f4"), ("dq", "<f4"), ("tau", "<f4"), ("kp", "<f4"), ("kd", "<f4"), ("reserve", "<u4")],
    align=True,
)
LOWCMD_DTYPE = np.dtype(
    [("mode_pr", "u1"), ("mode_machine", "u1"), ("motor_cmd", MOTOR_CMD_DTYPE, (N_SLOTS,)), ("reserve", "<u4", (4,)), ("crc", "<u4")],
    align=True,
)
IMU_DTYPE = np.dtype(
    [("quaternion", "<f4", (4,)), ("gyroscope", "<f4", (3,)), ("accelerometer", "<f4", (3,)), ("rpy", "<f4", (3,)), ("temperature", "<i2")],
    align=True,
)
MOTOR_STATE_DTYPE = np.dtype(
    [
        ("mode", "u1"), ("q", "<f4"), ("dq", "<f4"), ("ddq", "<f4"), ("tau_est", "<f4"), ("temperature", "<i2", (2,)),
        ("vol", "<f4"), ("sensor", "<u4", (2,)), ("motorstate", "<u4"), ("reserve", "<u4", (4,)),
    ],
    align=True,
)
LOWSTATE_DTYPE = np.dtype(
    [
        ("version", "<u4", (2,)), ("mode_pr", "u1"), ("mode_machine", "u1"), ("tick", "<u4"), ("imu_state", IMU_DTYPE),
        ("motor_state", MOTOR_STATE_DTYPE, (N_SLOTS,)), ("wireless_remote", "u1", (40,)), ("reserve", "<u4", (4,)), ("crc", "<u4"),
    ],
    align=True,
)
LOWCMD_SIZE = LOWCMD_DTYPE.itemsize  # 1004
LOWSTATE_SIZE = LOWSTATE_DTYPE.itemsize  # 2092


def _leaves(dt: np.dtype, base: int = 0):
    """(packed offset, size) of every primitive of ``dt`` in field order (arrays expanded)."""
    if dt.subdtype is not None:
        sub, shape = dt.subdtype
        for k in range(int(np.prod(shape))):
            yield from _leaves(sub, base + k * sub.itemsize)
    elif dt.names is not None:
        for name in dt.names:
            sub, off = dt.fields[name][:2]
            yield from _leaves(sub, base + off)
    else:
        yield base, dt.itemsize


def cdr_maps(dt: np.dtype) -> tuple[np.ndarray, np.ndarray, int]:
    """For a packed dtype: ``(le, be, n_cdr)``; ``le[i]`` / ``be[i]`` is the CDR body byte that lands
    in packed byte ``i`` for a little- / big-endian body (``n_cdr``, a zero byte appended to the body,
    for pad bytes); ``n_cdr`` is the CDR body length."""
    le = np.full(dt.itemsize, -1, dtype=np.intp)
    be = np.full(dt.itemsize, -1, dtype=np.intp)
    pos = 0
    for off, size in _leaves(dt):
        pos = -(-pos // size) * size
        le[off : off + size] = np.arange(pos, pos + size)
        be[off : off + size] = np.arange(pos + size - 1, pos - 1, -1)
        pos += size
    n_cdr = pos
    le[le < 0] = n_cdr
    be[be < 0] = n_cdr
    return le, be, n_cdr


#: CDR encapsulation identifiers (first two header bytes): plain CDR / XCDR2, by byte order
_HEADERS_LE = (b"\x00\x01", b"\x00\x07", b"\x00\x03", b"\x00\x09", b"\x00\x0b")
_HEADERS_BE = (b"\x00\x00", b"\x00\x06", b"\x00\x02", b"\x00\x08", b"\x00\x0a")


class WireCodec:
    """CDR sample bytes ⇄ packed record of one message type (no per-call allocation beyond the bytes).

    ``header``: the 4-byte encapsulation header written by :meth:`to_cdr` (take it from
    cyclonedds' own serialisation of the type so that it matches what the writer announces).
    """

    def __init__(self, dt: np.dtype, header: bytes = b"\x00\x01\x00\x00"):
        self.dtype = dt
        self.size = dt.itemsize
        self._le, self._be, self.n_cdr = cdr_maps(dt)
        # packed -> CDR body (little-endian): the packed byte that each body byte comes from
        inv = np.full(self.n_cdr, self.size, dtype=np.intp)  # CDR pad bytes: the zero byte after the record
        real = self._le < self.n_cdr
        inv[self._le[real]] = np.flatnonzero(real)
        self._inv = inv
        self.header = bytes(header)
        pad = -self.n_cdr % 4
        self._tail = b"\x00" * pad
        self._ext = np.zeros(self.n_cdr + 1, dtype=np.uint8)  # body + one zero byte (pads)
        self._pext = np.zeros(self.size + 1, dtype=np.uint8)  # packed record + one zero byte

    def new_record(self) -> np.ndarray:
        """A zeroed packed record (0-d structured array)."""
        return np.zeros((), dtype=self.dtype)

    def from_cdr(self, data: bytes, out: np.ndarray) -> bool:
        """Fill the packed record ``out`` from CDR sample bytes (header + body). False (``out``
        untouched) if the sample is too short or its encapsulation is not plain CDR/XCDR2."""
        if len(data) < 4 + self.n_cdr:
            return False
        kind = bytes(data[:2])
        if kind in _HEADERS_LE:
            gather = self._le
        elif kind in _HEADERS_BE:
            gather = self._be
        else:
            return False
        ext = self._ext
        ext[: self.n_cdr] = np.frombuffer(data, dtype=np.uint8, count=self.n_cdr, offset=4)
        out.reshape(1).view(np.uint8)[:] = ext[gather]
        return True

    def to_cdr(self, rec: np.ndarray) -> bytes:
        """CDR sample bytes (little-endian body, ``self.header``, padded to 4 bytes) of a packed record."""
        pext = self._pext
        pext[: self.size] = rec.reshape(1).view(np.uint8)
        body = pext[self._inv]
        return self.header + body.tobytes() + self._tail
