"""What the gateway publishes, built from the slots: InteractionState and Status."""

from __future__ import annotations

import math
import platform
import time

import numpy as np

from kpid.daemon import layout as L
from kpid.daemon import timing as T
from kpid.daemon.logger_proc import DRAIN_HZ
from kpid.kernel.types import HANDS
from kpid.motor_order import ARM_IDX, ARMS_IDX, MOTOR_ACTUATOR_NAMES

_ARM_NAMES = {h: tuple(MOTOR_ACTUATOR_NAMES[i] for i in ARM_IDX[h]) for h in HANDS}
from kpid.wire import (
    AdaptationState,
    HandState,
    HandStates,
    InteractionState,
    LoopStatus,
    MotorTemperature,
    Slack,
    SpecState,
    Status,
    StepCost,
    StreamCounts,
)

_STREAM_KEYS = frozenset(StreamCounts.__struct_fields__)


def _fin(x: float, default: float = 0.0) -> float:
    x = float(x)
    return x if math.isfinite(x) else default


def _motor_temp(i: int, x: float) -> MotorTemperature:
    return MotorTemperature(motor=MOTOR_ACTUATOR_NAMES[i], index=int(i), temperature_c=round(float(x), 2))


def hottest(temps, idx, n: int = 1) -> list[MotorTemperature]:
    """The ``n`` hottest of the motors ``idx`` (indices into the 29 ``temps``), hottest first; unknown
    (non-finite) temperatures are left out."""
    if temps is None:
        return []
    known = [(float(temps[i]), int(i)) for i in idx if math.isfinite(float(temps[i]))]
    known.sort(key=lambda p: (-p[0], p[1]))
    return [_motor_temp(i, x) for x, i in known[:n]]


def _arm_temps(temps, h: str) -> tuple[list[float], MotorTemperature | None]:
    if temps is None:
        return [], None
    idx = ARM_IDX[h]
    vals = [float(temps[i]) for i in idx]
    top = hottest(temps, idx)
    known = all(math.isfinite(x) for x in vals)
    return ([round(x, 2) for x in vals] if known else []), (top[0] if top else None)


def _hand(r, h: str, wrench, temps=None) -> HandState:
    K = r[f"{h}.K"]
    D = r[f"{h}.D"]
    arm_t, hot = _arm_temps(temps, h)
    return HandState(
        active=bool(r[f"{h}.active"][0]),
        nominal_pos_m=r[f"{h}.nominal_pos"].tolist(),
        nominal_quat_wxyz=r[f"{h}.nominal_quat"].tolist(),
        reference_pos_m=r[f"{h}.ref_pos"].tolist(),
        reference_quat_wxyz=r[f"{h}.ref_quat"].tolist(),
        palm_pos_m=r[f"{h}.palm_pos"].tolist(),
        palm_quat_wxyz=r[f"{h}.palm_quat"].tolist(),
        palm_twist=r[f"{h}.twist"].tolist(),
        wrench_est_world=wrench[h].tolist(),
        stiffness=K.tolist(),
        stiffness_diag=K[::7].tolist(),
        damping=D.tolist(),
        damping_diag=D[::7].tolist(),
        rho=_fin(r[f"{h}.rho"][0], 1.0),
        feedforward_world=r[f"{h}.ff"].tolist(),
        motor_temperatures_c=arm_t,
        hottest_motor=hot,
        wrench_confidence=min(max(_fin(r[f"{h}.confidence"][0], 1.0), 0.0), 1.0),
        limit_joints=[_ARM_NAMES[h][i] for i in np.flatnonzero(r[f"{h}.limit"])],
    )


def _adaptation(theta, n_unatt: int) -> AdaptationState:
    st = L.ADAPT_STATUS[theta.get_int("status")] if 0 <= theta.get_int("status") < len(L.ADAPT_STATUS) else "none"
    if st in ("closed_form", "optimal"):
        status = "clipped" if n_unatt else "ok"
    elif st in ("solver_failed", "input_invalid"):
        status = "failed"
    else:
        status = "idle"
    method = "closed_form" if theta.get_int("closed_form") else ("qp" if st in ("optimal", "solver_failed") else "none")
    return AdaptationState(status=status, method=method, solver=None, solve_time_s=_fin(theta["solve_us"][0]) * 1e-6)


