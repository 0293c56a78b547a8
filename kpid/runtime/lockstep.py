"""Lockstep runtime: the simulated G1 and the kernel's loops in simulated time, one process.

The backend (MuJoCo at ``sim.physics_hz``) is advanced event by event: at every multiple of
the estimator period the estimator runs, at every adaptation period the adaptation, at every
control period the control tick (in that order when they coincide), each reading the state
the host has at that instant (after the simulated link's latency) and the control tick
writing its command into the link. Nothing reads a wall clock except the real-time-factor
measurement, so the same config, task and seed give the same bytes out.

A trial: reset the robot into the task's start posture, let the task place its objects and
grasp, hold for ``settle_s`` while the estimator calibrates its bias (free of the contract),
then apply the task's contract and run until the task succeeds, fails, or runs out of time.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from kpid.backend.lowlevel import LowCmd
from kpid.backend.mujoco_backend import MujocoBackend
from kpid.config import Config
from kpid.kernel.types import HANDS
from kpid.robot_model import RobotModel
from kpid.runtime.kernel import ArmKernel
from kpid.sim.tasks.base import REVISE_AFTER_S
from kpid.runtime.records import log_control_tick

NS = 1_000_000_000


@dataclass
class TrialResult:
    """What one trial measured (the JSON of ``kpid eval`` reports these)."""

    task: str
    controller: str
    seed: int
    success: bool
    progress: float
    reason: str
    sim_time_s: float
    wall_time_s: float
    realtime_factor: float
    estimator_force_error_mean_n: float
    estimator_force_error_p95_n: float
    metrics: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        out = {
            "seed": self.seed,
            "success": self.success,
            "progress": round(self.progress, 4),
            "reason": self.reason,
            "sim_time_s": round(self.sim_time_s, 3),
            "wall_time_s": round(self.wall_time_s, 3),
            "realtime_factor": round(self.realtime_factor, 3),
            "estimator_force_error_mean_n": _r(self.estimator_force_error_mean_n),
            "estimator_force_error_p95_n": _r(self.estimator_force_error_p95_n),
        }
        out.update({k: _r(v) if isinstance(v, float) else v for k, v in self.metrics.items()})
        out["params"] = self.params
        return out


def _r(x: float, nd: int = 3):
    return None if x is None or not math.isfinite(x) else round(float(x), nd)


class Lockstep:
    """The simulated robot, a task and the arm kernel, stepped together in simulated time."""

    def __init__(self, cfg: Config, task_instance, controller: str = "kpi", rm: RobotModel | None = None,
                 log=None, settle_s: float = 1.0):
        self.cfg = cfg
        self.task = task_instance
        self.rm = rm if rm is not None else RobotModel.from_config(cfg)
        self.backend = MujocoBackend(cfg.model_path(), cfg.sim, scene=task_instance.scene_path, palms=dict(cfg.model.palms))
        self.backend.reset(q_motor_init=task_instance.initial_q_motor())
        task_instance.setup(self.backend)
        self.kernel = ArmKernel(cfg, self.rm, controller)
        self.controller = controller
        self.log = log
        self.settle_s = settle_s
        r = cfg.rates
        self.period_ns = {
            "control": int(round(NS / r.impedance_hz)),
            "estimator": int(round(NS / r.estimator_hz)),
            "adaptation": int(round(NS / r.adaptation_hz)),
        }
        self.cmd = LowCmd()
        self.t_ns = 0
        self.force_errors: list[float] = []
        self.on_tick: Callable[["Lockstep", int], None] | None = None

    # -- one event step ------------------------------------------------------------------------------

    def _next_event(self, t_ns: int) -> int:
        return min(((t_ns // p) + 1) * p for p in self.period_ns.values())

    def step_to(self, t_end_ns: int) -> None:
        """Run every loop event up to ``t_end_ns`` (simulated ns)."""
        be, k, task, cmd = self.backend, self.kernel, self.task, self.cmd
        per = self.period_ns
        pe, pa, pc = per["estimator"], per["adaptation"], per["control"]
        t_score = self.settle_s * NS
        t = self.t_ns
        while t <= t_end_ns:
            be.advance(t)
            state = be.read_state()
            if state is not None:
                t_s = t * 1e-9
                if t % pe == 0:
                    k.estimator_tick(state, t_s)
                    if t >= t_score:
                        self._score_estimator()
                if t % pa == 0:
                    k.adaptation_tick(t_s)
                if t % pc == 0:
                    k.control_tick(state, t_s, cmd)
                    be.write_command(cmd, t)
                    task.update(be, t_s)
                    if self.log is not None:
                        self._log(t, state)
                    if self.on_tick is not None:
                        self.on_tick(self, t)
            # the next multiple of any loop period (as _next_event, without the generator)
            t = min((t // pe + 1) * pe, (t // pa + 1) * pa, (t // pc + 1) * pc)
        self.t_ns = t

    def _score_estimator(self) -> None:
        truth, est, errors = self.backend.palm_wrench_truth, self.kernel.wrench, self.force_errors
        sqrt = math.sqrt  # sqrt(v·v) is np.linalg.norm(v) bit for bit, without its wrapper
        for h in HANDS:
            f_true = truth(h)[:3]
            f_est = est[h][:3]
            if sqrt(f_true.dot(f_true)) < 0.5 and sqrt(f_est.dot(f_est)) < 0.5:
                continue  # hand in free space: nothing to score
            e = f_est - f_true
            errors.append(sqrt(e.dot(e)))

    def _log(self, t_ns: int, state) -> None:
        log_control_tick(self, t_ns, state)

    # -- a whole trial -------------------------------------------------------------------------------

    #: After a stage's motion ends, the time [s] the hand gets to settle before the task is asked
    #: for a revised stage (``task.revise(backend, t_s)``, when the task has one).
    revise_after_s: float = REVISE_AFTER_S

    def _submit(self, contract) -> None:
        self.kernel.submit(contract)
        if self.log is not None:
            from kpid.wire import encode

            self.log.write("/contract", self.t_ns, encode(contract))

    def run_trial(self, seed: int, progress: Callable[[float, dict], None] | None = None) -> TrialResult:
        """Settle and calibrate, apply the task's contract, run to success, failure or the time limit.

        A task with a ``revise(backend, t_s)`` method is asked for the next stage's contract
        ``revise_after_s`` after each stage's motion has ended without success (the paper's
        Verifier/Analyzer loop, scripted by the task); ``None`` ends the revisions."""
        k = self.kernel
        wall0 = time.perf_counter()
        k.begin_calibration()
        self.step_to(int(self.settle_s * NS))
        self._submit(self.task.contract(self.backend))
        t_limit = int((self.settle_s + self.task.duration_s) * NS)
        chunk = int(0.1 * NS)
        status = self.task.status(self.backend, self.t_ns * 1e-9)
        revise = getattr(self.task, "revise", None)
        t_done: int | None = None  # when the current stage's motion ended
        self.stages = 1
        while self.t_ns < t_limit:
            self.step_to(min(self.t_ns + chunk, t_limit))
            status = self.task.status(self.backend, self.t_ns * 1e-9)
            if progress is not None:
                progress(self.t_ns * 1e-9, {"progress": status.progress, **status.metrics})
            if status.success or status.failed:
                break
            if revise is not None and k.motion_done():
                if t_done is None:
                    t_done = self.t_ns
                elif self.t_ns - t_done >= int(self.revise_after_s * NS):
                    nxt = revise(self.backend, self.t_ns * 1e-9)
                    if nxt is None:
                        revise = None  # the task has no further stage: run out the clock
                    else:
                        self._submit(nxt)
                        self.stages += 1
                        t_done = None
        wall = time.perf_counter() - wall0
        sim = self.t_ns * 1e-9
        errs = np.asarray(self.force_errors) if self.force_errors else np.array([np.nan])
        reason = status.reason or ("time limit" if not status.success else "")
        return TrialResult(
            task=getattr(self.task, "name", ""),
            controller=self.controller,
            seed=seed,
            success=bool(status.success),
            progress=float(status.progress),
            reason=reason,
            sim_time_s=sim,
            wall_time_s=wall,
            realtime_factor=sim / wall if wall > 0 else math.inf,
            estimator_force_error_mean_n=float(np.mean(errs)),
            estimator_force_error_p95_n=float(np.percentile(errs, 95)),
            metrics={**status.metrics, "stages": self.stages},
            params=dict(self.task.params),
        )
