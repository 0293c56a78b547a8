"""``kpid try``: run one contract in the lockstep simulator, under the daemon's rules, and report it.

:func:`try_contract` takes a contract as the daemon would receive it (JSON bytes) and:

1. runs the daemon's acceptance checks (:func:`kpid.wire.accept_contract`): a rejected contract
   is reported with every ``{path, reason}`` and never reaches the simulator;
2. builds the scene: ``scene="empty"`` is the robot standing in free space; ``task=NAME`` is
   that task's scene with its set-up for ``seed`` (objects placed, grasps made);
3. runs the lockstep (:class:`kpid.runtime.lockstep.Lockstep`: the guarded kernel, every
   ``[safety]`` limit, completion, timeout and stall as in the daemon), holds until the
   estimator is calibrated, submits the contract through :class:`kpid.sim.stages.StageLoop`
   (one stage, no revisions), and runs until the contract completes or times out, the kernel
   faults, the task ends, or ``seconds`` after it was applied; after it completes or times out
   the hold that follows is watched for :data:`AFTER_S` more;
4. reports (:class:`TryReport`): accepted / applied / completed / stalled, every fault, per
   spec the estimated force against its band, the palm's path error against the nominal and
   the conditioned reference, the peak joint torques (with the joint and the fraction of its
   limit), the peak joint and palm speeds and the hottest motor winding per arm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from kpid.kernel.safety import Mode
from kpid.kernel.types import HANDS
from kpid.motor_order import MOTOR_ACTUATOR_NAMES
from kpid.sim.tasks.base import TaskStatus

#: Simulated time a contract with neither duration nor timeout may run, at most [s].
MAX_SECONDS = 300.0
#: An open-ended contract (hold, stream) without a duration runs this long by default [s].
OPEN_ENDED_S = 5.0
#: After the contract ends (completed, timed out), the hold that follows is watched this long [s]:
#: a fault there is the contract's doing (e.g. a hold far from where the hand got to).
AFTER_S = 1.0
NS = 1_000_000_000


class FreeSpace:
    """The ``empty`` scene: the robot standing in free space (no objects, nothing to grasp)."""

    name = "empty"
    scene_path = None
    duration_s = MAX_SECONDS
    params: dict = {}

    def initial_q_motor(self):
        from kpid.backend.params import SimParams
        from kpid.backend.tracker import stance_q_motor

        return stance_q_motor(SimParams())

    def setup(self, backend) -> None:  # noqa: ARG002 - nothing to place
        return None

    def update(self, backend, t_s: float) -> None:  # noqa: ARG002
        return None

    def status(self, backend, t_s: float) -> TaskStatus:  # noqa: ARG002
        return TaskStatus(progress=0.0, success=False, failed=False)


class _OneStage:
    """The user's contract as the only stage of a task instance (StageLoop asks it for its contract)."""

    def __init__(self, contract):
        self._c = contract

    def contract(self, backend):  # noqa: ARG002
        return self._c


@dataclass
class TryReport:
    """What ``kpid try`` found (``to_dict`` is the ``--json`` object)."""

    accepted: bool
    errors: list = field(default_factory=list)
    contract_id: str | None = None
    scene: str = "empty"
    seed: int = 0
    controller: str = "kpi"
    applied: bool = False
    applied_t_s: float | None = None
    completed: bool = False
    completed_t_s: float | None = None
    stalled: list = field(default_factory=list)
    faults: list = field(default_factory=list)
    rejected: list = field(default_factory=list)
    mode_at_end: str = "idle"
    outcome: str = "rejected"
    sim_time_s: float = 0.0
    ran_s: float = 0.0
    start_palm_pos_m: dict = field(default_factory=dict)
    specs: list = field(default_factory=list)
    path_error_m: dict = field(default_factory=dict)
    peak_torque_nm: dict = field(default_factory=dict)
    peak_joint_speed_rad_s: dict = field(default_factory=dict)
    peak_palm_speed_m_s: dict = field(default_factory=dict)
    peak_motor_temp_c: dict = field(default_factory=dict)
    task_status: dict | None = None
    events: list = field(default_factory=list)

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)

    @property
    def ok(self) -> bool:
        """Accepted, applied, and it completed (or ran to the cut) without a fault or a timeout."""
        return self.accepted and self.applied and not self.faults and self.outcome in ("completed", "running")


def _r(x, nd: int = 4):
    if x is None:
        return None
    x = float(x)
    return round(x, nd) if math.isfinite(x) else None


