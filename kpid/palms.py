"""Palm frames as a configuration names them (:class:`PalmFrame`): a module of its own, without
Pinocchio, so that reading a configuration (:mod:`kpid.config`) stays light.
:mod:`kpid.robot_model` re-exports it and resolves the frames on a loaded model."""

from __future__ import annotations

import msgspec

__all__ = ["PalmFrame"]


class PalmFrame(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Where a palm is: a frame of the model named ``name``, or one added at ``pos`` in ``parent``.

    If the loaded model has a frame (MJCF site or body, URDF link or frame) called ``name`` it is used
    as is. Otherwise, if ``parent`` (a body/link name) is given, an operational frame ``name`` is added
    at ``pos`` [m] in the parent's frame with the parent's orientation. Otherwise loading fails.
    """

    name: str
    parent: str = ""
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
