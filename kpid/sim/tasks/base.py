"""What a simulated evaluation task is: the interface the lockstep runtime calls.

A :class:`Task` draws a :class:`TaskInstance` from a seed (the randomised trial parameters,
deterministic per seed). Its parameters are declared once as a
:class:`kpid.sim.tasks.params.ParamTable` (``Task.params()``: name, unit, kind, published
range or choices, doc, in draw order), which also draws them: ``Task.instance(seed, overrides)``
fixes (``{"load_mass_kg": 40.0}``) or re-ranges (``{"centre_error_m": "0.06:0.08"}``) some of
them without moving the others' draws, so a held-out condition is one ``--param`` away
(``kpid eval TASK --param NAME=VALUE``, ``--list-params``; ``kpid run --demo TASK --param ...``).
A new task: declare ``PARAMS = ParamTable(name, (uniform(...), signed(...), ...))`` in its
module, draw with ``PARAMS.draw(rng, overrides)`` from its own seeded generator, return
``PARAMS`` from ``params()``, and report the drawn values in ``TaskInstance.params``.

The runtime then, per trial:

1. builds ``MujocoBackend(scene=inst.scene_path)`` and resets it with
   ``q_motor_init=inst.initial_q_motor()``;
2. calls ``inst.setup(backend)`` (edits the model and data for this trial, places the objects
   relative to the robot's actual pose, activates grasp attachments);
3. submits ``inst.contract(backend)`` (the commander's contract, with the trial's estimation errors);
4. runs at 500 Hz: ``backend.advance(t)``, controller, ``inst.update(backend, t_s)`` (resistance,
   grasp-break checks), ``inst.status(backend, t_s)`` until ``status.success``, ``status.failed`` or
   ``inst.duration_s`` of simulated time;
5. optionally, when the contract's motion has ended without success, asks ``inst.revise(backend, t_s)``
   for the next stage's contract (the paper's Verifier/Analyzer revising the remaining motion from
   fresh observations; a task without ``revise`` runs one stage).

Times are simulated seconds (float), never clock reads. Tasks are deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from kpid.errors import KpidError


#: After a stage's motion has ended short of the goal, how long [s] the hand settles before the
#: task is asked for the next stage (``revise``), in the lockstep and in the daemon's demo alike.
REVISE_AFTER_S = 0.5


class TaskError(KpidError):
    """A task cannot run as asked (bad parameters, wrong call order, a robot state it cannot use)."""

    def __init__(self, reason: str, value: Any = None):
        self.reason = reason
        self.value = value
        super().__init__(reason if value is None else f"{reason}: {value!r}")


def trial_seed(seed) -> int:
    """A task's trial seed as an ``int``; a bool, a non-integer or a negative number is a
    :class:`TaskError` carrying the value (every task's ``instance`` reads its seed through this)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise TaskError("seed must be a non-negative integer", seed)
    return int(seed)


class UnknownTaskError(TaskError):
    """No task of that name; ``choices`` lists the registered names."""

    def __init__(self, name: str, choices: tuple[str, ...]):
        self.choices = tuple(choices)
        super().__init__(f"unknown task (choices: {', '.join(self.choices)})", name)


@dataclass
class TaskStatus:
    """Where a trial stands at one instant.

    ``progress`` is in [0, 1] (the paper's stage fraction); ``success`` and ``failed`` are terminal
    (never both); ``reason`` is "" or a short text saying why it failed or succeeded; ``metrics`` holds
    task-specific numbers (JSON-able floats, ints, bools), named with their units.
    """

    progress: float
    success: bool
    failed: bool
    reason: str = ""
    metrics: dict = field(default_factory=dict)

    @property
    def done(self) -> bool:
        return self.success or self.failed


@runtime_checkable
class TaskInstance(Protocol):
    """One randomised trial of a task."""

    params: dict
    """The trial's parameters (JSON-able), reported with each trial: every entry of the task's
    table with the value used (drawn, or as an override fixed it), plus e.g. ``seed``."""
    scene_path: Path
    """Scene MJCF for :mod:`kpid.backend.compose` (attached into kpid's robot)."""
    duration_s: float
    """Trial time limit [simulated s]."""

    def initial_q_motor(self) -> np.ndarray:
        """(29,) starting joint posture in G1 motor order [rad]."""
        ...

    def setup(self, backend) -> None:
        """After backend construction and reset: randomise the model, place objects, attach grasps."""
        ...

    def contract(self, backend):
        """The nominal :class:`kpid.wire.Contract` for this trial (positions in the pelvis frame)."""
        ...

    def update(self, backend, t_s: float) -> None:
        """Called at 500 Hz between ``backend.advance`` calls: resistance, grasp checks, bookkeeping."""
        ...

    def status(self, backend, t_s: float) -> TaskStatus:
        ...


@runtime_checkable
class Task(Protocol):
    """A task family; ``instance(seed)`` draws one trial, deterministically from the seed."""

    name: str

    def params(self):
        """The trial parameters: a :class:`kpid.sim.tasks.params.ParamTable` (draw order)."""
        ...

    def instance(self, seed: int, overrides=None) -> TaskInstance:
        """Seed ``seed``'s trial. ``overrides``: {parameter name: value} (a number, ``"LO:HI"``, a
        2-tuple, ``"±LO:HI"``, a choice's string; see :mod:`kpid.sim.tasks.params`); every parameter
        is still drawn in order, then the overrides replace or re-range theirs, so the others keep
        their values for the seed. A bad override raises
        :class:`kpid.sim.tasks.params.ParamError` (a :class:`TaskError`) before anything is built."""
        ...
