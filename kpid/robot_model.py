"""The robot model: Pinocchio kinematics and dynamics of the G1, in G1 motor order.

:class:`RobotModel` loads an MJCF (``.xml``) or URDF (``.urdf``) into Pinocchio with a free-flyer
root, finds the 29 G1 motor joints by name and the two palm frames, and offers what the kernel needs
per tick: palm poses, palm Jacobians, gravity torques, the mass matrix.

Conventions
-----------
- Pinocchio configuration ``q_pin`` (nq = 36 for the G1) is ``[x y z, qx qy qz qw, joints...]``:
  Pinocchio stores the free-flyer quaternion **xyzw**. MuJoCo's ``qpos`` stores it **wxyz**
  (``[x y z, qw qx qy qz, joints...]``). kpid's API takes and returns ``quat_wxyz`` and converts.
- Pinocchio velocity ``v_pin`` (nv = 35): base linear and angular velocity both in the *pelvis*
  frame, then joint rates. (MuJoCo's free-joint ``qvel`` has the linear part in the world frame.)
- Poses are in the model's world frame (the pelvis placed at the free-flyer pose in ``q_pin``);
  rotations map palm into world. Jacobians are ``LOCAL_WORLD_ALIGNED`` (the palm point's velocity
  and the palm's angular velocity, both in world axes), rows ``[linear; angular]``, over ``v_pin``.
- Gravity ``g(q)`` is the generalised torque that holds the robot still (Pinocchio's
  ``computeGeneralizedGravity``, equal to MuJoCo's ``qfrc_bias`` at zero velocity) [N, N·m].
- Motor-order arrays have 29 entries in G1 low-level order (:mod:`kpid.motor_order`).

Hot path: :meth:`RobotModel.kinematics` (or :meth:`RobotModel.update` followed by the ``*_cached``
getters) computes both palms' pose and Jacobian with one ``computeJointJacobians`` pass plus one
gravity pass.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Iterable, Mapping, Sequence

import numpy as np
import pinocchio as pin

from kpid.errors import ModelError
from kpid.kernel.types import HANDS, PalmKinematics
from kpid.motor_order import ARM_IDX, MOTOR_JOINT_NAMES, N_MOTORS
from kpid.palms import PalmFrame  # noqa: F401 - defined apart (light for kpid.config), re-exported here

__all__ = [
    "PalmFrame",
    "DEFAULT_PALMS",
    "Kinematics",
    "RobotModel",
    "default_model_path",
    "mujoco_motor_indices",
]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


#: kpid's palms: the ``left_palm``/``right_palm`` sites of kpid's MJCF, or, in models without them
#: (Menagerie's g1.xml, Unitree's URDF), frames 8 cm along x in the wrist yaw links (the same place).
DEFAULT_PALMS: Mapping[str, PalmFrame] = MappingProxyType(
    {
        "left": PalmFrame("left_palm", "left_wrist_yaw_link", (0.08, 0.0, 0.0)),
        "right": PalmFrame("right_palm", "right_wrist_yaw_link", (0.08, 0.0, 0.0)),
    }
)


def default_model_path() -> Path:
    """Path of kpid's own G1 MJCF (``kpid/models/g1.xml``, shipped as package data)."""
    return Path(__file__).resolve().parent / "models" / "g1.xml"


@dataclass
class Kinematics:
    """Both palms' kinematics and the gravity torque at one configuration (see :meth:`RobotModel.kinematics`)."""

    pos: dict[str, np.ndarray]  # hand -> (3,) palm position in world [m]
    rot: dict[str, np.ndarray]  # hand -> (3,3) palm -> world
    jac: dict[str, np.ndarray]  # hand -> (6, nv) LOCAL_WORLD_ALIGNED [lin; ang] over v_pin
    gravity: np.ndarray  # (nv,) generalised gravity torque [N, N·m]


def _quat_wxyz_to_xyzw(quat_wxyz: Sequence[float], out: np.ndarray) -> None:
    w, x, y, z = (float(c) for c in quat_wxyz)
    n = (w * w + x * x + y * y + z * z) ** 0.5
    if not n > 0.0:
        raise ModelError("base quaternion (wxyz) has no direction", tuple(quat_wxyz))
    out[0], out[1], out[2], out[3] = x / n, y / n, z / n, w / n


