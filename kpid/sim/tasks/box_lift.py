"""box_lift: lift a carton between both palms 15 cm in 3 s and hold it 3 s (the paper's lifting tests).

Scene, randomisation, detector and commanders: :mod:`kpid.sim.tasks.box`. The paper's stationary
lifting tests: light 0.85 kg, medium 1.85 kg, heavy 3 kg, the load at a far, middle or near
position; "the robot lifts for 3 s, then holds for 3 s; success requires the box to remain fully
clear of the table throughout the hold".

Stages (each sent by :class:`kpid.sim.stages.StageLoop` when the previous contract has ended):

1. **approach** (3 s): palm points 10 cm outside the detected faces (:meth:`BoxCommander.approach`);
2. **press** (contract 2.5 s): lines to 10 cm inside the faces in 1.5 s;
3. **lift and hold** (one contract of 6 s, so the squeeze is never dropped between them): both
   hands up 15 cm in 3 s (pelvis frame), then their hold at the top.

Status: stages completed of four — approached (both palm points within 5 cm of their pre-grasp points
when the approach ended), grasped (both palms pressing the carton, > 2 N, when the lift is sent),
lifted (fully clear of table A — every corner 2 mm above its top, no contact — 3 s after the lift
was sent), held (clear throughout the next 3 s). Success = held, not crushed (a fault ends a
trial as a failure in the lockstep). Failed early: crushed, dropped back onto the table during
the hold, the carton on the floor, the robot fell, the simulation diverged. Trial limit 25 s.

Metrics: ``lifted``, ``hold_clearance_min_m`` (lowest clearance over the hold window so far),
``slip_m`` (the largest displacement of a palm point across its face, in the carton's frame,
since the lift was sent), ``squeeze_force_mean_n_left/right`` and ``squeeze_force_max_n`` (the
palms' true normal forces on the carton over lift and hold), ``box_height_m`` (the carton's rise),
``stages_completed``.
"""

from __future__ import annotations

import numpy as np

from collections.abc import Mapping

from kpid.sim.tasks.base import TaskStatus, trial_seed
from kpid.sim.tasks.box import CLEAR_M, LIFT_PARAMS, PREGRASP_OUT_M, BoxCommander, BoxParams, BoxScene
from kpid.sim.tasks.params import ParamTable

LIFT_M = 0.15
LIFT_S = 3.0
HOLD_S = 3.0
DURATION_S = 25.0
N_STAGES = 4
APPROACH_TOL_M = 0.05
GRASP_N = 2.0


