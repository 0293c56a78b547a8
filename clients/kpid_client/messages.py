"""The messages kpid sends and receives, as TypedDicts (the client hands out and builds plain dicts).

Each TypedDict mirrors one object of kpid's JSON Schemas (schemas/*.schema.json; the kpid test
tests/test_client_types.py compares them field by field). A field the schema requires is a
required key; a field with a default is an optional key (a daemon of an older wire version may
leave it out: messages evolve append-only, new fields get defaults). Python 3.9 has no
NotRequired, so the required keys sit in a private base class and the rest in a total=False
subclass. 3- and 6-vectors and quaternions are lists of numbers (fixed length on the wire).
"""

from __future__ import annotations

from typing import Any, Literal, Optional, TypedDict, Union

Mode = Literal["idle", "hold", "active", "fault"]
"""Daemon mode: ``idle`` (arms not commanded, or damped), ``hold``, ``active`` (a contract runs),
``fault`` (stopped until ``reset``)."""

Hand = Literal["left", "right"]
Space = Literal["translational", "rotational"]
BodyFrame = Literal["world", "pelvis", "torso"]
EventKind = Literal[
    "accepted", "applied", "completed", "stalled", "band_unattainable", "fault", "mode_changed", "rejected", "warning"
]


class MotorTemperature(TypedDict):
    """One motor's winding temperature [°C] as the robot reports it: name, G1 motor index (0..28)."""

    motor: str
    index: int
    temperature_c: float


class _HandStateRequired(TypedDict):
    nominal_pos_m: list[float]
    nominal_quat_wxyz: list[float]
    reference_pos_m: list[float]
    reference_quat_wxyz: list[float]
    palm_pos_m: list[float]
    palm_quat_wxyz: list[float]
    palm_twist: list[float]
    wrench_est_world: list[float]
    stiffness: list[float]
    stiffness_diag: list[float]
    damping: list[float]
    damping_diag: list[float]


class HandState(_HandStateRequired, total=False):
    """One palm, world frame: nominal, reference and measured poses [m, wxyz], palm twist
    [m/s, rad/s], estimated wrench [N, N·m], 6x6 stiffness and damping row-major (36 numbers)
    and their diagonals; optional: ``active`` (the contract moves this hand), ``rho``, the
    feedforward wrench, the arm's 7 motor temperatures [°C] (G1 order; empty when unknown) and
    its hottest motor (None when unknown)."""

    active: bool
    rho: float
    feedforward_world: list[float]
    motor_temperatures_c: list[float]
    hottest_motor: Optional[MotorTemperature]
    wrench_confidence: float
    limit_joints: list[str]


class HandStates(TypedDict):
    """Both palms of an InteractionState."""

    left: HandState
    right: HandState


class _SpecStateRequired(TypedDict):
    index: int
    hand: Hand
    force_measured: float
    force_predicted: float
    band_held: bool


class SpecState(_SpecStateRequired, total=False):
    """How one spec is doing: force along its world direction against [f_min, f_max] (null =
    unbounded); ``direction_world`` is null while undefined."""

    name: Optional[str]
    space: Space
    direction_world: Optional[list[float]]
    f_min: Optional[float]
    f_max: Optional[float]
    unattainable: bool
    reason: Optional[str]


class AdaptationState(TypedDict, total=False):
    """Outcome of the last adaptation step."""

    status: Literal["idle", "ok", "clipped", "failed"]
    method: Literal["none", "closed_form", "qp"]
    solver: Optional[str]
    solve_time_s: float


class _InteractionStateRequired(TypedDict):
    t_ns: int
    mode: Mode
    hands: HandStates


class InteractionState(_InteractionStateRequired, total=False):
    """Published at 100 Hz on ``kpi/<robot>/state``; ``hands`` has ``left`` and ``right``."""

    version: int
    seq: int
    contract_id: Optional[str]
    phase_s: float
    progress: float
    specs: list[SpecState]
    adaptation: AdaptationState


class StepCost(TypedDict, total=False):
    """Wall time of one loop's step [µs], over a recent window."""

    mean_us: float
    p50_us: float
    p99_us: float
    max_us: float


class Slack(TypedDict, total=False):
    """Time left to the deadline when a tick ended [µs], over a recent window (negative: late)."""

    min_us: float
    p1_us: float
    p50_us: float


class _LoopStatusRequired(TypedDict):
    target_rate_hz: float


class LoopStatus(_LoopStatusRequired, total=False):
    """Timing of one loop: configured and measured rate [Hz], ticks, deadline misses and stalls
    (releases skipped) since start, step cost, 99th percentile wake-up lateness [µs], slack."""

    rate_hz: float
    ticks: int
    deadline_misses: int
    step_cost: StepCost
    stalls: int
    lateness_p99_us: float
    slack: Slack


class StreamCounts(TypedDict, total=False):
    """Streamed targets of one hand since the daemon started: accepted, dropped (``out_of_order``,
    ``stale``, ``future``) and ``limited`` (accepted, but the reference moved only
    ``[motion] stream_max_step_m`` toward it)."""

    accepted: int
    out_of_order: int
    stale: int
    future: int
    limited: int


class _StatusRequired(TypedDict):
    robot: str
    mode: Mode
    backend: str
    model_path: str


class Status(_StatusRequired, total=False):
    """Answer of ``kpi/<robot>/status``; ``loops`` by loop name, ``backend_info`` = what the
    backend says of itself (strings, numbers, booleans or null, by name); ``hottest_motors`` the
    three hottest of all 29 motors, ``hottest_arm_motor`` the hottest arm motor (None when
    unknown), ``motor_temp_warn_c`` the temperature of the ``warning`` event [°C]; ``streams`` the
    streamed-target counts per hand, ``references_invalid`` the reference messages refused."""

    version: int
    contract_id: Optional[str]
    loops: dict[str, LoopStatus]
    log_file: Optional[str]
    versions: dict[str, str]
    uptime_s: float
    backend_info: dict[str, Union[str, int, float, bool, None]]
    hottest_motors: list[MotorTemperature]
    hottest_arm_motor: Optional[MotorTemperature]
    streams: dict[str, StreamCounts]
    references_invalid: int
    motor_temp_warn_c: Optional[float]


class FieldErrorDict(TypedDict):
    """One entry of ``Event["errors"]``: the JSON form of :class:`FieldError`."""

    path: str
    reason: str


class _EventRequired(TypedDict):
    kind: EventKind
    t_ns: int


class Event(_EventRequired, total=False):
    """Published on ``kpi/<robot>/events``: ``kind`` is accepted, applied, completed, stalled,
    band_unattainable, fault, mode_changed, rejected (then ``errors`` lists why) or warning
    (``detail["cause"]`` ``motor_temperature``: an arm motor reached the warning level)."""

    version: int
    contract_id: Optional[str]
    reason: str
    detail: dict[str, Any]
    errors: list[FieldErrorDict]


class _ReferenceRequired(TypedDict):
    hand: Hand
    seq: int
    pos_m: list[float]
    quat_wxyz: list[float]


class Reference(_ReferenceRequired, total=False):
    """A streamed palm target, as :meth:`KpidClient.send_reference` puts it on
    ``kpi/<robot>/reference/<hand>``."""

    version: int
    t_ns: int
    twist: Optional[list[float]]
    frame: BodyFrame


class ModeCommand(TypedDict, total=False):
    """Payload of a mode command query, as :meth:`KpidClient.mode` sends it."""

    version: int
    reason: Optional[str]