def _frame_choices(model: pin.Model) -> list[str]:
    skip = (pin.FrameType.JOINT,)
    return [f.name for f in model.frames if f.name != "universe" and f.type not in skip]


def _load_pinocchio(path: Path) -> pin.Model:
    suffix = path.suffix.lower()
    if suffix not in (".xml", ".urdf"):
        raise ModelError("a robot model must be an MJCF (.xml) or URDF (.urdf) file", str(path), (".xml", ".urdf"))
    if not path.is_file():
        raise ModelError("robot model file does not exist", str(path))
    try:
        if suffix == ".urdf":
            model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
        else:
            model = pin.buildModelFromMJCF(str(path))
            if model.njoints < 2 or model.joints[1].shortname() != "JointModelFreeFlyer":
                # a fixed-base MJCF: give it a free-flyer root like the URDF
                model = pin.buildModelFromMJCF(str(path), pin.JointModelFreeFlyer())
    except ModelError:
        raise
    except Exception as exc:  # pinocchio raises ValueError/RuntimeError/IOError with its own text
        raise ModelError(f"Pinocchio cannot load the robot model ({exc})", str(path)) from exc
    return model


class RobotModel:
    """Pinocchio model of the robot with the G1 motor map and the palm frames.

    Attributes (read-only by convention):
        model, data: ``pin.Model`` / ``pin.Data`` (free-flyer root; nq = 36, nv = 35 for the G1).
        path: the file the model came from (``None`` if built from a ``pin.Model``).
        motor_joint_names: the 29 joint names in G1 motor order.
        motor_q_idx, motor_v_idx: (29,) indices of each motor joint in ``q_pin`` / ``v_pin``.
        arm_motor_idx, arm_q_idx, arm_v_idx: hand -> (7,) motor / q_pin / v_pin indices of the arm.
        palms: hand -> the :class:`PalmFrame` used; palm_frame_id: hand -> Pinocchio frame id.
        torque_limit_motor, q_lower_motor, q_upper_motor: (29,) [N·m], [rad], [rad].
        armature_motor, frictionloss_motor: (29,) reflected rotor inertia [kg·m²] and dry friction [N·m]
            as the model states them (0 where the model has none, e.g. URDF armature).
    """

    def __init__(
        self,
        model: pin.Model,
        palms: Mapping[str, PalmFrame] | None = None,
        path: Path | None = None,
        motor_joint_names: Sequence[str] = MOTOR_JOINT_NAMES,
    ):
        if model.njoints < 2 or model.joints[1].shortname() != "JointModelFreeFlyer":
            raise ModelError("the robot model needs a free-flyer root joint", path and str(path))
        self.model = model
        self.path = path
        self.motor_joint_names: tuple[str, ...] = tuple(motor_joint_names)
        self.n_motors = len(self.motor_joint_names)

        missing = [n for n in self.motor_joint_names if not model.existJointName(n)]
        if missing:
            raise ModelError(
                f"the robot model lacks {len(missing)} of the {self.n_motors} G1 motor joints",
                missing,
                [model.names[i] for i in range(1, model.njoints)],
            )
        jids = [model.getJointId(n) for n in self.motor_joint_names]
        bad = [n for n, j in zip(self.motor_joint_names, jids) if model.nqs[j] != 1 or model.nvs[j] != 1]
        if bad:
            raise ModelError("G1 motor joints must be single-axis joints with one coordinate", bad)
        self.motor_q_idx = np.array([model.idx_qs[j] for j in jids], dtype=np.intp)
        self.motor_v_idx = np.array([model.idx_vs[j] for j in jids], dtype=np.intp)

        arm = ARM_IDX if self.n_motors == N_MOTORS else {}
        self.arm_motor_idx: dict[str, np.ndarray] = {h: np.array(arm[h], dtype=np.intp) for h in arm}
        self.arm_q_idx = {h: self.motor_q_idx[i] for h, i in self.arm_motor_idx.items()}
        self.arm_v_idx = {h: self.motor_v_idx[i] for h, i in self.arm_motor_idx.items()}

        self.torque_limit_motor = np.array(model.effortLimit[self.motor_v_idx], dtype=float)
        self.q_lower_motor = np.array(model.lowerPositionLimit[self.motor_q_idx], dtype=float)
        self.q_upper_motor = np.array(model.upperPositionLimit[self.motor_q_idx], dtype=float)
        self.armature_motor = np.array(model.armature[self.motor_v_idx], dtype=float)
        self.frictionloss_motor = np.array(model.friction[self.motor_v_idx], dtype=float)

        given = dict(palms or {})
        unknown = [h for h in given if h not in HANDS]
        if unknown:
            raise ModelError("palm frames are given per hand", unknown, HANDS)
        self.palms: dict[str, PalmFrame] = {h: given.get(h, DEFAULT_PALMS[h]) for h in HANDS}
        self.palm_frame_id: dict[str, int] = {h: self._resolve_palm(h, self.palms[h]) for h in HANDS}

        self.data = model.createData()
        self._dyn = model.createData()  # gravity / mass matrix, so cached kinematics in `data` stay valid
        self._q0 = pin.neutral(model)
        self._v0 = np.zeros(model.nv)
        self._cached = False
        self._lin_world = np.zeros(3)

    # ------------------------------------------------------------------ loading

    @classmethod
    def load(cls, path: str | Path | None = None, palms: Mapping[str, PalmFrame] | None = None) -> "RobotModel":
        """Load an MJCF (``.xml``) or URDF (``.urdf``); ``None`` loads kpid's own G1 MJCF.

        MJCF: the free-flyer comes from the model's ``<freejoint>`` (one is added if it has none).
        URDF: a ``JointModelFreeFlyer`` root is added. ``palms`` maps hand -> :class:`PalmFrame`
        (missing hands use :data:`DEFAULT_PALMS`). Raises :class:`ModelError` for a missing file, a
        suffix other than .xml/.urdf, a model Pinocchio rejects, missing motor joints or palm frames.
        """
        p = default_model_path() if path is None else Path(path).expanduser()
        return cls(_load_pinocchio(p), palms=palms, path=p)

    @classmethod
    def from_config(cls, cfg) -> "RobotModel":
        """The model a :class:`kpid.config.Config` names, with its palm frames."""
        return cls.load(str(cfg.model_path()), palms=dict(cfg.model.palms))

    def _resolve_palm(self, hand: str, pf: PalmFrame) -> int:
        model = self.model
        if model.existFrame(pf.name):
            return int(model.getFrameId(pf.name))
        if not pf.parent:
            raise ModelError(
                f"the {hand} palm frame is not in the robot model and no parent body is given to add it",
                pf.name,
                _frame_choices(model),
            )
        if model.existFrame(pf.parent, pin.FrameType.BODY):
            parent_id = model.getFrameId(pf.parent, pin.FrameType.BODY)
        elif model.existFrame(pf.parent):
            parent_id = model.getFrameId(pf.parent)
        else:
            raise ModelError(
                f"the parent body of the {hand} palm frame {pf.name!r} is not in the robot model",
                pf.parent,
                [f.name for f in model.frames if f.type == pin.FrameType.BODY],
            )
        parent = model.frames[parent_id]
        placement = parent.placement * pin.SE3(np.eye(3), np.asarray(pf.pos, dtype=float))
        frame = pin.Frame(pf.name, parent.parentJoint, parent_id, placement, pin.FrameType.OP_FRAME)
        return int(model.addFrame(frame))

    # ------------------------------------------------------------------ configuration mapping

    def q_pin(
        self,
        q_motor: np.ndarray,
        base_quat_wxyz: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
        base_pos: Sequence[float] = (0.0, 0.0, 0.0),
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Full Pinocchio configuration (nq,) from 29 motor positions [rad] and the pelvis pose.

        ``base_quat_wxyz`` is the pelvis orientation (pelvis -> world, w first; normalised here),
        ``base_pos`` the pelvis position [m]. Joints that are not G1 motors stay at neutral.
        """
        q = self._q0.copy() if out is None else out
        q[0:3] = base_pos
        _quat_wxyz_to_xyzw(base_quat_wxyz, q[3:7])
        q[self.motor_q_idx] = q_motor
        return q

    def v_pin(self, dq_motor: np.ndarray, base_twist_local: Sequence[float] | None = None) -> np.ndarray:
        """Full Pinocchio velocity (nv,) from 29 motor rates [rad/s].

        ``base_twist_local``: optional pelvis twist ``[v, ω]`` in the pelvis frame [m/s, rad/s];
        zero by default (the kernel's world moves with the pelvis).
        """
        v = self._v0.copy()
        if base_twist_local is not None:
            v[0:6] = base_twist_local
        v[self.motor_v_idx] = dq_motor
        return v

    def q_motor(self, q_pin: np.ndarray) -> np.ndarray:
        """The 29 motor positions [rad] in a Pinocchio configuration."""
        return q_pin[self.motor_q_idx]

    def dq_motor(self, v_pin: np.ndarray) -> np.ndarray:
        """The 29 motor rates [rad/s] in a Pinocchio velocity."""
        return v_pin[self.motor_v_idx]

    @staticmethod
    def base_quat_wxyz(q_pin: np.ndarray) -> np.ndarray:
        """The pelvis orientation in ``q_pin`` as a wxyz quaternion."""
        x, y, z, w = q_pin[3:7]
        return np.array([w, x, y, z])

    def q_pin_from_mujoco_qpos(self, qpos: np.ndarray, qpos_adr: np.ndarray | None = None) -> np.ndarray:
        """Pinocchio configuration from a MuJoCo ``qpos`` whose free joint comes first.

        MuJoCo ``qpos[0:7]`` is ``[x y z qw qx qy qz]``. ``qpos_adr`` are the motor joints' qpos
        addresses (from :func:`mujoco_motor_indices`); by default ``qpos[7:36]`` in motor order,
        which holds for kpid's G1 MJCF and Menagerie's.
        """
        motors = qpos[7 : 7 + self.n_motors] if qpos_adr is None else qpos[qpos_adr]
        return self.q_pin(motors, qpos[3:7], qpos[0:3])

    def v_pin_from_mujoco_qvel(
        self, qvel: np.ndarray, qpos: np.ndarray, dof_adr: np.ndarray | None = None
    ) -> np.ndarray:
        """Pinocchio velocity from MuJoCo ``qvel`` (free joint first) and ``qpos`` (for the base attitude).

        MuJoCo's free-joint linear velocity is in world axes, Pinocchio's in pelvis axes; the angular
        velocity is in pelvis axes in both. ``dof_adr`` as in :func:`mujoco_motor_indices`; by default
        ``qvel[6:35]`` in motor order.
        """
        w, x, y, z = qpos[3:7]
        rot = pin.Quaternion(float(w), float(x), float(y), float(z)).normalized().toRotationMatrix()
        motors = qvel[6 : 6 + self.n_motors] if dof_adr is None else qvel[dof_adr]
        v = self.v_pin(motors)
        v[0:3] = rot.T @ qvel[0:3]
        v[3:6] = qvel[3:6]
        return v

    def mujoco_motor_indices(self, mj_model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:func:`mujoco_motor_indices` for this model's motor joint names."""
        return mujoco_motor_indices(mj_model, self.motor_joint_names)

    # ------------------------------------------------------------------ kinematics and dynamics

    def palm_pose(self, q_pin: np.ndarray, hand: str) -> tuple[np.ndarray, np.ndarray]:
        """Palm position (3,) [m] and rotation (3,3) palm -> world at ``q_pin``."""
        fid = self.palm_frame_id[hand]
        pin.forwardKinematics(self.model, self.data, q_pin)
        pose = pin.updateFramePlacement(self.model, self.data, fid)
        self._cached = False
        return pose.translation.copy(), pose.rotation.copy()

    def palm_jacobian(self, q_pin: np.ndarray, hand: str) -> np.ndarray:
        """Palm Jacobian (6, nv), LOCAL_WORLD_ALIGNED, rows [linear; angular], over ``v_pin``."""
        self._cached = False
        return pin.computeFrameJacobian(self.model, self.data, q_pin, self.palm_frame_id[hand], _LWA)

    def gravity(self, q_pin: np.ndarray) -> np.ndarray:
        """Generalised gravity torque g(q) (nv,) [N, N·m]: the torque that holds the robot still."""
        return pin.computeGeneralizedGravity(self.model, self._dyn, q_pin).copy()

    def mass_matrix(self, q_pin: np.ndarray) -> np.ndarray:
        """Joint-space mass matrix M(q) (nv, nv), symmetric, including the joints' armature."""
        pin.crba(self.model, self._dyn, q_pin)
        m = self._dyn.M
        return np.triu(m) + np.triu(m, 1).T

    def update(self, q_pin: np.ndarray) -> None:
        """One kinematics pass at ``q_pin`` (joint placements, Jacobians, palm frames) for the ``*_cached`` getters."""
        pin.computeJointJacobians(self.model, self.data, q_pin)
        for fid in self.palm_frame_id.values():
            pin.updateFramePlacement(self.model, self.data, fid)
        self._cached = True

    def _check_cached(self) -> None:
        if not self._cached:
            raise ModelError("call RobotModel.update(q_pin) before the cached kinematics getters")

    def palm_pose_cached(self, hand: str) -> tuple[np.ndarray, np.ndarray]:
        """Palm pose at the configuration of the last :meth:`update` (copies)."""
        self._check_cached()
        pose = self.data.oMf[self.palm_frame_id[hand]]
        return pose.translation.copy(), pose.rotation.copy()

    def palm_jacobian_cached(self, hand: str) -> np.ndarray:
        """Palm Jacobian (6, nv) LOCAL_WORLD_ALIGNED at the configuration of the last :meth:`update`."""
        self._check_cached()
        return pin.getFrameJacobian(self.model, self.data, self.palm_frame_id[hand], _LWA)

    def kinematics(self, q_pin: np.ndarray) -> Kinematics:
        """Both palms' pose and Jacobian and the gravity torque at ``q_pin``, in one call."""
        self.update(q_pin)
        pos, rot, jac = {}, {}, {}
        for hand in HANDS:
            pos[hand], rot[hand] = self.palm_pose_cached(hand)
            jac[hand] = self.palm_jacobian_cached(hand)
        return Kinematics(pos, rot, jac, self.gravity(q_pin))

    def palm_kinematics(
        self,
        q_motor: np.ndarray,
        dq_motor: np.ndarray,
        base_quat_wxyz: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
    ) -> dict[str, PalmKinematics]:
        """Per-hand :class:`~kpid.kernel.types.PalmKinematics` from motor-order measurements.

        The pelvis is at the world origin with attitude ``base_quat_wxyz`` and at rest. ``jac`` and
        ``gravity`` are restricted to the hand's 7 arm joints; ``twist`` is the full palm twist
        ``J v`` (it includes waist motion).
        """
        q = self.q_pin(q_motor, base_quat_wxyz)
        v = self.v_pin(dq_motor)
        k = self.kinematics(q)
        out = {}
        for hand in HANDS:
            i_m, i_v = self.arm_motor_idx[hand], self.arm_v_idx[hand]
            j = k.jac[hand]
            out[hand] = PalmKinematics(
                pos=k.pos[hand],
                rot=k.rot[hand],
                jac=j[:, i_v],
                q=np.array(q_motor[i_m], dtype=float),
                dq=np.array(dq_motor[i_m], dtype=float),
                gravity=k.gravity[i_v],
                twist=j @ v,
            )
        return out

    @property
    def total_mass(self) -> float:
        """Sum of the bodies' masses [kg]."""
        return float(sum(inertia.mass for inertia in self.model.inertias))


def mujoco_motor_indices(
    mj_model, joint_names: Iterable[str] = MOTOR_JOINT_NAMES
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Map the G1 motors onto a MuJoCo ``MjModel`` by joint name.

    Returns ``(qpos_adr, dof_adr, actuator_id)``, each (29,) int in motor order: the joint's address
    in ``qpos`` and ``qvel``, and the id of the first actuator driving that joint directly (``-1`` if
    none). Raises :class:`ModelError` listing the joint names the MuJoCo model lacks.
    """
    import mujoco

    names = tuple(joint_names)
    jids = [mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
    missing = [n for n, j in zip(names, jids) if j < 0]
    if missing:
        present = [mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_JOINT, j) or "" for j in range(mj_model.njnt)]
        raise ModelError(f"the MuJoCo model lacks {len(missing)} of the G1 motor joints", missing, present)
    act_of_joint: dict[int, int] = {}
    for a in range(mj_model.nu):
        if mj_model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
            act_of_joint.setdefault(int(mj_model.actuator_trnid[a, 0]), a)
    qpos_adr = np.array([mj_model.jnt_qposadr[j] for j in jids], dtype=np.intp)
    dof_adr = np.array([mj_model.jnt_dofadr[j] for j in jids], dtype=np.intp)
    act = np.array([act_of_joint.get(j, -1) for j in jids], dtype=np.intp)
    return qpos_adr, dof_adr, act
