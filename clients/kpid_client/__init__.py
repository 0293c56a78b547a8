"""kpid_client: talk to a running kpid daemon over Zenoh from any Python program.

Depends only on ``eclipse-zenoh`` (messages are JSON, handled with the standard ``json``
module), so it can be used without installing kpid itself::

    from kpid_client import KpidClient

    with KpidClient(robot="g1", connect="tcp/127.0.0.1:7447") as k:
        reply = k.submit(contract)            # a dict, a JSON str or bytes
        if not reply.accepted:
            for e in reply.errors:
                print(e.path, e.reason)
        st = k.state(timeout=1.0)             # the next InteractionState (a dict)
        k.mode("hold")                        # -> ModeReply(ok, mode, reason)

Every key lives under ``kpi/<robot>`` (see :class:`Keys`). Units are SI, quaternions are
``(w, x, y, z)``, wrenches are robot-on-environment, positions of streamed references are in
the reference's ``frame`` (default ``pelvis``). The message fields are described by the JSON
Schemas shipped with kpid (``schemas/*.schema.json``); the TypedDicts in
:mod:`kpid_client.messages` mirror them.

Every public name is importable from ``kpid_client``; the modules, one concept each:
``client`` (:class:`KpidClient`), ``messages`` (the TypedDicts), ``replies`` (:class:`SubmitReply`,
:class:`ModeReply`, :class:`FieldError`), ``errors``, ``keys``, ``session`` (opening the Zenoh
session), ``subscriptions``, ``reference`` (checking streamed targets), ``codec`` (JSON payloads)
and ``teleop`` (keyboard teleoperation).
"""

from __future__ import annotations

from kpid_client.client import KpidClient
from kpid_client.codec import WIRE_VERSION
from kpid_client.errors import BadReply, ConfigFileError, ConnectError, KpidClientError, NoReply
from kpid_client.keys import Keys
from kpid_client.messages import (
    AdaptationState,
    BodyFrame,
    Event,
    EventKind,
    FieldErrorDict,
    Hand,
    HandState,
    HandStates,
    InteractionState,
    LoopStatus,
    Mode,
    ModeCommand,
    MotorTemperature,
    Reference,
    Slack,
    Space,
    SpecState,
    Status,
    StepCost,
)
from kpid_client.replies import FieldError, ModeReply, SubmitReply
from kpid_client.session import DEFAULT_CONNECT
from kpid_client.subscriptions import Subscription

# top-level names of the single-module client outside __all__, still importable from here
from kpid_client.codec import Payload  # noqa: F401, E402
from kpid_client.keys import HANDS, MODE_COMMANDS  # noqa: F401, E402
from kpid_client.reference import FRAMES  # noqa: F401, E402

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_CONNECT",
    "WIRE_VERSION",
    "AdaptationState",
    "BadReply",
    "BodyFrame",
    "ConfigFileError",
    "ConnectError",
    "Event",
    "EventKind",
    "FieldError",
    "FieldErrorDict",
    "Hand",
    "HandState",
    "HandStates",
    "InteractionState",
    "Keys",
    "KpidClient",
    "KpidClientError",
    "LoopStatus",
    "Mode",
    "ModeCommand",
    "ModeReply",
    "MotorTemperature",
    "NoReply",
    "Reference",
    "Slack",
    "Space",
    "SpecState",
    "Status",
    "StepCost",
    "SubmitReply",
    "Subscription",
]
