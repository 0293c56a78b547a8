"""box_transport: carry a carton from one table to another behind the robot (the paper's five stages).

Scene, randomisation, detector and commanders: :mod:`kpid.sim.tasks.box` (box_transport's table:
the light carton unless ``--param mass=...``). The paper: "pick up the box, turn 180°, squat
10 cm, and place it on the table", progress "over five stages", the full sequence with the Light
mass only.

Stages, each a contract sent by :class:`kpid.sim.stages.StageLoop` when the previous one ended
(both hands in every contract, the squeeze specs of the commander in every carrying stage):

1. **grasp**: the approach and the press of :class:`~kpid.sim.tasks.box.BoxCommander`;
2. **lift**: both hands up 10 cm in 2 s (the contract lasts 2.5 s);
3. **turn**: both hands hold (pelvis frame, so they turn with the body) for 7 s while the stand-in
   tracker turns the body 180° in place over 6 s (its feet step; starting 0.3 s into the stage);
4. **squat**: both hands hold for 3 s while the tracker lowers the pelvis 10 cm over 2 s;
5. **place**: both hands down until the carton, by a fresh observation of its lowest corner, sits
   2 cm into table B's top (2 s; contract 2.5 s), then **release**: palms to 8 cm outside the
   detected faces (along their normals, from the palms' observed positions) and 3 cm up (1.5 s;
   no specs). The release was first a move of 8 cm from each hand's reference; box_transport's
   first evaluation (seeds 0–19) showed that this left KPI-fixed's references inside the carton
   (the press puts them 10 cm inside the detected face) and its palms holding the carton above
   table B, so it was changed, for every controller, and the task re-run (README).

The body's motions are the tracker's (``backend.set_base_path``, as a whole-body tracker would
take a base command); the hands' references are in the pelvis frame, so they follow the body.

Status, five stages: grasped (both palms press the carton, > 2 N, when the lift is sent),
lifted (the carton fully clear of table A when the turn is sent), turned (the pelvis heading
within 15° of the start's + 180° when the squat is sent, the carton still clear of both tables
and held), squatted (the pelvis at least 8 cm below the stance when the place is sent, the carton
held), placed (the carton resting on table B: in contact with its top, every corner within
2 cm of it, the carton still — speed below 2 cm/s — and neither palm touching it, 0.5 s after
the release). Success = placed. Failed early: crushed, the carton on the floor or back on table A
after the lift, the robot fell, the simulation diverged. Trial limit 45 s.

Metrics: ``stages_completed``, ``lifted``, ``turned``, ``squatted``, ``placed``,
``squeeze_force_mean_n_left/right`` and ``squeeze_force_max_n`` (true normal forces while
carrying: from the lift to the release), ``slip_m`` (the largest palm displacement across its face
in the carton's frame while carrying), ``yaw_turned_deg``, ``pelvis_drop_m``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from kpid.sim.tasks.base import TaskStatus, trial_seed
from kpid.sim.tasks.box import CLEAR_M, TRANSPORT_PARAMS, BoxCommander, BoxParams, BoxScene
from kpid.sim.tasks.params import ParamTable

LIFT_M = 0.10
LIFT_S = 2.0
TURN_START_S = 0.3
TURN_S = 6.0
TURN_STAGE_S = 7.0
SQUAT_M = 0.10
SQUAT_S = 2.0
SQUAT_STAGE_S = 3.0
PLACE_INTO_M = 0.02
PLACE_S = 2.0
RELEASE_OUT_M = 0.08
RELEASE_UP_M = 0.03
RELEASE_S = 1.5
SETTLED_S = 0.5
DURATION_S = 45.0
N_STAGES = 5
GRASP_N = 2.0
TURN_TOL_RAD = math.radians(15.0)
SQUAT_MIN_M = 0.08
RESTING_TOL_M = 0.02
STILL_M_S = 0.02


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class BoxTransportInstance(BoxScene):
    """One box_transport trial (module docstring)."""

    duration_s: float = DURATION_S
    name = "box_transport"

    def __init__(self, p: BoxParams):
        super().__init__(p)
        self.cmd = BoxCommander(self, "box_transport")
        self._init_stages()

    def _init_stages(self) -> None:
        self.stage = 0
        self.grasped = self.lifted = self.turned = self.squatted = self.placed = False
        self.t_placed: float | None = None  # when the carton was first seen resting on table B
        self.t_release: float | None = None
        self.carrying = False
        self.lost = ""
        self.slip = 0.0
        self._palm0: dict[str, np.ndarray] = {}
        self._f_sum = np.zeros(2)
        self._f_n = 0
        self._f_max = 0.0
        self._pelvis_z0 = 0.0

    def setup(self, backend) -> None:
        super().setup(backend)
        self._init_stages()
        self._pelvis_z0 = float(self.pelvis_pos[2])

    # -- the body --------------------------------------------------------------------------------
    def _yaw(self, backend) -> float:
        R, _p = self.pelvis_frame(backend)
        return math.atan2(R[1, 0], R[0, 0])

    def _base_now(self, backend, t_s: float) -> tuple[np.ndarray, float]:
        """The tracker's commanded base pose now (position, yaw): where a new base path starts."""
        from kpid.backend.tracker import yaw_of_quat

        pos, quat = backend.tracker.path.pose(t_s)
        return np.asarray(pos, dtype=float).copy(), float(yaw_of_quat(quat))

    # -- stages ---------------------------------------------------------------------------------
    def contract(self, backend):
        self.stage = 1
        return self.cmd.approach(backend)

    def revise(self, backend, t_s: float):
        """The next stage once the previous contract has ended (None after the release)."""
        if self.crushed or self.lost:
            return None
        c, s = self.cmd, self.stage
        if s == 1:
            self.stage = 2
            return c.press(backend)
        if s == 2:
            self.grasped = bool(self.force.min() > GRASP_N)
            self.stage = 3
            self.carrying = True
            self._palm0 = self._palms_in_carton(backend)
            return c.lines("lift", (0.0, 0.0, LIFT_M), LIFT_S, LIFT_S + 0.5, f"Lift the carton {100 * LIFT_M:g} cm")
        if s == 3:
            self.lifted = self.clearance(backend, "a") > CLEAR_M and not self.on["a"]
            self.stage = 4
            pos, yaw = self._base_now(backend, t_s)
            t0 = t_s + TURN_START_S
            backend.set_base_path([(t_s, tuple(pos), yaw), (t0, tuple(pos), yaw), (t0 + TURN_S, tuple(pos), yaw + math.pi)])
            self._yaw_goal = _wrap(self.yaw0 + math.pi)
            return c.hold("turn", TURN_STAGE_S, "Hold the carton while the body turns 180° in place")
        if s == 4:
            self.turned = (abs(_wrap(self._yaw(backend) - self._yaw_goal)) < TURN_TOL_RAD and self._held_clear(backend))
            self.stage = 5
            pos, yaw = self._base_now(backend, t_s)
            low = pos - np.array([0.0, 0.0, SQUAT_M])
            backend.set_base_path([(t_s, tuple(pos), yaw), (t_s + SQUAT_S, tuple(low), yaw)])
            return c.hold("squat", SQUAT_STAGE_S, f"Hold the carton while the body squats {100 * SQUAT_M:g} cm")
        if s == 5:
            _R, p_pel = self.pelvis_frame(backend)
            self.squatted = (self._pelvis_z0 - float(p_pel[2]) >= SQUAT_MIN_M) and self._held_clear(backend)
            self.stage = 6
            down = self.clearance(backend, "b") + PLACE_INTO_M
            return c.lines("place", (0.0, 0.0, -down), PLACE_S, PLACE_S + 0.5, "Put the carton down on the table")
        if s == 6:
            self.stage = 7
            self.carrying = False
            self.t_release = float(t_s)
            return c.release(backend, "release", RELEASE_OUT_M, RELEASE_UP_M, RELEASE_S)
        return None

    def _held_clear(self, backend) -> bool:  # noqa: ARG002
        """Both palms press the carton and it touches neither table nor the floor."""
        return self.held() and not self.on["a"] and not self.on["b"] and not self.on["floor"]

    def _palms_in_carton(self, backend) -> dict[str, np.ndarray]:
        pos, R = self.carton_pose(backend)
        return {h: R.T @ (self.palm_pos(backend, h) - pos) for h in ("left", "right")}

    # -- per tick -------------------------------------------------------------------------------
    def update(self, backend, t_s: float) -> None:
        super().update(backend, t_s)
        if self.carrying:
            self._f_sum += self.force
            self._f_n += 1
            self._f_max = max(self._f_max, float(self.force.max()))
            now = self._palms_in_carton(backend)
            for h, p0 in self._palm0.items():
                dv = now[h] - p0
                dv[1] = 0.0
                self.slip = max(self.slip, float(np.linalg.norm(dv)))
        if self.stage >= 4 and not self.lost:
            if self.on["floor"]:
                self.lost = f"the carton fell to the floor at t={t_s:.3f} s"
            elif self.on["a"]:
                self.lost = f"the carton fell back onto table A at t={t_s:.3f} s"
        if (self.t_release is not None and not self.placed and t_s - self.t_release >= RELEASE_S + SETTLED_S
                and self._resting_on_b(backend)):
            self.placed = True
            self.t_placed = float(t_s)

    def _resting_on_b(self, backend) -> bool:
        ids = self._need()
        z = self.corners_z(backend)
        v = backend.mj_data.qvel[ids.free_v:ids.free_v + 3]
        return (self.on["b"] and float(np.abs(z.min() - self.table_top["b"])) < RESTING_TOL_M
                and float(z.max() - z.min()) < self.p.box_height_m + RESTING_TOL_M
                and float(np.linalg.norm(v)) < STILL_M_S and float(self.force.max()) < GRASP_N)

    # -- status ---------------------------------------------------------------------------------
    def status(self, backend, t_s: float) -> TaskStatus:
        self._need()
        stages = sum(int(x) for x in (self.grasped, self.lifted, self.turned, self.squatted, self.placed))
        success = self.placed and not self.crushed
        reason, failed = "", False
        if success:
            reason = f"the carton rests on the destination table (t={self.t_placed:.3f} s)"
        elif self.diverged(backend):
            failed, reason = True, "the simulation diverged"
        elif self.crushed:
            failed, reason = True, self.crushed
        elif self.lost:
            failed, reason = True, self.lost
        else:
            fell = self.robot_fell(backend)
            if fell:
                failed, reason = True, fell
            elif self.t_release is not None and t_s - self.t_release > RELEASE_S + SETTLED_S + 2.0:
                failed, reason = True, "released, but the carton is not resting on the destination table"
        _R, p_pel = self.pelvis_frame(backend)
        n = max(self._f_n, 1)
        metrics = {
            "stages_completed": stages,
            "grasped": bool(self.grasped),
            "lifted": bool(self.lifted),
            "turned": bool(self.turned),
            "squatted": bool(self.squatted),
            "placed": bool(self.placed),
            "slip_m": self.slip,
            "squeeze_force_mean_n_left": float(self._f_sum[0] / n) if self._f_n else None,
            "squeeze_force_mean_n_right": float(self._f_sum[1] / n) if self._f_n else None,
            "squeeze_force_max_n": self._f_max,
            "squeeze_force_n_left": float(self.force[0]),
            "squeeze_force_n_right": float(self.force[1]),
            "yaw_turned_deg": math.degrees(_wrap(self._yaw(backend) - self.yaw0)),
            "pelvis_drop_m": self._pelvis_z0 - float(p_pel[2]),
            "clearance_a_m": self.clearance(backend, "a"),
            "clearance_b_m": self.clearance(backend, "b"),
            "mass_kg": self.p.mass_kg,
        }
        return TaskStatus(progress=stages / N_STAGES, success=success, failed=failed, reason=reason, metrics=metrics)


class BoxTransportTask:
    """The box_transport task family (module docstring)."""

    name = "box_transport"

    def params(self) -> ParamTable:
        """The trial parameters (:data:`kpid.sim.tasks.box.TRANSPORT_PARAMS`)."""
        return TRANSPORT_PARAMS

    def instance(self, seed: int, overrides: Mapping | None = None) -> BoxTransportInstance:
        return BoxTransportInstance(BoxParams.draw(trial_seed(seed), TRANSPORT_PARAMS, overrides))
