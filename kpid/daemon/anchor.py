"""The compile anchor: what the gateway compiles a contract against, as the impedance process
publishes it in the ``kstate`` record at the adaptation rate (issue 15 §1).

A contract's motion cores depend on the robot's state only through the pose each hand starts
from (:meth:`kpid.runtime.kernel.ArmKernel.start_poses`: the current conditioned reference) and
the frames a contract may name (:meth:`~kpid.runtime.kernel.ArmKernel.frames`: ``world``,
``pelvis`` and, with a torso, ``torso``). :func:`write_anchor` puts them into the record beside
the rest of the kernel state (full rotation matrices, not quaternions, so a holding reference is
reproduced exactly); :func:`read_anchor` gives them back as
:func:`~kpid.kernel.plan.compile_contract` takes them.
"""

from __future__ import annotations

import numpy as np

from kpid.kernel.types import HANDS


def write_anchor(kernel, rec) -> None:
    """The kernel's start poses and frames (from its last control tick) into a ``kstate`` record."""
    frames = kernel.frames()
    rec["pelvis_rot"][:] = frames["pelvis"][0].reshape(-1)
    torso = frames.get("torso")
    rec["has_torso"][0] = int(torso is not None)
    if torso is not None:
        rec["torso_rot"][:] = torso[0].reshape(-1)
        rec["torso_pos"][:] = torso[1]
    for h, (pos, rot) in kernel.start_poses().items():
        rec[f"{h}.start_pos"][:] = pos
        rec[f"{h}.start_rot"][:] = rot.reshape(-1)


def read_anchor(rec) -> tuple[dict, dict] | None:
    """(palms, frames) from a ``kstate`` record, or None before the impedance process published one."""
    if not rec.get_int("t_ns"):
        return None
    frames = {"world": (np.eye(3), np.zeros(3)), "pelvis": (np.array(rec["pelvis_rot"]).reshape(3, 3), np.zeros(3))}
    if rec.get_int("has_torso"):
        frames["torso"] = (np.array(rec["torso_rot"]).reshape(3, 3), np.array(rec["torso_pos"]))
    palms = {h: (np.array(rec[f"{h}.start_pos"]), np.array(rec[f"{h}.start_rot"]).reshape(3, 3)) for h in HANDS}
    return palms, frames
