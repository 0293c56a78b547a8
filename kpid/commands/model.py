"""``kpid model``: load a robot model into Pinocchio and MuJoCo and print its figures.

It checks what the kernel relies on — the 29 G1 motors, the palm frames, MuJoCo and
Pinocchio agreeing on the palms — and times a short simulated stand, so a user can see
at a glance that a model (kpid's own or one given with ``--model``) is usable.

The stand is timed the same way for every model, so two models' figures compare: the physics
step is the simulator's (``[sim] physics_hz``, 0.5 ms), whatever timestep the file gives, and
the step count is ``--seconds`` × that rate. A URDF is simulated too: MuJoCo reads it with its
mesh geometry left out (a URDF names mesh files beside it, which a copy of the file alone does
not have; the stand line says how many) and a free joint on its root link; when MuJoCo cannot
read a model at all the stand line says why instead of being left out.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from kpid.config import load_config
from kpid.kernel.types import HANDS


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("model", help="load the robot model, check palms and motors, print its figures")
    p.add_argument("--config", help="configuration TOML (default: the embedded MuJoCo G1, configs/sim.toml)")
    p.add_argument("--model", help="an MJCF (.xml) or URDF (.urdf) to load instead of the config's model")
    p.add_argument("--seconds", type=float, default=2.0, help="simulated stand duration [s] (default 2; 0 = no stand)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.set_defaults(run=run)


def _urdf_spec(model_path: str):
    """MuJoCo's spec of a URDF without its mesh geometry, with a free joint on the root link.
    Returns (spec, meshes left out)."""
    import xml.etree.ElementTree as ET

    import mujoco

    root = ET.parse(model_path).getroot()
    dropped = 0
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for el in list(link.findall(tag)):
                if el.find("geometry/mesh") is not None:
                    link.remove(el)
                    dropped += 1
    mj = root.find("mujoco")
    if mj is None:
        mj = ET.SubElement(root, "mujoco")
    comp = mj.find("compiler")
    if comp is None:
        comp = ET.SubElement(mj, "compiler")
    comp.attrib.pop("meshdir", None)
    comp.set("discardvisual", "true")
    spec = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    _armature_from_kpid_g1(spec)
    roots = list(spec.worldbody.bodies)
    for body in roots:
        if not body.joints:
            body.add_freejoint()  # a URDF's root is fixed to the world; the G1 floats (held by the harness)
    m = spec.compile()  # a URDF's root sits at the origin: lift it so that its lowest geometry is on the floor
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    low = min((d.geom_xpos[g][2] - m.geom_rbound[g] for g in range(m.ngeom)), default=0.0)
    for body in roots:
        body.pos = [body.pos[0], body.pos[1], body.pos[2] - low]
    return spec, dropped


def _armature_from_kpid_g1(spec) -> None:
    """A URDF carries no rotor inertia (MuJoCo's armature): without it the wrists' tiny link inertias
    make a PD stand at 0.5 ms unstable. The joints kpid's own G1 names get its armature."""
    import mujoco

    from kpid.robot_model import default_model_path

    ref = mujoco.MjModel.from_xml_path(str(default_model_path()))
    arm = {ref.joint(j).name: float(ref.dof_armature[ref.jnt_dofadr[j]]) for j in range(ref.njnt)}
    for j in spec.joints:
        if j.name in arm and not j.armature:
            j.armature = arm[j.name]


def _stand(model_path: str, seconds: float, physics_hz: float = 2000.0) -> dict:
    """Simulate the robot on a floor, pelvis in a harness (a weld), joints held by PD at the initial
    pose, at the simulator's physics step; time mj_step. ``{"error": ...}`` when MuJoCo cannot read it."""
    import mujoco

    from kpid.robot_model import mujoco_motor_indices

    dropped = None
    try:
        if model_path.lower().endswith(".urdf"):
            spec, dropped = _urdf_spec(model_path)
        else:
            spec = mujoco.MjSpec.from_file(model_path)
    except Exception as exc:  # noqa: BLE001 - a model MuJoCo cannot read: say so
        return {"error": f"MuJoCo cannot read it: {exc}"}
    floor = spec.worldbody.add_geom()
    floor.name, floor.type, floor.size = "kpid_floor", mujoco.mjtGeom.mjGEOM_PLANE, [5.0, 5.0, 0.1]
    floor.contype, floor.conaffinity = 1, 3
    harness = spec.add_equality()  # weld the pelvis where it starts: a harness, not balance
    harness.type, harness.objtype, harness.name1 = mujoco.mjtEq.mjEQ_WELD, mujoco.mjtObj.mjOBJ_BODY, "pelvis"
    harness.solref = [0.02, 1.0]
    try:
        m = spec.compile()
        m.opt.timestep = 1.0 / physics_hz  # the same step for every model: comparable timings
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        qadr, dadr, act = mujoco_motor_indices(m)
    except Exception as exc:  # noqa: BLE001
        return {"error": f"MuJoCo cannot simulate it: {exc}"}
    q0 = d.qpos[qadr].copy()
    steps = max(1, int(round(seconds * physics_hz)))
    kp, kd = 150.0, 4.0
    t0 = time.perf_counter_ns()
    for _ in range(steps):
        tau = kp * (q0 - d.qpos[qadr]) - kd * d.qvel[dadr]
        if (act >= 0).all():
            d.ctrl[act] = tau
        else:
            d.qfrc_applied[dadr] = tau
        mujoco.mj_step(m, d)
    wall = (time.perf_counter_ns() - t0) * 1e-9
    unstable = int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
    return {
        "unstable": unstable,  # times MuJoCo found non-finite accelerations and reset the state
        "timestep_s": m.opt.timestep,
        "steps": steps,
        "step_us_mean": wall / steps * 1e6,
        "realtime_factor": seconds / wall if wall > 0 else float("inf"),
        "pelvis_height_m": float(d.qpos[2]),
        "ncon": int(d.ncon),
        "meshes_left_out": dropped,
    }


def run(args: argparse.Namespace) -> int:
    from kpid.robot_model import RobotModel

    cfg = load_config(args.config)
    path = args.model or str(cfg.model_path())
    t0 = time.perf_counter()
    rm = RobotModel.load(path, palms=dict(cfg.model.palms))
    load_s = time.perf_counter() - t0
    q = rm.q_pin(np.zeros(29))
    mass = float(sum(inert.mass for inert in rm.model.inertias))
    palms = {}
    for hand in HANDS:
        pos, rot = rm.palm_pose(q, hand)
        palms[hand] = {"frame": cfg.model.palms[hand].name, "pos_m": [round(float(x), 4) for x in pos]}
    out = {
        "model": str(path),
        "nq": rm.model.nq,
        "nv": rm.model.nv,
        "motors": len(rm.motor_joint_names),
        "mass_kg": round(mass, 4),
        "load_s": round(load_s, 3),
        "palms_at_zero_pose": palms,
        "arm_torque_limits_nm": {h: [float(x) for x in rm.torque_limit_motor[rm.arm_motor_idx[h]]] for h in HANDS},
    }
    if args.seconds > 0:
        out["stand"] = _stand(path, args.seconds, cfg.sim.physics_hz)
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"model       {out['model']}")
    print(f"dof         nq={out['nq']} nv={out['nv']}, {out['motors']} G1 motors, mass {out['mass_kg']} kg (loaded in {out['load_s']} s)")
    for hand, p in palms.items():
        print(f"{hand:<5} palm  {p['frame']} at {p['pos_m']} m (pelvis frame, zero pose)")
    if "stand" in out:
        s = out["stand"]
        if "error" in s:
            print(f"held stand  not simulated: {s['error']}")
        else:
            note = f" (URDF: {s['meshes_left_out']} mesh geometries left out)" if s.get("meshes_left_out") is not None else ""
            if s.get("unstable"):
                note += f"; UNSTABLE: MuJoCo reset the simulation {s['unstable']} times"
            print(
                f"held stand  {s['steps']} steps of {s['timestep_s'] * 1e3:.2f} ms: {s['step_us_mean']:.1f} µs/step, "
                f"{s['realtime_factor']:.1f}x real time, pelvis at {s['pelvis_height_m']:.3f} m, {s['ncon']} contacts{note}"
            )
    return 0
