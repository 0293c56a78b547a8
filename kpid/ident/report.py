"""How an identification is shown: the ``[estimator]`` TOML snippet and a JSON-ready dict.

The snippet holds only the identified keys (``efficiency_drive``, ``efficiency_back``,
``coulomb_nm``, ``viscous_nms_rad``, ``velocity_eps_rad_s``) with a comment naming the command
that produced them and the fit quality; paste it into a configuration's ``[estimator]`` table
(keys not in it keep their defaults). Numbers are rounded to 4 decimals.
"""

from __future__ import annotations

import math

import numpy as np

from kpid.ident.identify import Identification
from kpid.kernel.types import HANDS

__all__ = ["estimator_toml", "identification_dict", "IDENTIFIED_KEYS"]

IDENTIFIED_KEYS: tuple[str, ...] = ("efficiency_drive", "efficiency_back", "coulomb_nm", "viscous_nms_rad", "velocity_eps_rad_s")


def _r(x, nd: int = 4):
    if isinstance(x, dict):
        return {str(k): _r(v, nd) for k, v in x.items()}
    if isinstance(x, (np.ndarray, list, tuple)):
        return [_r(v, nd) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return round(float(x), nd) if math.isfinite(x) else None
    return x


def _toml_value(v) -> str:
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(f"{float(x):.4f}" for x in v) + "]"
    return f"{float(v):.4f}"


def estimator_toml(ident: Identification, command: str) -> str:
    """The ``[estimator]`` snippet (ends with a newline); ``command`` is quoted in its comment."""
    p = ident.params
    lines = [
        "[estimator]",
        f"# Identified by `{command}`",
        f"# {ident.seconds:.0f} s of excitation; fit on {ident.fit.n_samples} joint samples at |dq| >= "
        f"{ident.min_speed_rad_s} rad/s. Residual RMS with the previous -> these values:",
        f"# moving samples {ident.residual_before_nm:.4f} -> {ident.residual_after_nm:.4f} N·m, "
        f"all samples (standstill included) {ident.residual_all_before_nm:.4f} -> {ident.residual_all_after_nm:.4f} N·m.",
        "# Friction is per arm joint (shoulder pitch, roll, yaw, elbow, wrist roll, pitch, yaw), both arms averaged.",
    ]
    for key in IDENTIFIED_KEYS:
        lines.append(f"{key} = {_toml_value(getattr(p, key))}")
    return "\n".join(lines) + "\n"


def identification_dict(ident: Identification) -> dict:
    """Everything about an identification as JSON-ready values (rounded)."""
    f, pj = ident.fit, ident.per_joint
    return {
        "estimator": {k: _r(getattr(ident.params, k)) for k in IDENTIFIED_KEYS},
        "fit": {
            "a": _r(f.a, 5),
            "b": _r(f.b, 5),
            "efficiency_drive": _r(f.efficiency_drive, 5),
            "efficiency_back": _r(f.efficiency_back, 5),
            "efficiency_joints": _r(f.efficiency_joints),
            "coulomb_nm": _r(f.coulomb_nm),
            "viscous_nms_rad": _r(f.viscous_nms_rad),
            "offset_nm": _r(f.offset_nm),
            "residual_rms_nm": _r(f.residual_rms_nm),
            "residual_rms_total_nm": _r(f.residual_rms_total_nm, 5),
            "tau_model_rms_nm": _r(f.tau_model_rms_nm),
            "condition": _r(f.condition, 3),
            "n_samples": int(f.n_samples),
        },
        "residual_before_nm": _r(ident.residual_before_nm, 5),
        "residual_after_nm": _r(ident.residual_after_nm, 5),
        "residual_all_samples_before_nm": _r(ident.residual_all_before_nm, 5),
        "residual_all_samples_after_nm": _r(ident.residual_all_after_nm, 5),
        "per_joint_efficiency": {
            "efficiency_drive": {h: _r(pj.efficiency_drive[h]) for h in HANDS},
            "efficiency_back": {h: _r(pj.efficiency_back[h]) for h in HANDS},
            "residual_rms_total_nm": _r(pj.residual_rms_total_nm, 5),
        },
        "eps_scan": {f"{k:g}": _r(v, 5) for k, v in sorted(ident.eps_scan.items())},
        "seconds": _r(ident.seconds, 3),
        "n_records": int(ident.n_records),
        "tracking_rms_rad": _r(ident.tracking_rms_rad, 5),
        "min_speed_rad_s": _r(ident.min_speed_rad_s),
        "sim_seed": ident.sim_seed,
    }
