"""Parameters of the simulated G1 (:class:`SimParams`).

One frozen ``msgspec.Struct`` holds everything the MuJoCo backend needs: physics and link rates and
latencies, the actuator non-idealities the estimator does not know exactly, torque-sensing noise,
the stand-in tracker's stance and gains, and the pelvis harness. Units are SI and in the names.
Each field's range is its type; the rules between fields are in ``__post_init__`` (see
:mod:`kpid.params`: a bad value raises ``ValueError("<field>: <reason>, got <value>")`` when built
in Python, a msgspec ValidationError naming the field when decoded from a config file).
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from kpid.params import Finite, NonNegative, Params, Positive

_NS = 1_000_000_000

_Latency = Annotated[float, msgspec.Meta(ge=0, le=0.5)]  # [s]
_Gains6 = tuple[NonNegative, NonNegative, NonNegative, NonNegative, NonNegative, NonNegative]
_Gains3 = tuple[NonNegative, NonNegative, NonNegative]


def _fail(name: str, reason: str, value: object) -> None:
    raise ValueError(f"{name}: {reason}, got {value!r}")


class SimParams(Params):
    """The simulated robot. Defaults are what kpid's sim configuration uses.

    Rates and time
        ``physics_hz``: MuJoCo step rate (≥ 2000; the model's timestep is replaced by 1/physics_hz).
        ``link_hz``: host link rate; LowState is sampled at this rate. ``state_latency_s`` /
        ``cmd_latency_s``: one-way delays of state and commands. ``state_phase_s``: when in the link
        period states are sampled; None aligns the samples so that they reach the host exactly on the
        link grid (``k / link_hz``), i.e. a host reading at ``k / link_hz`` sees physics from
        ``state_latency_s`` before. ``nonideal_update_hz``: how often the transmission's
        driving/back-driven regime and the harness reference are re-evaluated (the driver's PD law and
        torque clamp run at physics rate regardless).

    Actuator non-idealities (see :mod:`kpid.backend.nonideal`)
        ``efficiency_drive`` / ``efficiency_back``: transmission efficiency when the motor drives the
        joint / when the joint back-drives the motor; each joint's value is the nominal times
        ``1 ± efficiency_spread`` (uniform, from ``seed``), capped at 1.
        ``efficiency_blend_rad_s``: joint speed over which the regime blends smoothly at standstill.
        ``coulomb_nm`` / ``viscous_nms_rad``: joint friction (replacing the model's frictionloss and
        damping on the motor joints), each joint ``1 ± friction_spread`` times the nominal.
        ``tau_noise_nm``: std of the Gaussian noise on ``tau_est`` (per sample); ``tau_bias_nm``: std of
        the per-joint constant bias on ``tau_est`` (drawn once from ``seed``). ``imu_*_noise``: std of
        gyroscope / accelerometer noise per sample.

    Stand-in tracker (see :mod:`kpid.backend.tracker`)
        ``tracker_merge``: "backend" — the backend writes the tracker's leg and waist commands into
        motors 0..14 itself and ignores the host's entries for them; "host" — the host's LowCmd drives
        all 29 motors and the host merges ``MujocoBackend.tracker_command()`` into it.
        ``stance_q_leg`` (6, one leg: hip pitch, roll, yaw, knee, ankle pitch, roll; mirrored for the
        right leg's roll and yaw), ``stance_q_waist`` (3), PD gains per leg joint and waist joint,
        and the stepping rule (threshold, swing duration, swing height, pause between steps).

    Motor heating (see :mod:`kpid.backend.thermal`, where every constant's source is given)
        ``thermal``: model the motors' winding temperatures and the drivers' over-temperature
        cut-off (False: every motor stays at its reset temperature and nothing is cut off).
        ``ambient_c``: air temperature [°C]; ``motor_temp_initial_c``: the windings' temperature at
        reset (None: ambient). ``thermal_spread``: each motor's winding resistance, thermal
        resistance and time constant are the type's value times ``1 ± thermal_spread`` (uniform,
        from ``seed``). ``thermal_update_hz``: rate of the model's exact step (it must divide
        ``nonideal_update_hz``, where the motor torque is sampled). ``overtemp_cutoff_c`` /
        ``overtemp_reset_c``: the simulated drivers stop producing torque and report the winding
        overheating bit at the first, and resume below the second.

    Harness
        A spring-damper between the pelvis and its commanded pose: ``harness_stiffness`` [N/m for
        translation and, the same number, N·m/rad for rotation], ``harness_damping_lin_ns_m``,
        ``harness_damping_rot_nms_rad``. ``harness`` False removes it.

    The daemon's simulated robot (only ``kpid run`` reads these; see :mod:`kpid.daemon.simclock`)
        A starved simulator is a slow simulator, not a lost robot: the daemon judges stale LowState
        and silent loops on the simulator's own clock, and reports how far it lags real time.
        ``wait_for_loops_s``: the simulator holds its physics while a kernel loop (impedance,
        estimator, adaptation) has not beaten for its period plus this long of simulated time (a
        process a busy machine did not run), so the robot never moves on without its controller
        (0 = never wait). ``hung_s``: a loop process (the simulator's too) that has not beaten for
        this long on the wall clock is still a fault: a hung process, not a slow one.
    """

    seed: Annotated[int, msgspec.Meta(ge=0)] = 0  # numpy's SeedSequence takes no negative seed

    # the drivers need physics at >= 2 kHz; 1 GHz is one nanosecond per step
    physics_hz: Annotated[float, msgspec.Meta(ge=2000, le=1e9)] = 2000.0
    link_hz: Positive = 500.0
    state_latency_s: _Latency = 0.001
    cmd_latency_s: _Latency = 0.001
    state_phase_s: NonNegative | None = None
    nonideal_update_hz: Positive = 1000.0

    efficiency_drive: Annotated[float, msgspec.Meta(ge=0.1, le=1)] = 0.85
    efficiency_back: Annotated[float, msgspec.Meta(ge=0.1, le=1)] = 0.93
    efficiency_spread: Annotated[float, msgspec.Meta(ge=0, lt=0.5)] = 0.03
    efficiency_blend_rad_s: Positive = 0.05
    coulomb_nm: NonNegative = 0.3
    viscous_nms_rad: NonNegative = 0.05
    friction_spread: Annotated[float, msgspec.Meta(ge=0, lt=1)] = 0.25
    tau_noise_nm: NonNegative = 0.1
    tau_bias_nm: NonNegative = 0.1
    imu_gyro_noise_rad_s: NonNegative = 0.0005
    imu_accel_noise_m_s2: NonNegative = 0.01
    imu_site: Annotated[str, msgspec.Meta(min_length=1)] = "imu_in_pelvis"
    check_mode_machine: bool = False

    tracker_merge: Literal["backend", "host"] = "backend"
    tracker_hz: Positive = 500.0
    stance_q_leg: tuple[Finite, Finite, Finite, Finite, Finite, Finite] = (-0.1, 0.0, 0.0, 0.3, -0.2, 0.0)
    stance_q_waist: tuple[Finite, Finite, Finite] = (0.0, 0.0, 0.0)
    tracker_kp_leg: _Gains6 = (150.0, 150.0, 150.0, 200.0, 60.0, 60.0)
    tracker_kd_leg: _Gains6 = (4.0, 4.0, 4.0, 6.0, 3.0, 3.0)
    tracker_kp_waist: _Gains3 = (200.0, 200.0, 200.0)
    tracker_kd_waist: _Gains3 = (5.0, 5.0, 5.0)
    step_threshold_m: NonNegative = 0.04
    step_threshold_rad: NonNegative = 0.15
    step_duration_s: Positive = 0.5
    step_height_m: NonNegative = 0.04
    step_pause_s: NonNegative = 0.1

    thermal: bool = True
    ambient_c: Annotated[float, msgspec.Meta(ge=-30, le=60)] = 25.0
    motor_temp_initial_c: Annotated[float, msgspec.Meta(ge=-30, le=150)] | None = None
    thermal_spread: Annotated[float, msgspec.Meta(ge=0, lt=0.5)] = 0.05
    thermal_update_hz: Positive = 100.0
    overtemp_cutoff_c: Annotated[float, msgspec.Meta(gt=0, le=250)] = 110.0
    overtemp_reset_c: Annotated[float, msgspec.Meta(gt=0, le=250)] = 90.0

    harness: bool = True
    harness_stiffness: NonNegative = 5000.0
    harness_damping_lin_ns_m: NonNegative = 800.0
    harness_damping_rot_nms_rad: NonNegative = 150.0

    wait_for_loops_s: Annotated[float, msgspec.Meta(ge=0, le=1.0)] = 0.02
    hung_s: Annotated[float, msgspec.Meta(gt=0, le=600.0)] = 3.0

    def __post_init__(self) -> None:
        super().__post_init__()
        # a rule on one field that no Meta constraint expresses
        if abs(_NS / self.physics_hz - round(_NS / self.physics_hz)) > 1e-6:
            _fail("physics_hz", "must give a whole number of nanoseconds per step", self.physics_hz)
        for name in ("link_hz", "nonideal_update_hz", "tracker_hz"):
            hz = getattr(self, name)
            ratio = self.physics_hz / hz
            if hz > self.physics_hz or abs(ratio - round(ratio)) > 1e-9:
                _fail(name, f"must divide physics_hz ({self.physics_hz}) a whole number of times", hz)
        ratio = self.nonideal_update_hz / self.thermal_update_hz
        if self.thermal_update_hz > self.nonideal_update_hz or abs(ratio - round(ratio)) > 1e-9:
            _fail("thermal_update_hz", f"must divide nonideal_update_hz ({self.nonideal_update_hz}) a whole number of times",
                  self.thermal_update_hz)
        if not self.overtemp_reset_c < self.overtemp_cutoff_c:
            _fail("overtemp_reset_c", f"must be below overtemp_cutoff_c ({self.overtemp_cutoff_c})", self.overtemp_reset_c)
        if self.state_phase_s is not None and not self.state_phase_s < 1.0 / self.link_hz:
            _fail("state_phase_s", f"must be None or in [0, 1/link_hz = {1.0 / self.link_hz}) s", self.state_phase_s)

    # -- derived integers (ns) -------------------------------------------------------------------

    @property
    def dt_ns(self) -> int:
        """Physics step [ns]."""
        return int(round(_NS / self.physics_hz))

    @property
    def link_period_ns(self) -> int:
        return int(round(_NS / self.link_hz))

    @property
    def state_latency_ns(self) -> int:
        return int(round(self.state_latency_s * _NS))

    @property
    def cmd_latency_ns(self) -> int:
        return int(round(self.cmd_latency_s * _NS))
