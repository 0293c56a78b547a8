"""Base classes and shared field types of kpid's wire messages.

Every message is a :class:`msgspec.Struct` that rejects unknown fields and is built by
keyword. Top-level messages derive from :class:`Message` and carry ``version``.
Units are SI and appear in field names (``_m``, ``_s``, ``_m_s``, ``_rad_s``, ``_n``);
quaternions are ``wxyz`` and named so.
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from kpid.wire import limits as L
from kpid.wire.norms import UNIT_QUATERNION, UNIT_VECTOR

Hand = Literal["left", "right"]
"""A hand: ``"left"`` or ``"right"`` (the robot's own left and right)."""

HAND_NAMES: tuple[str, ...] = ("left", "right")

Frame = Literal["world", "pelvis", "torso", "left_palm", "right_palm"]
"""A named frame a position, vector or direction is expressed in."""

FRAME_NAMES: tuple[str, ...] = ("world", "pelvis", "torso", "left_palm", "right_palm")

BodyFrame = Literal["world", "pelvis", "torso"]
"""A frame that does not move with a hand (streamed targets are given in one)."""

BODY_FRAME_HELP = (
    "Frames: `pelvis` = the pelvis link (x forward, y to the robot's left, z up; origin at the "
    "pelvis); `torso` = the torso link (turns with the waist); `world` = kpid's kinematic world: "
    "origin at the pelvis, gravity-aligned (z up), x along the pelvis' heading (the horizontal "
    "projection of the pelvis x axis), so it stays level when the pelvis tilts."
)
FRAME_HELP = BODY_FRAME_HELP + (
    " `left_palm` / `right_palm` = the palm frames of the robot model, which move with the hands."
)

Version = Annotated[
    int,
    msgspec.Meta(
        ge=1,
        description=(
            f"Wire format version of this message. This kpid writes {L.WIRE_VERSION} and reads "
            f"versions up to {L.WIRE_VERSION}; messages evolve append-only (new fields get defaults)."
        ),
        examples=[L.WIRE_VERSION],
    ),
]

Identifier = Annotated[
    str,
    msgspec.Meta(min_length=1, max_length=L.ID_MAX_LEN, pattern=L.ID_PATTERN),
]

# Bounded number types used by incoming messages (bounds also reject inf and NaN).
Coord = Annotated[float, msgspec.Meta(ge=-L.POS_MAX_M, le=L.POS_MAX_M)]
UnitComponent = Annotated[float, msgspec.Meta(ge=-L.UNIT_COMPONENT_MAX, le=L.UNIT_COMPONENT_MAX)]

Position = tuple[Coord, Coord, Coord]
"""(x, y, z) [m]."""
UnitVector = Annotated[tuple[UnitComponent, UnitComponent, UnitComponent], msgspec.Meta(extra=UNIT_VECTOR)]
"""(x, y, z), unit length (checked to 1e-3, then normalised)."""
Quaternion = Annotated[tuple[UnitComponent, UnitComponent, UnitComponent, UnitComponent],
                       msgspec.Meta(extra=UNIT_QUATERNION)]
"""(w, x, y, z), unit length (checked to 1e-3, then normalised)."""

# Unbounded types used by messages kpid writes.
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Vec6 = tuple[float, float, float, float, float, float]


class WireStruct(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Base of every wire struct: unknown fields are rejected (inherited). msgspec does not inherit
    ``kw_only``, so every subclass states ``kw_only=True`` itself."""


class Message(WireStruct, kw_only=True):
    """Base of every top-level message: carries ``version``."""

    version: Version = L.WIRE_VERSION
