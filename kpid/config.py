"""kpid's configuration: TOML files decoded into frozen ``msgspec.Struct``s.

A configuration is one TOML file (``configs/sim.toml`` is the default). Every table
maps to a :class:`kpid.params.Params` Struct (unknown keys refused, each value checked
against its field's ``msgspec.Meta`` constraints, rules between fields in ``__post_init__``);
the kernel's own parameter Structs (impedance, estimator, adaptation, motion, sim) are
embedded as they are, so the file and the code cannot drift apart. A bad file stops
start-up with the file, the key, the reason and the offending value, raised as a
:class:`kpid.errors.ConfigError` subclass:

- :class:`UnknownKeyError` — a key kpid does not know,
- :class:`WrongTypeError` — a value of the wrong type,
- :class:`OutOfRangeError` — a value outside its range,
- :class:`InvertedBoundsError` — a ``[lower, upper]`` pair with lower > upper,
- :class:`UnknownSolverError` — a QP solver qpsolvers does not offer here,
- :class:`MissingFileError` — a model or Zenoh config file that does not exist.

Relative paths in a file are relative to that file's folder.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from kpid.errors import (
    ConfigError,
    InvertedBoundsError,
    MissingFileError,
    OutOfRangeError,
    UnknownKeyError,
    UnknownSolverError,
    WrongTypeError,
)
from kpid.backend.params import SimParams
from kpid.kernel.adaptation.params import AdaptationParams
from kpid.kernel.estimator_params import EstimatorParams
from kpid.kernel.impedance_params import ImpedanceParams
from kpid.kernel.motion_params import MotionParams
from kpid.kernel.safety_params import SafetyParams
from kpid.params import Params
from kpid.resources import default_config_path, models_dir
from kpid.palms import PalmFrame

__all__ = [
    "Config",
    "ModelConfig",
    "RatesConfig",
    "CpuConfig",
    "SafetyConfig",
    "ZenohConfig",
    "LoggingConfig",
    "G1Config",
    "load_config",
]

_ROBOT_NAME = r"^[a-z0-9_-]{1,32}$"


class _Section(Params):
    """A table of the file (checked as :mod:`kpid.params` describes)."""


def _default_palms() -> dict[str, PalmFrame]:
    return {
        "left": PalmFrame(name="left_palm", parent="left_wrist_yaw_link", pos=(0.08, 0.0, 0.0)),
        "right": PalmFrame(name="right_palm", parent="right_wrist_yaw_link", pos=(0.08, 0.0, 0.0)),
    }


class ModelConfig(_Section):
    """The robot model the kernel computes with (and the simulator simulates)."""

    path: str = ""  # empty: kpid's own G1 MJCF; else an MJCF (.xml) or URDF (.urdf)
    palms: dict[Literal["left", "right"], PalmFrame] = msgspec.field(default_factory=_default_palms)
    #: The G1 variants (``LowState_.mode_machine``) this model describes; the G1 backend and the
    #: mode machine refuse to engage on another. kpid's own model is ``g1_29dof_rev_1_0``: 5 in
    #: Unitree's table (github.com/unitreerobotics/unitree_ros, robots/g1_description/README.md:
    #: 4 = 23-DoF rev 1.0, 5 = 29-DoF rev 1.0, 6 = 29-DoF waist locked, 9 = dual arm, 10-16 the
    #: newer hip gears / wrist motors, 1-3 deprecated). Set it for a ``path`` of another variant.
    mode_machines: Annotated[tuple[Annotated[int, msgspec.Meta(ge=0, le=255)], ...], msgspec.Meta(min_length=1, max_length=32)] = (5,)

    def __post_init__(self):
        super().__post_init__()
        missing = {"left", "right"} - set(self.palms)
        if missing:
            raise ValueError(f"palms: a palm frame is needed for each hand, missing {sorted(missing)}")


class RatesConfig(_Section):
    """Loop rates [Hz]. The paper's are 500 / 200 / 100 Hz.

    Every loop's period comes from these (the lockstep's event grid, the daemon's loop timers, the
    real G1 backend's command rate = ``impedance_hz``; the simulated robot's link is
    ``sim.link_hz``). The control side publishes the kernel state and the motion snapshot for the
    adaptation once every ``impedance_hz / adaptation_hz`` ticks, so that ratio must be a whole
    number. The published interaction state (``kpi/<robot>/state``) stays at 100 Hz.
    """

    impedance_hz: Annotated[float, msgspec.Meta(ge=50, le=2000)] = 500.0
    estimator_hz: Annotated[float, msgspec.Meta(ge=10, le=2000)] = 200.0
    adaptation_hz: Annotated[float, msgspec.Meta(ge=1, le=1000)] = 100.0

    def __post_init__(self):
        super().__post_init__()
        if self.adaptation_hz > self.estimator_hz:
            raise ValueError(f"adaptation_hz: must not exceed estimator_hz ({self.estimator_hz}), got {self.adaptation_hz}")
        if self.estimator_hz > self.impedance_hz:
            raise ValueError(f"estimator_hz: must not exceed impedance_hz ({self.impedance_hz}), got {self.estimator_hz}")
        ratio = self.impedance_hz / self.adaptation_hz
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"adaptation_hz: impedance_hz / adaptation_hz must be a whole number (the control side "
                             f"publishes every N-th tick to the adaptation), got {self.impedance_hz:g} / "
                             f"{self.adaptation_hz:g} = {ratio:.4g}")

    @property
    def ticks_per_adaptation(self) -> int:
        """Control ticks per adaptation period (the control side's 100 Hz publication at the defaults)."""
        return int(round(self.impedance_hz / self.adaptation_hz))


CpuSet = Annotated[list[Annotated[int, msgspec.Meta(ge=0, le=1023)]], msgspec.Meta(max_length=64)]


class CpuConfig(_Section):
    """CPU pinning (os.sched_setaffinity) per process, SCHED_FIFO priorities and mlockall.

    An empty list leaves a process unpinned. Where the OS refuses SCHED_FIFO or
    mlockall, kpid warns once and continues.
    """

    backend: CpuSet = msgspec.field(default_factory=lambda: [1])
    impedance: CpuSet = msgspec.field(default_factory=lambda: [1])
    estimator: CpuSet = msgspec.field(default_factory=lambda: [0])
    adaptation: CpuSet = msgspec.field(default_factory=lambda: [0])
    gateway: CpuSet = msgspec.field(default_factory=list)
    logger: CpuSet = msgspec.field(default_factory=list)
    realtime: bool = True
    fifo_priority: Annotated[int, msgspec.Meta(ge=1, le=99)] = 80
    mlockall: bool = True


#: ``[safety]``: the limits of the mode-and-safety machine (defined beside it, in kpid.kernel.safety).
SafetyConfig = SafetyParams


class ZenohConfig(_Section):
    """Zenoh session config (JSON5). The shipped one listens on loopback only."""

    config_file: str = "zenoh.json5"


class LoggingConfig(_Section):
    """MCAP logging: one file per run in ``dir``, rotated by size."""

    dir: str = "~/.local/share/kpid/logs"
    enabled: bool = True
    rotate_mb: Annotated[float, msgspec.Meta(gt=0, le=100000)] = 512.0
    chunk_kb: Annotated[int, msgspec.Meta(ge=16, le=65536)] = 1024
    compression: Literal["zstd", "lz4", "none"] = "zstd"
    #: the 500 Hz channels (/lowstate, /lowcmd, /reference/<hand>): CDR with a ROS 2 .msg schema
    #: (float32, kpid.log.binary_channels) or JSON as before
    high_rate: Literal["cdr", "json"] = "cdr"


class G1Config(_Section):
    """The real G1 over Cyclone DDS (``backend = "g1"``; see kpid.backend.g1).

    ``topic``: ``"arm_sdk"`` (kpid writes the 14 arm motors, blended with the robot's own balance
    controller, which keeps the legs: the supported mode) or ``"lowcmd"`` (kpid writes all 29
    motors; needs ``legs = "hold_measured"``: legs and waist held at their measured pose by PD —
    ON A GANTRY ONLY, the robot cannot balance). ``dry_run``: read only, never write a command.
    ``ramp_s``: the arm_sdk blend weight ramp (0→1 at start, 1→0 at stop) and the ramp from
    holding the measured pose to kpid's command. ``hold_*``: gains of that hold (arms);
    ``legs_*``: of the legs/waist hold in lowcmd mode. ``legs = "tracker"`` (lowcmd only): a
    whole-body tracker publishes its LowCmd_ on ``tracker_topic`` instead of ``rt/lowcmd``, and kpid,
    the single writer of ``rt/lowcmd``, merges its legs and waist (motors 0–14) with the kernel's
    arms; no command goes out before the tracker's first message, and a tracker silent for
    ``tracker_stale_s`` is a latched damping stop of all 29 motors. Damping stop gain:
    ``safety.damping_kd_nms_rad``; lost-state time: ``safety.stale_state_s``.
    """

    domain_id: Annotated[int, msgspec.Meta(ge=0, le=232)] = 0
    interface: Annotated[str, msgspec.Meta(pattern=r"^[A-Za-z0-9_.:@-]{0,64}$")] = ""
    topic: Literal["arm_sdk", "lowcmd"] = "arm_sdk"
    dry_run: bool = True
    check_state_crc: bool = True
    ramp_s: Annotated[float, msgspec.Meta(ge=0.1, le=10.0)] = 2.0
    hold_kp_nm_rad: Annotated[float, msgspec.Meta(ge=0, le=500.0)] = 60.0
    hold_kd_nms_rad: Annotated[float, msgspec.Meta(ge=0, le=20.0)] = 1.5
    legs: Literal["none", "hold_measured", "tracker"] = "none"
    legs_kp_nm_rad: Annotated[float, msgspec.Meta(ge=0, le=500.0)] = 100.0
    legs_kd_nms_rad: Annotated[float, msgspec.Meta(ge=0, le=20.0)] = 2.0
    tracker_topic: Annotated[str, msgspec.Meta(pattern=r"^[A-Za-z0-9_/]{1,128}$")] = "rt/kpid/tracker_lowcmd"
    tracker_stale_s: Annotated[float, msgspec.Meta(ge=0.005, le=1.0)] = 0.1
    #: arm_sdk: the waist (motors 12-14) is blended by the arm_sdk weight like the arms (Unitree's
    #: g1_arm7_sdk_dds_example commands it; see kpid.backend.g1.backend), so kpid holds it at the pose
    #: measured at engage with these gains; xr_teleoperate's arm_sdk mode holds it at 300 / 3.
    waist_kp_nm_rad: Annotated[float, msgspec.Meta(ge=0, le=500.0)] = 300.0
    waist_kd_nms_rad: Annotated[float, msgspec.Meta(ge=0, le=20.0)] = 3.0
    #: MotionSwitcher (kpid.backend.g1.motion_switcher): "check" asks which built-in mode runs, at
    #: start and every motion_check_s (arm_sdk needs one running, lowcmd none: a live start is refused
    #: otherwise, and a change while running is a latched fault); "release" (lowcmd only) releases the
    #: running mode at start, as Unitree's low-level examples do; "off" asks nothing (simulators
    #: without the service, e.g. unitree_mujoco; the status then says "unchecked").
    motion_switcher: Literal["check", "release", "off"] = "check"
    motion_switcher_timeout_s: Annotated[float, msgspec.Meta(ge=0.1, le=30.0)] = 3.0
    motion_check_s: Annotated[float, msgspec.Meta(ge=0.1, le=60.0)] = 1.0
    #: the MotorState_.motorstate bits that count as a motor fault (any bit by default); codes outside
    #: the mask are reported (kpid status, events) but do not stop anything
    motor_fault_mask: Annotated[int, msgspec.Meta(ge=0, le=0xFFFFFFFF)] = 0xFFFFFFFF
    #: arm_sdk, what a fault does to the arms: "damp" (kp 0, kd [safety] damping_kd_nms_rad, weight
    #: kept: kpid's own stop) or "release" (the weight ramps to 0 over ramp_s holding the pose measured
    #: at the fault: the robot's controller takes the arms back, as Unitree's examples exit)
    on_fault: Literal["damp", "release"] = "damp"

    def __post_init__(self):
        super().__post_init__()
        if self.motion_switcher == "release" and self.topic != "lowcmd":
            raise ValueError("motion_switcher: 'release' stops the robot's built-in controller, which rt/arm_sdk "
                             f"needs; it is for topic = 'lowcmd' only (topic is {self.topic!r}), got 'release'")
        if self.on_fault == "release" and self.topic != "arm_sdk":
            raise ValueError("on_fault: 'release' hands the arms back through the arm_sdk weight; with topic = "
                             f"{self.topic!r} there is no built-in controller to hand them to, got 'release'")


class Config(_Section):
    """A whole kpid configuration."""

    robot: Annotated[str, msgspec.Meta(pattern=_ROBOT_NAME)] = "g1"
    backend: Literal["mujoco", "g1"] = "mujoco"
    model: ModelConfig = msgspec.field(default_factory=ModelConfig)
    rates: RatesConfig = msgspec.field(default_factory=RatesConfig)
    cpu: CpuConfig = msgspec.field(default_factory=CpuConfig)
    impedance: ImpedanceParams = msgspec.field(default_factory=ImpedanceParams)
    estimator: EstimatorParams = msgspec.field(default_factory=EstimatorParams)
    adaptation: AdaptationParams = msgspec.field(default_factory=AdaptationParams)
    motion: MotionParams = msgspec.field(default_factory=MotionParams)
    sim: SimParams = msgspec.field(default_factory=SimParams)
    safety: SafetyConfig = msgspec.field(default_factory=SafetyConfig)
    zenoh: ZenohConfig = msgspec.field(default_factory=ZenohConfig)
    logging: LoggingConfig = msgspec.field(default_factory=LoggingConfig)
    g1: G1Config = msgspec.field(default_factory=G1Config)

    # Set by load_config: where the file was, so relative paths resolve.
    source: str = ""

    def __post_init__(self):
        super().__post_init__()
        if self.motion.stream_max_speed_m_s >= self.safety.max_palm_speed_m_s:
            raise ValueError("motion.stream_max_speed_m_s: must stay under [safety] max_palm_speed_m_s "
                             f"({self.safety.max_palm_speed_m_s} m/s) so that a stream cannot drive the palm "
                             f"into a speed fault, got {self.motion.stream_max_speed_m_s}")

    @property
    def base_dir(self) -> Path:
        return Path(self.source).parent if self.source else Path.cwd()

    def model_path(self) -> Path:
        """Absolute path of the robot model (kpid's own G1 when ``model.path`` is empty)."""
        if not self.model.path:
            return models_dir() / "g1.xml"
        return _resolve(self.base_dir, self.model.path)

    def zenoh_config_path(self) -> Path:
        return _resolve(self.base_dir, self.zenoh.config_file)

    def log_dir(self) -> Path:
        return _resolve(self.base_dir, self.logging.dir)


def _resolve(base: Path, p: str) -> Path:
    path = Path(p).expanduser()
    return path if path.is_absolute() else (base / path).resolve()


_AT = re.compile(r"^(?P<msg>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.S)


def _key(path: str, field: str = "") -> str:
    key = path.lstrip(".")
    key = re.sub(r"\[\"?([^\]\"]+)\"?\]", r".\1", key).lstrip(".")
    if field:
        key = f"{key}.{field}" if key else field
    return key


_STEP = re.compile(r"\.([^.\[]+)|\[(\d+)\]")
_ABSENT = object()


def _value_at(data: Any, path: str, field: str = "") -> Any:
    """The value msgspec's error ``path`` (``.impedance.kp_trans_bounds_n_m[0]``) and ``field``
    point at in the file's data; ``_ABSENT`` where the file does not give it (a default) or the
    path cannot be followed (msgspec writes a dict key as ``[...]``)."""
    if "[...]" in path:
        return _ABSENT
    steps: list[str | int] = [m.group(1) if m.group(2) is None else int(m.group(2)) for m in _STEP.finditer(path)]
    if field:
        steps.append(field)
    v = data
    for step in steps:
        try:
            v = v[step]
        except (KeyError, IndexError, TypeError):
            return _ABSENT
    return v


def _with_value(reason: str, value: Any) -> str:
    """msgspec's reason with the offending value in place of its own ", got `str`"."""
    if value is _ABSENT:
        return reason
    return f"{re.sub(r', got .*$', '', reason, flags=re.S)}, got {value!r}"


def _config_error(file: str, err: msgspec.ValidationError, data: Any = None) -> ConfigError:
    m = _AT.match(str(err))
    msg, path = (m.group("msg"), m.group("path") or "") if m else (str(err), "")
    unknown = re.match(r"Object contains unknown field `([^`]+)`", msg)
    if unknown:
        return UnknownKeyError(file, _key(path, unknown.group(1)), "unknown key", unknown.group(1))
    value = _value_at(data, path)
    given = None if value is _ABSENT else value
    if re.match(r"Expected `[^`]+`, got `[^`]+`", msg) or msg.startswith("Expected `array` of length"):
        return WrongTypeError(file, _key(path), _with_value(msg.replace("Expected", "expected", 1), value), given)
    if msg.startswith("Expected"):  # a Meta constraint: "Expected `float` >= 30"
        return OutOfRangeError(file, _key(path), _with_value(msg.replace("Expected", "out of range: expected", 1), value), given)
    if msg.startswith("Invalid enum value"):
        return WrongTypeError(file, _key(path), msg.lower(), given)
    # __post_init__ raised ValueError("field: reason, got value")
    field, _, reason = msg.partition(": ")
    if not reason or " " in field:
        field, reason = "", msg
    key = _key(path, field)
    value = _value_at(data, path, field) if field else _ABSENT
    given = None if value is _ABSENT else value
    low = reason.lower()
    if "solver" in low or "solver" in field:
        return UnknownSolverError(file, key, reason, given)
    if "inverted" in low or "lower" in low and "upper" in low:
        return InvertedBoundsError(file, key, reason, given)
    return OutOfRangeError(file, key, reason, given)


def load_config(path: str | Path | None = None, *, overrides: dict[str, Any] | None = None) -> Config:
    """Load and check a configuration file (``None``: the default, ``configs/sim.toml``).

    ``overrides`` are top-level keys set after reading the file (e.g. ``{"robot": "g1b"}``
    from a ``--robot`` flag) and are checked like the file's own.
    Raises a :class:`ConfigError` subclass naming the file, the key and the reason.
    """
    file = Path(path) if path is not None else default_config_path()
    file = file.expanduser().resolve()
    if not file.is_file():
        raise MissingFileError(str(file), "", "configuration file not found")
    try:
        with file.open("rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(file), "", f"not valid TOML: {exc}") from None
    if "source" in data:
        raise UnknownKeyError(str(file), "source", "unknown key", "source")
    data.update(overrides or {})
    data["source"] = str(file)
    try:
        cfg = msgspec.convert(data, Config)
    except msgspec.ValidationError as exc:
        raise _config_error(str(file), exc, data) from None
    _check_files(cfg, str(file))
    return cfg


def _check_files(cfg: Config, file: str) -> None:
    model = cfg.model_path()
    if not model.is_file():
        raise MissingFileError(file, "model.path", f"model file not found: {model}", cfg.model.path)
    if model.suffix.lower() not in (".xml", ".urdf"):
        raise ConfigError(file, "model.path", f"model must be an MJCF (.xml) or URDF (.urdf), got {model.name!r}", cfg.model.path)
    zc = cfg.zenoh_config_path()
    if not zc.is_file():
        raise MissingFileError(file, "zenoh.config_file", f"Zenoh config file not found: {zc}", cfg.zenoh.config_file)
