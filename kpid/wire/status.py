"""Daemon status, answered by the queryable ``kpi/<robot>/status``."""

from __future__ import annotations

from typing import Annotated

import msgspec

from kpid.wire.common import Message, WireStruct
from kpid.wire.mode import ModeField
from kpid.wire.state import MotorTemperature


class StepCost(WireStruct, kw_only=True):
    """Wall time one loop's step takes [µs], over a recent window."""

    mean_us: Annotated[float, msgspec.Meta(description="Mean step time [µs].", examples=[85.0])] = 0.0
    p50_us: Annotated[float, msgspec.Meta(description="Median step time [µs].", examples=[80.0])] = 0.0
    p99_us: Annotated[float, msgspec.Meta(description="99th percentile step time [µs].", examples=[140.0])] = 0.0
    max_us: Annotated[float, msgspec.Meta(description="Longest step time [µs].", examples=[310.0])] = 0.0


class Slack(WireStruct, kw_only=True):
    """Time left to the deadline when a tick ended [µs], over a recent window (negative: late).
    The deadline of the tick released at r is r + one period."""

    min_us: Annotated[float, msgspec.Meta(description="Least slack [µs] (negative: a deadline miss).", examples=[1210.0])] = 0.0
    p1_us: Annotated[float, msgspec.Meta(description="1st percentile of slack [µs]: 99 % of ticks had more.", examples=[1650.0])] = 0.0
    p50_us: Annotated[float, msgspec.Meta(description="Median slack [µs].", examples=[1860.0])] = 0.0


class LoopStatus(WireStruct, kw_only=True):
    """Timing of one loop (impedance, estimator, adaptation, gateway, backend, logger)."""

    target_rate_hz: Annotated[float, msgspec.Meta(description="Configured rate [Hz].", examples=[500.0])]
    rate_hz: Annotated[float, msgspec.Meta(description="Measured rate over a recent window [Hz].", examples=[499.8])] = 0.0
    ticks: Annotated[int, msgspec.Meta(description="Ticks run since start.", examples=[150000])] = 0
    deadline_misses: Annotated[
        int, msgspec.Meta(description="Ticks that finished after their deadline, since start.", examples=[0])
    ] = 0
    step_cost: Annotated[StepCost, msgspec.Meta(description="Step time statistics.")] = msgspec.field(
        default_factory=StepCost
    )
    stalls: Annotated[
        int, msgspec.Meta(description="Releases skipped because the loop woke after the next one was due, since start.", examples=[0])
    ] = 0
    lateness_p99_us: Annotated[
        float, msgspec.Meta(description="99th percentile of the wake-up delay after a release [µs], recent window.", examples=[130.0])
    ] = 0.0
    slack: Annotated[Slack, msgspec.Meta(description="Time left to the deadline at the end of a tick.")] = msgspec.field(
        default_factory=Slack
    )


class StreamCounts(WireStruct, kw_only=True):
    """Streamed targets (`Reference` messages) of one hand that reached its `stream` motion, since
    the daemon started."""

    accepted: Annotated[int, msgspec.Meta(description="Targets the stream motion took.", examples=[1500])] = 0
    out_of_order: Annotated[
        int, msgspec.Meta(description="Dropped: `seq` not newer than the last accepted target's, or `t_ns` older than it.",
                          examples=[0])
    ] = 0
    stale: Annotated[
        int, msgspec.Meta(description="Dropped: `t_ns` older than the motion's `staleness_s` on arrival.", examples=[0])
    ] = 0
    future: Annotated[
        int, msgspec.Meta(description="Dropped: `t_ns` later than the daemon's clock by more than `[motion] stream_future_s`.",
                          examples=[0])
    ] = 0
    limited: Annotated[
        int, msgspec.Meta(description="Accepted but farther than `[motion] stream_max_step_m` from the reference: the "
                          "reference moved only that far toward it.", examples=[0])
    ] = 0