class _Recorder:
    """Per control tick, while the contract runs: path errors, torques, speeds; per adaptation
    output: each spec's force against its band."""

    def __init__(self, ls):
        rm = ls.rm
        self.idx = {h: np.asarray(rm.arm_motor_idx[h]) for h in HANDS}
        self.limit = {h: rm.torque_limit_motor[self.idx[h]] for h in HANDS}
        self.err_nom = {h: [] for h in HANDS}
        self.err_ref = {h: [] for h in HANDS}
        self.tau_peak = {h: np.zeros(7) for h in HANDS}
        self.dq_peak = {h: np.zeros(7) for h in HANDS}
        self.v_peak = {h: 0.0 for h in HANDS}
        self.temp_peak = {h: np.full(7, -np.inf) for h in HANDS}
        self.spec_force: dict[int, list[float]] = {}
        self.spec_held: dict[int, list[bool]] = {}
        self.spec_unatt: dict[int, int] = {}
        self.spec_meta: dict[int, object] = {}
        self._last_adapt = None
        self.on = False

    def tick(self, ls, t_ns: int) -> None:  # noqa: ARG002 - the Lockstep.on_tick signature
        if not self.on:
            return
        k, cmd = ls.kernel, ls.cmd
        state = ls.backend.read_state()
        plan = k.plan
        for h in HANDS:
            idx = self.idx[h]
            q, dq = state.q[idx], state.dq[idx]
            tau = cmd.tau[idx] + cmd.kp[idx] * (cmd.q[idx] - q) + cmd.kd[idx] * (cmd.dq[idx] - dq)
            np.maximum(self.tau_peak[h], np.abs(tau), out=self.tau_peak[h])
            np.maximum(self.dq_peak[h], np.abs(dq), out=self.dq_peak[h])
            v = k.kin.palms[h].twist[:3]
            self.v_peak[h] = max(self.v_peak[h], float(math.sqrt(v @ v)))
            np.maximum(self.temp_peak[h], state.temperature_c[idx], out=self.temp_peak[h])
            ref = k.reference[h]
            if plan is not None and plan.moving.get(h) and ref is not None:
                palm = k.kin.palms[h].pos
                self.err_nom[h].append(float(np.linalg.norm(palm - ref.nominal_pos)))
                self.err_ref[h].append(float(np.linalg.norm(palm - ref.target.pos)))
        out = k.last_adaptation
        if out is not None and out is not self._last_adapt:
            self._last_adapt = out
            for s in out.specs:
                self.spec_meta[s.index] = s
                self.spec_force.setdefault(s.index, []).append(float(s.force_measured))
                self.spec_held.setdefault(s.index, []).append(bool(s.band_held))
                self.spec_unatt[s.index] = self.spec_unatt.get(s.index, 0) + int(bool(s.unattainable))

    def specs(self, contract) -> list[dict]:
        out = []
        for i, spec in enumerate(contract.specs):
            f = np.asarray(self.spec_force.get(i, []), dtype=float)
            f = f[np.isfinite(f)]
            held = self.spec_held.get(i, [])
            row = {
                "index": i, "name": spec.name or str(i), "hand": spec.hand, "space": spec.space,
                "requirement": spec.requirement, "force_range": list(spec.force_range),
                "unit": "N" if spec.space == "translational" else "N·m",
                "samples": int(f.size),
                "force_median": _r(np.median(f)) if f.size else None,
                "force_min": _r(f.min()) if f.size else None,
                "force_max": _r(f.max()) if f.size else None,
                "in_band_fraction": _r(sum(held) / len(held), 3) if held and spec.requirement == "constrained" else None,
                "unattainable_fraction": _r(self.spec_unatt.get(i, 0) / len(held), 3) if held else None,
            }
            out.append(row)
        return out

    def path(self) -> dict:
        out = {}
        for h in HANDS:
            a, b = np.asarray(self.err_nom[h]), np.asarray(self.err_ref[h])
            if a.size:
                out[h] = {"nominal_rms": _r(np.sqrt(np.mean(a * a))), "nominal_max": _r(a.max()),
                          "reference_rms": _r(np.sqrt(np.mean(b * b))), "reference_max": _r(b.max())}
        return out

    def torques(self) -> dict:
        out = {}
        for h in HANDS:
            j = int(np.argmax(self.tau_peak[h] / np.maximum(self.limit[h], 1e-9)))
            out[h] = {"value": _r(self.tau_peak[h][j], 3), "joint": MOTOR_ACTUATOR_NAMES[int(self.idx[h][j])],
                      "limit_fraction": _r(self.tau_peak[h][j] / max(float(self.limit[h][j]), 1e-9), 3),
                      "max_abs": _r(self.tau_peak[h].max(), 3)}
        return out

    def temperatures(self) -> dict:
        out = {}
        for h in HANDS:
            j = int(np.argmax(self.temp_peak[h]))
            out[h] = {"value": _r(self.temp_peak[h][j], 2), "joint": MOTOR_ACTUATOR_NAMES[int(self.idx[h][j])]}
        return out

    def joint_speeds(self) -> dict:
        out = {}
        for h in HANDS:
            j = int(np.argmax(self.dq_peak[h]))
            out[h] = {"value": _r(self.dq_peak[h][j], 3), "joint": MOTOR_ACTUATOR_NAMES[int(self.idx[h][j])]}
        return out


