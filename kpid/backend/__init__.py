"""Backends: the robot as kpid's loops see it (LowState out, LowCmd in).

- :mod:`kpid.backend.lowlevel`: :class:`LowState`, :class:`LowCmd` (29 motors, G1 motor order).
- :mod:`kpid.backend.base`: the :class:`Backend` protocol and :class:`BackendError`.
- :mod:`kpid.backend.mujoco_backend`: the simulated G1 (:class:`MujocoBackend`, :class:`SimParams`).

Everything but :class:`SimParams` is imported on first use, so that reading a configuration loads
neither numpy's message types nor MuJoCo.
"""

from kpid.backend.params import SimParams

__all__ = [
    "Backend",
    "BackendError",
    "LowCmd",
    "LowState",
    "MODE_MACHINE_G1_29DOF",
    "N_MOTORS",
    "SimParams",
    "MujocoBackend",
]


#: names imported on first use (the message types need numpy, MuJoCo is heavy): reading a
#: configuration (``SimParams``) loads neither
_LAZY = {"Backend": "kpid.backend.base", "BackendError": "kpid.backend.base", "LowCmd": "kpid.backend.lowlevel",
         "LowState": "kpid.backend.lowlevel", "MODE_MACHINE_G1_29DOF": "kpid.backend.lowlevel",
         "N_MOTORS": "kpid.backend.lowlevel", "MujocoBackend": "kpid.backend.mujoco_backend"}


def __getattr__(name: str):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(mod), name)
    globals()[name] = value
    return value
