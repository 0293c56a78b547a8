"""The parameter bounds the θ figure draws: the stiffness bounds of the run's configuration.

A daemon log names its configuration file (metadata ``kpid.run``/``config``); when that file is
still readable its ``[impedance]`` bounds are drawn, else those of the default configuration
(``configs/sim.toml``), and the figure says which. ρ is always in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class ThetaBounds:
    trans_n_m: tuple[float, float]
    rot_nm_rad: tuple[float, float]
    soft_trans_n_m: float
    soft_rot_nm_rad: float
    source: str  # the configuration file the bounds come from
    rho: tuple[float, float] = (0.0, 1.0)


def theta_bounds(metadata: dict) -> ThetaBounds:
    from kpid.config import load_config
    from kpid.errors import KpidError

    named = (metadata.get("kpid.run") or {}).get("config") or ""
    cfg = None
    if named and Path(named).is_file():
        try:
            cfg = load_config(named)
        except KpidError:
            cfg = None
    if cfg is None:
        cfg = load_config()
    imp = cfg.impedance
    return ThetaBounds(trans_n_m=tuple(imp.kp_trans_bounds_n_m), rot_nm_rad=tuple(imp.kp_rot_bounds_nm_rad),
                       soft_trans_n_m=float(imp.kp_soft_trans_n_m), soft_rot_nm_rad=float(imp.kp_soft_rot_nm_rad),
                       source=Path(cfg.source).name)