def try_contract(cfg, data: bytes, *, task: str | None = None, seed: int = 0, seconds: float | None = None,
                 controller: str = "kpi", log=None, params: dict | None = None) -> TryReport:
    """Run one contract (JSON ``data``) in the lockstep simulator (see the module docstring);
    ``params``: overrides of the task's trial parameters (:meth:`kpid.sim.tasks.Task.instance`)."""
    import msgspec

    from kpid.runtime.lockstep import Lockstep
    from kpid.sim.stages import StageLoop
    from kpid.wire import accept_contract

    contract, reply = accept_contract(data, cfg.safety)  # as the daemon accepts it (its [safety] limits too)
    scene = task or "empty"
    rep = TryReport(accepted=contract is not None, contract_id=reply.id, scene=scene, seed=seed, controller=controller)
    if contract is None:
        rep.errors = [{"path": e.path, "reason": e.reason} for e in reply.errors]
        return rep
    if seconds is not None and not seconds > 0:
        raise ValueError(f"seconds: must be positive, got {seconds}")
    if task is not None:
        from kpid.sim.tasks import get_task

        inst = get_task(task).instance(seed, params or None)
    else:
        inst = FreeSpace()
    cfg = msgspec.structs.replace(cfg, sim=msgspec.structs.replace(cfg.sim, seed=seed))
    ls = Lockstep(cfg, inst, controller, log=log)
    rec = _Recorder(ls)
    ls.on_tick = rec.tick
    k = ls.kernel
    k.begin_calibration()
    loop = StageLoop(_OneStage(contract), settle_s=ls.settle_s)
    step = int(0.01 * NS)
    t_applied = t_cut = t_ended = None
    status = inst.status(ls.backend, 0.0)
    while True:
        ls.step_to(ls.t_ns + step - 1, stop_on_fault=True)
        t_s = ls.t_ns * 1e-9
        if ls.faults:
            break
        status = inst.status(ls.backend, t_s)
        if t_applied is None:
            if any(e.kind == "applied" for e in ls.events):
                t_applied = next(e.t_ns for e in ls.events if e.kind == "applied")
                rec.on = True
                rep.applied, rep.applied_t_s = True, _r(t_applied * 1e-9, 3)
                plan = k.plan
                if seconds is not None:
                    run_s = float(seconds)
                elif contract.duration_s is not None:
                    run_s = contract.duration_s + 1.0
                elif plan.open_ended:
                    run_s = OPEN_ENDED_S
                else:
                    nominal = 3.0 * plan.s_end() + 5.0
                    run_s = min(contract.timeout_s + 1.0, nominal) if contract.timeout_s is not None else nominal
                t_cut = t_applied + int(min(run_s, MAX_SECONDS) * NS)
            elif loop.done or t_s > ls.settle_s + 10.0:
                break  # refused by the kernel (e.g. cannot run from the current pose): see rejected
            else:
                c = loop.step(t_s, ls.mode, k.estimator.calibrated, ls.backend)
                if c is not None:
                    if rep.start_palm_pos_m == {}:
                        R = ls.kernel.frames()["pelvis"][0]
                        rep.start_palm_pos_m = {h: [_r(x) for x in R.T @ k.kin.palms[h].pos] for h in HANDS}
                    ls.submit(c)
            continue
        if t_ended is None and (ls.mode != Mode.ACTIVE or status.done or ls.t_ns >= t_cut):
            t_ended = ls.t_ns
            if ls.mode == Mode.ACTIVE or status.done:
                break  # cut while running, or the task ended: nothing more to watch
        if t_ended is not None and (ls.mode != Mode.HOLD or ls.t_ns >= t_ended + int(AFTER_S * NS)):
            break
    rep.sim_time_s = _r(ls.t_ns * 1e-9, 3)
    rep.ran_s = _r(((t_ended or ls.t_ns) - t_applied) * 1e-9, 3) if t_applied is not None else 0.0
    for e in ls.events:
        t = _r(e.t_ns * 1e-9, 3)
        rep.events.append({"t_s": t, "kind": e.kind, "contract_id": e.contract_id, "reason": e.reason,
                           "detail": e.detail})
        if e.kind == "completed":
            rep.completed, rep.completed_t_s = True, t
        elif e.kind == "stalled":
            rep.stalled.append({"t_s": t, "cause": e.detail.get("cause"), "reason": e.reason})
        elif e.kind == "rejected":
            rep.rejected.append({"t_s": t, "reason": e.reason,
                                 "errors": [{"path": x.path, "reason": x.reason} for x in e.errors]})
    rep.faults = list(ls.faults)
    rep.mode_at_end = ls.mode.label
    if rep.faults:
        rep.outcome = "fault"
    elif not rep.applied:
        rep.outcome = "not applied"
    elif rep.completed:
        rep.outcome = "completed"
    elif any(s["cause"] == "timeout" for s in rep.stalled):
        rep.outcome = "timed out"
    elif status.done:
        rep.outcome = "task ended"
    else:
        rep.outcome = "running"
    rep.specs = rec.specs(contract)
    rep.path_error_m = rec.path()
    rep.peak_torque_nm = rec.torques() if rep.applied else {}
    rep.peak_joint_speed_rad_s = rec.joint_speeds() if rep.applied else {}
    rep.peak_palm_speed_m_s = {h: _r(v, 3) for h, v in rec.v_peak.items()} if rep.applied else {}
    rep.peak_motor_temp_c = rec.temperatures() if rep.applied else {}
    if task is not None:
        rep.task_status = {"progress": _r(status.progress, 3), "success": bool(status.success),
                           "failed": bool(status.failed), "reason": status.reason,
                           "metrics": {k_: (_r(v) if isinstance(v, float) else v) for k_, v in status.metrics.items()}}
    return rep