class Status(Message, kw_only=True):
    """What the daemon is and how it runs: mode, backend, model, loop timing, versions."""

    robot: Annotated[str, msgspec.Meta(description="Robot name, as in the key prefix `kpi/<robot>`.", examples=["g1"])]
    mode: ModeField
    backend: Annotated[
        str, msgspec.Meta(description="Robot backend: e.g. `mujoco` (simulation) or `g1` (hardware over DDS).", examples=["mujoco"])
    ]
    model_path: Annotated[
        str, msgspec.Meta(description="Robot model file in use (MJCF or URDF), or `builtin:g1` for kpid's own.", examples=["builtin:g1"])
    ]
    contract_id: Annotated[str | None, msgspec.Meta(description="Running contract, or null.", examples=[None])] = None
    loops: Annotated[
        dict[str, LoopStatus],
        msgspec.Meta(description="Timing per loop, by loop name (e.g. `impedance`, `estimator`, `adaptation`)."),
    ] = msgspec.field(default_factory=dict)
    log_file: Annotated[str | None, msgspec.Meta(description="MCAP log being written, or null.", examples=["logs/kpid-0001.mcap"])] = None
    versions: Annotated[
        dict[str, str],
        msgspec.Meta(
            description="Versions of kpid, the wire format and key libraries.",
            examples=[{"kpid": "0.1.0", "wire": "1", "pinocchio": "4.1.0"}],
        ),
    ] = msgspec.field(default_factory=dict)
    uptime_s: Annotated[float, msgspec.Meta(description="Time since the daemon started [s].", examples=[42.5])] = 0.0
    backend_info: Annotated[
        dict[str, str | int | float | bool | None],
        msgspec.Meta(
            description="What the backend says of itself. Simulator: `sim_time_s`, `realtime_lag_ms`. Real G1: `mode` "
            "(arm_sdk | lowcmd), `dry_run`, `phase` (idle | engage | blend | run | stopping | stopped | releasing | "
            "released), `blend_weight`, `on_fault`, `fault_code` / `fault_reason` (null unless its stop is latched), "
            "counters of states received and dropped (bad CRC, undecodable, `states_xcdr1` / `states_xcdr2`, "
            "`states_refused`) and of commands not sent (dry run, before the first state, while stopped); `seq` "
            "(fresh states), `tick_repeats`, `last_tick`; `motion_mode` / `motion_form` / `motion_start` (the "
            "robot's MotionSwitcher mode, \"\" = released); `mode_machine`, `mode_machine_text`, "
            "`model_mode_machines`; `motor_codes` / `motor_codes_seen` (raw motorstate now / since start), "
            "`motor_fault_mask`; `hottest_winding`, `hottest_casing`.",
            examples=[{"mode": "arm_sdk", "dry_run": True, "phase": "idle", "states": 1200, "states_bad_crc": 0}],
        ),
    ] = msgspec.field(default_factory=dict)
    hottest_motors: Annotated[
        list[MotorTemperature],
        msgspec.Meta(
            description="The three hottest motors of all 29, hottest first, as the robot reports them; empty when "
            "the backend reports no temperatures.",
            max_length=3,
        ),
    ] = msgspec.field(default_factory=list)
    hottest_arm_motor: Annotated[
        MotorTemperature | None,
        msgspec.Meta(description="The hottest of the 14 arm motors, or null when no temperature is known."),
    ] = None
    streams: Annotated[
        dict[str, StreamCounts],
        msgspec.Meta(description="Streamed targets per hand (`left`, `right`): accepted, dropped and step-limited counts."),
    ] = msgspec.field(default_factory=dict)
    references_invalid: Annotated[
        int, msgspec.Meta(description="Reference messages refused before reaching a hand (undecodable, or `hand` not "
                          "matching the key), since start.", examples=[0])
    ] = 0
    motor_temp_warn_c: Annotated[
        float | None,
        msgspec.Meta(
            description="`[safety] motor_temp_warn_c`: an arm motor at or above it gives a `warning` event [°C].",
            examples=[90.0],
        ),
    ] = None
