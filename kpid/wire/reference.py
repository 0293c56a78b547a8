"""A streamed palm target for one hand (used by ``stream`` motions, e.g. teleoperation)."""

from __future__ import annotations

from typing import Annotated

import msgspec

from kpid.wire import limits as L
from kpid.wire.common import BODY_FRAME_HELP, BodyFrame, Hand, Message, Position, Quaternion

_LIN = Annotated[float, msgspec.Meta(ge=-L.LIN_VEL_MAX_M_S, le=L.LIN_VEL_MAX_M_S)]
_ANG = Annotated[float, msgspec.Meta(ge=-L.ANG_VEL_MAX_RAD_S, le=L.ANG_VEL_MAX_RAD_S)]


class Reference(Message, kw_only=True):
    """A palm target for one hand, streamed on `kpi/<robot>/reference/<hand>` while that hand runs a
    `stream` motion. kpid moves the hand's reference toward the newest target (by `seq`) at a bounded
    step and speed (`[motion] stream_max_step_m`, `stream_max_speed_m_s`), never past it, and holds the
    last one when targets stop arriving for longer than the motion's `staleness_s`. Dropped targets are
    counted in the status (`streams`)."""

    hand: Annotated[Hand, msgspec.Meta(description="Hand this target is for; must match the key it is sent on.", examples=["right"])]
    t_ns: Annotated[
        int,
        msgspec.Meta(
            ge=0,
            description=(
                "When the target was sampled [ns], on the daemon host's monotonic clock (a sender on another host "
                "sends 0), or 0 if unknown (kpid then uses arrival time). A target older than the motion's "
                "`staleness_s` on arrival, or dated later than now + `[motion] stream_future_s`, is dropped."
            ),
            examples=[0],
        ),
    ] = 0
    seq: Annotated[
        int,
        msgspec.Meta(
            ge=0,
            description=(
                "Sequence number, increasing by 1 per message of this hand; a target whose seq is not newer than the "
                "last accepted one's (within the running stream motion) is dropped."
            ),
            examples=[1234],
        ),
    ]
    pos_m: Annotated[Position, msgspec.Meta(description="Palm position (x, y, z) [m] in `frame`.", examples=[[0.30, -0.22, 0.12]])]
    quat_wxyz: Annotated[
        Quaternion,
        msgspec.Meta(
            description="Palm orientation as a unit quaternion (w, x, y, z), palm -> `frame`; |q| must be 1 within 1e-3.",
            examples=[[1.0, 0.0, 0.0, 0.0]],
        ),
    ]
    twist: Annotated[
        tuple[_LIN, _LIN, _LIN, _ANG, _ANG, _ANG] | None,
        msgspec.Meta(
            description=(
                "Optional palm velocity (vx, vy, vz [m/s], wx, wy, wz [rad/s]) in `frame`, used as the reference "
                "twist; null = not given."
            ),
            examples=[[0.0, 0.0, 0.05, 0.0, 0.0, 0.0], None],
        ),
    ] = None
    frame: Annotated[
        BodyFrame,
        msgspec.Meta(description="Frame of pos_m, quat_wxyz and twist: world, pelvis or torso (not a palm frame). " + BODY_FRAME_HELP, examples=["pelvis"]),
    ] = "pelvis"