def interaction_state(kst, theta, wrench, mode: str, contract, seq: int, solver: str | None = None,
                      temperatures=None) -> InteractionState:
    """InteractionState from the ``kstate``, ``theta`` and ``wrench`` records; ``contract`` is the
    running Contract (for spec names and bands) or None; ``seq`` the publication counter;
    ``temperatures`` the 29 motor temperatures of the newest LowState [°C] (None: unknown)."""
    w = {h: wrench[h] for h in HANDS}
    applied = kst.get_int("applied_seq")
    specs: list[SpecState] = []
    adapt = AdaptationState()
    if contract is not None and applied and theta.get_int("seq") == applied:
        n = min(theta.get_int("n_specs"), len(contract.specs))
        sp = theta["specs"]
        W = L.SPEC_WORDS
        n_unatt = 0
        for j in range(n):
            row = sp[j * W : (j + 1) * W]
            s = contract.specs[j]
            d = row[0:3]
            unatt = bool(row[6])
            n_unatt += unatt
            code = int(row[8]) if np.isfinite(row[8]) else 0
            specs.append(SpecState(
                index=j, name=s.name, hand=s.hand, space=s.space,
                direction_world=d.tolist() if np.all(np.isfinite(d)) else None,
                force_measured=_fin(row[3]), force_predicted=_fin(row[4]),
                f_min=s.force_range[0], f_max=s.force_range[1], band_held=bool(row[5]), unattainable=unatt,
                reason=L.SPEC_REASONS[code] if 0 < code < len(L.SPEC_REASONS) else None,
            ))
        adapt = _adaptation(theta, n_unatt)
        if adapt.method == "qp":
            adapt.solver = solver
    return InteractionState(
        t_ns=kst.get_int("t_ns"), seq=seq, mode=mode,
        contract_id=contract.id if (contract is not None and applied) else None,
        phase_s=_fin(kst["phase"][0]), progress=min(max(_fin(kst["progress"][0]), 0.0), 1.0),
        hands=HandStates(left=_hand(kst, "left", w, temperatures), right=_hand(kst, "right", w, temperatures)),
        specs=specs, adaptation=adapt,
    )


class RateMeter:
    """Measured loop rates from the timing blocks' tick counters (sampled by the gateway)."""

    def __init__(self):
        self._last: dict[str, tuple[int, int]] = {}
        self.rate: dict[str, float] = {}

    def sample(self, name: str, ticks: int, now_ns: int, window_s: float = 1.0) -> None:
        last = self._last.get(name)
        if last is None or ticks < last[0]:
            self._last[name] = (ticks, now_ns)
            return
        dt = (now_ns - last[1]) * 1e-9
        if dt >= window_s:
            self.rate[name] = (ticks - last[0]) / dt
            self._last[name] = (ticks, now_ns)


def loop_status(block, target_hz: float, rate_hz: float) -> LoopStatus:
    tv = T.TimingView(block)
    dur, late = tv.recent()
    late_p99 = 0.0
    slack = Slack()
    if dur.size:
        us = dur * 1e-3
        cost = StepCost(mean_us=float(us.mean()), p50_us=float(np.percentile(us, 50)),
                        p99_us=float(np.percentile(us, 99)), max_us=float(us.max()))
        n = min(dur.size, late.size)
        if n:
            late_us = late[:n] * 1e-3
            late_p99 = float(np.percentile(late_us, 99))
            sl = tv.period_ns * 1e-3 - late_us - us[:n]  # deadline = release + period
            slack = Slack(min_us=float(sl.min()), p1_us=float(np.percentile(sl, 1)), p50_us=float(np.percentile(sl, 50)))
    else:
        cost = StepCost()
    return LoopStatus(target_rate_hz=float(target_hz), rate_hz=float(rate_hz), ticks=tv.ticks,
                      deadline_misses=tv.misses, step_cost=cost, stalls=tv.stalls, lateness_p99_us=late_p99,
                      slack=slack)


def versions() -> dict[str, str]:
    from importlib import metadata

    import kpid
    from kpid.wire import WIRE_VERSION

    out = {"kpid": kpid.__version__, "wire": str(WIRE_VERSION), "python": platform.python_version()}
    for dist, key in (("pin", "pinocchio"), ("mujoco", "mujoco"), ("eclipse-zenoh", "zenoh"), ("msgspec", "msgspec"),
                      ("numpy", "numpy"), ("mcap", "mcap")):
        try:
            out[key] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    return out


def status(cfg, sh: L.Shared, mode: str, contract_id: str | None, rates: RateMeter, started_ns: int,
           model_label: str, log_file: str | None, vers: dict[str, str], backend_info: dict | None = None,
           temperatures=None, streams: dict | None = None, references_invalid: int = 0) -> Status:
    """The Status; ``temperatures``: the 29 motor temperatures of the newest LowState [°C] (None: unknown);
    ``streams``: the impedance process's streamed-target counts per hand (its ``imp_info``)."""
    target = {"backend": cfg.sim.link_hz if cfg.backend == "mujoco" else cfg.rates.impedance_hz, "impedance": cfg.rates.impedance_hz, "estimator": cfg.rates.estimator_hz,
              "adaptation": cfg.rates.adaptation_hz, "gateway": 100.0, "logger": DRAIN_HZ}
    loops = {n: loop_status(sh.timing[n], target[n], rates.rate.get(n, 0.0)) for n in L.TIMED}
    return Status(robot=cfg.robot, mode=mode, backend=cfg.backend, model_path=model_label, contract_id=contract_id,
                  loops=loops, log_file=log_file, versions=vers, uptime_s=(time.monotonic_ns() - started_ns) * 1e-9,
                  backend_info=dict(backend_info or {}), hottest_motors=hottest(temperatures, range(29), 3),
                  hottest_arm_motor=next(iter(hottest(temperatures, ARMS_IDX)), None),
                  motor_temp_warn_c=float(cfg.safety.motor_temp_warn_c),
                  streams={h: StreamCounts(**{k: int(v) for k, v in c.items() if k in _STREAM_KEYS})
                           for h, c in (streams or {}).items() if isinstance(c, dict)},
                  references_invalid=int(references_invalid))