def format_report(rep: TryReport) -> list[str]:
    """The report as the lines ``kpid try`` prints."""
    if not rep.accepted:
        return [f"rejected {rep.contract_id or '(no id)'}:"] + [f"  {e['path']}: {e['reason']}" for e in rep.errors]
    lines = [f"accepted {rep.contract_id} (scene {rep.scene}, seed {rep.seed}, controller {rep.controller})"]
    for r in rep.rejected:
        lines.append(f"  not applied: {r['reason']}")
    if not rep.applied:
        lines.append("not applied")
        return lines
    lines.append(f"applied at t={rep.applied_t_s:.3f} s; ran {rep.ran_s:.2f} s: {rep.outcome}"
                 + (f" (completed at t={rep.completed_t_s:.3f} s)" if rep.completed else ""))
    for s in rep.stalled:
        lines.append(f"  stalled at t={s['t_s']:.3f} s ({s['cause']}): {s['reason']}")
    for f in rep.faults:
        lines.append(f"  FAULT at t={f['t_s']:.3f} s: {f['code']}: {f['reason']}")
    lines.append(f"mode at the end: {rep.mode_at_end}")
    if rep.specs:
        lines.append("specs (estimated force [median, min..max] against the band):")
        for s in rep.specs:
            lo, hi = s["force_range"]
            band = f"[{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}] {s['unit']}"
            f = ("no samples" if s["force_median"] is None else
                 f"{s['force_median']:.1f} [{s['force_min']:.1f} .. {s['force_max']:.1f}] {s['unit']}")
            extra = ""
            if s["in_band_fraction"] is not None:
                extra = f", in band {100 * s['in_band_fraction']:.0f} % of the time"
            if s["unattainable_fraction"]:
                extra += f", unattainable {100 * s['unattainable_fraction']:.0f} %"
            lines.append(f"  {s['name']} ({s['hand']}, {s['requirement']}, {s['space']}): {f}"
                         + (f" against {band}" if s["requirement"] == "constrained" else "") + extra)
    for h, e in rep.path_error_m.items():
        lines.append(f"path error {h}: to the nominal rms {1e3 * e['nominal_rms']:.1f} mm, max {1e3 * e['nominal_max']:.1f} mm;"
                     f" to the conditioned reference rms {1e3 * e['reference_rms']:.1f} mm, max {1e3 * e['reference_max']:.1f} mm")
    for h in rep.peak_torque_nm:
        t, q = rep.peak_torque_nm[h], rep.peak_joint_speed_rad_s[h]
        T = rep.peak_motor_temp_c.get(h, {})
        lines.append(f"peaks {h}: torque {t['value']:.2f} N·m at {t['joint']} ({100 * t['limit_fraction']:.0f} % of its limit),"
                     f" joint speed {q['value']:.2f} rad/s at {q['joint']}, palm speed {rep.peak_palm_speed_m_s[h]:.2f} m/s"
                     + (f", winding {T['value']:.1f} °C at {T['joint']}" if T.get("value") is not None else ""))
    if rep.task_status is not None:
        ts = rep.task_status
        lines.append(f"task {rep.scene}: progress {ts['progress']:.2f}"
                     + (", success" if ts["success"] else ", failed" if ts["failed"] else "")
                     + (f" ({ts['reason']})" if ts["reason"] else ""))
    return lines


def scene_choices() -> tuple[str, ...]:
    from kpid.sim.tasks import available_tasks

    return ("empty",) + available_tasks()