class BoxLiftInstance(BoxScene):
    """One box_lift trial (module docstring)."""

    duration_s: float = DURATION_S
    name = "box_lift"

    def __init__(self, p: BoxParams):
        super().__init__(p)
        self.cmd = BoxCommander(self, "box_lift")
        self._init_stages()

    def _init_stages(self) -> None:
        self.stage = 0  # contracts sent
        self.approached = self.grasped = self.lifted = False
        self.t_lift: float | None = None
        self.hold_min: float | None = None
        self.dropped = ""
        self.slip = 0.0
        self._palm0: dict[str, np.ndarray] = {}
        self._f_sum = np.zeros(2)
        self._f_n = 0
        self._f_max = 0.0
        self._success = False

    def setup(self, backend) -> None:
        super().setup(backend)
        self._init_stages()

    # -- stages ---------------------------------------------------------------------------------
    def contract(self, backend):
        self.stage = 1
        return self.cmd.approach(backend)

    def revise(self, backend, t_s: float):
        """The next stage once the previous contract has ended (None after the lift and hold)."""
        if self.crushed or self.dropped:
            return None
        if self.stage == 1:
            f = self.cmd.faces
            Rp, pp = self.pelvis_frame(backend)
            err = [np.linalg.norm(Rp.T @ (self.palm_pos(backend, h) - pp) - (f.centre[h] - PREGRASP_OUT_M * f.normal[h]))
                   for h in ("left", "right")]
            self.approached = max(err) < APPROACH_TOL_M
            self.stage = 2
            return self.cmd.press(backend)
        if self.stage == 2:
            self.grasped = bool(self.force.min() > GRASP_N)
            self.stage = 3
            self.t_lift = float(t_s)
            self._palm0 = self._palms_in_carton(backend)
            return self.cmd.lines("lift", (0.0, 0.0, LIFT_M), LIFT_S, LIFT_S + HOLD_S, f"Lift the carton {100 * LIFT_M:g} cm in "
                                  f"{LIFT_S:g} s and hold it {HOLD_S:g} s")
        return None

    def _palms_in_carton(self, backend) -> dict[str, np.ndarray]:
        pos, R = self.carton_pose(backend)
        return {h: R.T @ (self.palm_pos(backend, h) - pos) for h in ("left", "right")}

    # -- per tick -------------------------------------------------------------------------------
    def update(self, backend, t_s: float) -> None:
        super().update(backend, t_s)
        if self.t_lift is None or self._success:
            return
        t = t_s - self.t_lift
        self._f_sum += self.force
        self._f_n += 1
        self._f_max = max(self._f_max, float(self.force.max()))
        now = self._palms_in_carton(backend)
        for h, p0 in self._palm0.items():
            dv = now[h] - p0
            dv[1] = 0.0  # across the face: the slip is in the face plane
            self.slip = max(self.slip, float(np.linalg.norm(dv)))
        if t >= LIFT_S:
            clear = self.clearance(backend, "a")
            if not self.lifted and self.hold_min is None:
                self.lifted = clear > CLEAR_M and not self.on["a"]
            self.hold_min = clear if self.hold_min is None else min(self.hold_min, clear)
            if (clear <= CLEAR_M or self.on["a"]) and not self.dropped:
                self.dropped = (f"the carton was not clear of the table at t={t_s:.3f} s, {t - LIFT_S:.2f} s into the hold "
                                f"(lowest corner {1e3 * clear:.1f} mm above the top)")
            if t >= LIFT_S + HOLD_S and not self.dropped:
                self._success = True

    # -- status ---------------------------------------------------------------------------------
    def status(self, backend, t_s: float) -> TaskStatus:
        self._need()
        stages = int(self.approached) + int(self.grasped) + int(self.lifted) + int(self._success)
        reason, failed = "", False
        success = self._success and not self.crushed
        if success:
            reason = f"the carton was held clear of the table for {HOLD_S:g} s (to t={self.t_lift + LIFT_S + HOLD_S:.3f} s)"
        elif self.diverged(backend):
            failed, reason = True, "the simulation diverged"
        elif self.crushed:
            failed, reason = True, self.crushed
        elif self.dropped:
            failed, reason = True, ("not lifted: " if not self.lifted else "dropped: ") + self.dropped
        elif self.on["floor"]:
            failed, reason = True, f"the carton fell to the floor by t={t_s:.3f} s"
        else:
            fell = self.robot_fell(backend)
            if fell:
                failed, reason = True, fell
        pos, _R = self.carton_pose(backend)
        n = max(self._f_n, 1)
        metrics = {
            "stages_completed": stages,
            "lifted": bool(self.lifted),
            "hold_clearance_min_m": self.hold_min,
            "slip_m": self.slip,
            "squeeze_force_mean_n_left": float(self._f_sum[0] / n) if self._f_n else None,
            "squeeze_force_mean_n_right": float(self._f_sum[1] / n) if self._f_n else None,
            "squeeze_force_max_n": self._f_max,
            "squeeze_force_n_left": float(self.force[0]),
            "squeeze_force_n_right": float(self.force[1]),
            "box_height_m": float(pos[2] - self.carton_start[2]),
            "clearance_m": self.clearance(backend, "a"),
            "mass_kg": self.p.mass_kg,
        }
        return TaskStatus(progress=stages / N_STAGES, success=success, failed=failed, reason=reason, metrics=metrics)


class BoxLiftTask:
    """The box_lift task family: ``instance(seed, overrides)`` draws one trial (the mass and the
    load position too, unless fixed: ``instance(seed, {"mass": "heavy"})``)."""

    name = "box_lift"

    def params(self) -> ParamTable:
        """The trial parameters (:data:`kpid.sim.tasks.box.LIFT_PARAMS`)."""
        return LIFT_PARAMS

    def instance(self, seed: int, overrides: Mapping | None = None) -> BoxLiftInstance:
        return BoxLiftInstance(BoxParams.draw(trial_seed(seed), LIFT_PARAMS, overrides))
