"""kpid's wire messages: what crosses Zenoh, as msgspec Structs encoded as JSON.

Receivers call :func:`decode_contract` / :func:`decode_reference` (types, bounds and rules, every
problem reported with its field path); senders build Structs and call :func:`encode`.
``schemas/`` holds the generated JSON Schemas (``generate_schemas``) and example messages.
"""

from kpid.wire.codec import MESSAGE_TYPES, decode, encode, field_errors
from kpid.wire.common import FRAME_NAMES, HAND_NAMES, BodyFrame, Frame, Hand, Message, WireStruct
from kpid.wire.contract import CHANNELS, REQUIREMENTS, SPACES, Channel, Contract, Requirement, Space, Spec
from kpid.wire.directions import (
    DIRECTION_KINDS,
    AxisDirection,
    Direction,
    PlaneNormalDirection,
    PlaneTangentDirection,
    TangentDirection,
    TangentNormalDirection,
)
from kpid.wire.events import EVENT_KINDS, Event, EventKind
from kpid.wire.keys import Keys, check_robot_name
from kpid.wire.limits import WIRE_VERSION
from kpid.wire.mode import MODE_COMMANDS, MODES, Mode, ModeCommand, ModeReply
from kpid.wire.motions import (
    MOTION_STRUCTS,
    MOTION_TYPES,
    CircleMotion,
    HandMotions,
    HoldMotion,
    LineMotion,
    Motion,
    StreamMotion,
    Waypoint,
    WaypointsMotion,
)
from kpid.wire.reference import Reference
from kpid.wire.reply import FieldError, SubmitReply
from kpid.wire.schema import generate_schemas
from kpid.wire.state import AdaptationState, HandState, HandStates, InteractionState, MotorTemperature, SpecState
from kpid.wire.status import LoopStatus, Slack, Status, StepCost, StreamCounts
from kpid.wire.validate import (
    accept_contract,
    check_contract,
    decode_contract,
    decode_reference,
    validate_contract,
    validate_reference,
)

__all__ = [
    "AdaptationState",
    "AxisDirection",
    "BodyFrame",
    "CHANNELS",
    "Channel",
    "CircleMotion",
    "Contract",
    "DIRECTION_KINDS",
    "Direction",
    "EVENT_KINDS",
    "Event",
    "EventKind",
    "FRAME_NAMES",
    "FieldError",
    "Frame",
    "HAND_NAMES",
    "Hand",
    "HandMotions",
    "HandState",
    "HandStates",
    "HoldMotion",
    "InteractionState",
    "Keys",
    "LineMotion",
    "LoopStatus",
    "MESSAGE_TYPES",
    "MODES",
    "MODE_COMMANDS",
    "MOTION_STRUCTS",
    "MOTION_TYPES",
    "Message",
    "Mode",
    "ModeCommand",
    "ModeReply",
    "Motion",
    "MotorTemperature",
    "PlaneNormalDirection",
    "PlaneTangentDirection",
    "REQUIREMENTS",
    "Reference",
    "Requirement",
    "SPACES",
    "Space",
    "Spec",
    "SpecState",
    "Status",
    "StepCost",
    "Slack",
    "StreamCounts",
    "StreamMotion",
    "SubmitReply",
    "TangentDirection",
    "TangentNormalDirection",
    "WIRE_VERSION",
    "Waypoint",
    "WaypointsMotion",
    "WireStruct",
    "accept_contract",
    "check_contract",
    "check_robot_name",
    "decode",
    "decode_contract",
    "decode_reference",
    "encode",
    "field_errors",
    "generate_schemas",
    "validate_contract",
    "validate_reference",
]
