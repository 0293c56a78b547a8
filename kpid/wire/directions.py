"""Directions a contract spec acts along (tagged union on ``kind``).

A direction is either 1-D (a unit vector: ``tangent``, ``plane_normal``, ``axis``) or a 2-D
subspace (``tangent_normal``, ``plane_tangent``). Force bounds on a 1-D direction apply to the
signed robot-on-environment force component along it; on a 2-D subspace they apply to the norm
of the force's projection onto it. Rotational specs read ``axis``, ``plane_normal`` and
``plane_tangent`` as axes of rotation and the bounds as torques (the trajectory kinds are
translational only).
"""

from __future__ import annotations

from typing import Annotated, Union

import msgspec

from kpid.wire.common import FRAME_HELP, Frame, UnitVector, WireStruct

_FRAME_DOC = "Frame the vector is expressed in. " + FRAME_HELP

DirectionFrame = Annotated[Frame, msgspec.Meta(description=_FRAME_DOC, examples=["pelvis"])]


class _DirectionBase(WireStruct, tag_field="kind", kw_only=True):
    pass


class TangentDirection(_DirectionBase, tag="tangent", kw_only=True):
    """The trajectory tangent of the spec's hand: the unit direction in which its nominal path
    moves at the point of the path nearest the hand (1-D; at the hand, not at the reference
    leading it). Needs a moving motion (line, circle, waypoints, stream),
    not `hold`. Translational specs only."""


class TangentNormalDirection(_DirectionBase, tag="tangent_normal", kw_only=True):
    """The 2-D subspace normal to the trajectory tangent of the spec's hand (e.g. radial and
    axial on a crank). Force bounds apply to the norm of the force in this subspace, so a lower
    bound must be >= 0. Needs a moving motion, not `hold`. Translational specs only."""


class PlaneTangentDirection(_DirectionBase, tag="plane_tangent", kw_only=True):
    """The 2-D subspace of a plane (both directions in it), e.g. sliding along a board. The plane
    is given by its normal; its position does not matter. Force bounds apply to the norm of the
    force in the plane, so a lower bound must be >= 0."""

    normal: Annotated[
        UnitVector,
        msgspec.Meta(
            description="Unit normal of the plane (x, y, z) in `frame`; |normal| must be 1 within 1e-3.",
            examples=[[1.0, 0.0, 0.0]],
        ),
    ]
    frame: DirectionFrame = "pelvis"


class PlaneNormalDirection(_DirectionBase, tag="plane_normal", kw_only=True):
    """The normal of a plane (1-D), e.g. pushing into a board. Force bounds apply to the signed
    robot-on-environment force along `normal` as given: point it into the surface to bound how
    hard the hand pushes."""

    normal: Annotated[
        UnitVector,
        msgspec.Meta(
            description=(
                "Unit normal of the plane (x, y, z) in `frame`, pointing the way a positive force "
                "acts (into the surface for a pushing force); |normal| must be 1 within 1e-3."
            ),
            examples=[[1.0, 0.0, 0.0]],
        ),
    ]
    frame: DirectionFrame = "pelvis"


class AxisDirection(_DirectionBase, tag="axis", kw_only=True):
    """A fixed unit direction (1-D) in a declared frame, e.g. a box face normal. Force bounds apply
    to the signed robot-on-environment force (or torque, for rotational specs) along `axis`."""

    axis: Annotated[
        UnitVector,
        msgspec.Meta(
            description=(
                "Unit vector (x, y, z) in `frame`; a positive force is the hand pushing along it. "
                "|axis| must be 1 within 1e-3."
            ),
            examples=[[0.0, 1.0, 0.0]],
        ),
    ]
    frame: DirectionFrame = "pelvis"


Direction = Union[
    TangentDirection,
    TangentNormalDirection,
    PlaneTangentDirection,
    PlaneNormalDirection,
    AxisDirection,
]
"""Any direction; JSON objects select the variant with ``"kind"``."""

DIRECTION_KINDS: tuple[str, ...] = ("tangent", "tangent_normal", "plane_tangent", "plane_normal", "axis")
SUBSPACE_KINDS: frozenset[str] = frozenset({"tangent_normal", "plane_tangent"})
"""Directions that are 2-D subspaces (bounds on the norm)."""
TRAJECTORY_KINDS: frozenset[str] = frozenset({"tangent", "tangent_normal"})
"""Directions resolved from the hand's nominal motion."""
