"""Staleness on the simulated robot: judged on the simulator's own clock (pure logic, no I/O).

On the real G1 a LowState that stops arriving, or a loop that stops beating, means the robot is
going on without its controller: the daemon faults after ``[safety] stale_state_s`` /
``stale_loop_s`` of wall-clock time. The simulated robot is different: its physics does not move
while its process is not running. A busy machine that starves the simulator for 200 ms gives a
simulator 200 ms behind real time, not a robot that was out of control for 200 ms. So with
``backend = "mujoco"`` the daemon

- judges the age of a LowState on the simulator's clock (how far the simulation has run past
  the state's sample: a state lost while the simulator runs still faults, a paused simulator
  does not) — :func:`state_age_ns`;
- makes the simulator wait for the kernel's loops (:class:`BeatWatch`, ``[sim]
  wait_for_loops_s``): while the impedance, estimator or adaptation process has not beaten for
  its period plus that long of simulated time, the physics holds, so the robot never runs on
  without its controller;
- judges a loop process silent when the simulator has run ``stale_loop_s`` past its last beat,
  or when it has not beaten for ``[sim] hung_s`` of wall-clock time (a hung process, not a slow
  one; the simulator's own process is judged on that alone) — :func:`silent_reason`;
- reports the simulator's lag behind real time (status, the progress line, the run's summary).

With ``backend = "g1"`` every function here gives the wall-clock judgement the daemon always
made, with the same limits.
"""

from __future__ import annotations

from collections.abc import Sequence

#: The kernel's loops the simulator waits for (not the gateway or the logger: no arm depends on them).
WAITED_LOOPS: tuple[str, ...] = ("impedance", "estimator", "adaptation")


def state_age_ns(now_ns: int, state_t_ns: int, sim_now_ns: int | None) -> int:
    """The age of a LowState sampled at ``state_t_ns``: on the simulator's clock (``sim_now_ns``,
    the simulation's current time, same ns scale) when given, else on the wall clock ``now_ns``.
    Never negative (the two slots are read at slightly different moments)."""
    ref = now_ns if sim_now_ns is None else sim_now_ns
    return max(0, int(ref) - int(state_t_ns))


class BeatWatch:
    """Per watched process: the simulator's time (and the wall clock) when its heartbeat last moved,
    as seen by whoever calls :meth:`see` (the backend, the supervisor).

    ``names``: the processes; :meth:`see` takes their beat counts in that order."""

    def __init__(self, names: Sequence[str]):
        self.names = tuple(names)
        self._count = [-1] * len(self.names)
        self._sim = [0] * len(self.names)
        self._wall = [0] * len(self.names)

    def see(self, counts: Sequence[int], sim_ns: int, wall_ns: int, ready: Sequence[bool] | None = None) -> None:
        """Record the beat counts read now (simulator time ``sim_ns``, wall clock ``wall_ns``). A
        process not ``ready`` (starting, or restarting after a reset) has no silence yet: it counts
        from the first time it is seen ready."""
        for i, c in enumerate(counts):
            if ready is not None and not ready[i]:
                self._count[i] = -1
                continue
            c = int(c)
            if c != self._count[i]:
                self._count[i], self._sim[i], self._wall[i] = c, int(sim_ns), int(wall_ns)

    def forget(self, name: str) -> None:
        """A restarted process: its beats start again (its silence counts from the next :meth:`see`)."""
        self._count[self.names.index(name)] = -1

    def sim_silence_ns(self, name: str, sim_ns: int) -> int:
        """Simulated time since ``name`` last beat (0 before it was seen)."""
        i = self.names.index(name)
        return 0 if self._count[i] < 0 else max(0, int(sim_ns) - self._sim[i])

    def wall_silence_ns(self, name: str, wall_ns: int) -> int:
        i = self.names.index(name)
        return 0 if self._count[i] < 0 else max(0, int(wall_ns) - self._wall[i])

    def holding(self, sim_ns: int, periods_ns: dict[str, int], wait_ns: int, ready: dict[str, bool]) -> str | None:
        """The first ready process whose silence (simulated time) exceeds its period plus ``wait_ns``:
        the simulator holds its physics for it. None: run."""
        if wait_ns <= 0:
            return None
        for name in self.names:
            if ready.get(name) and self.sim_silence_ns(name, sim_ns) > periods_ns.get(name, 0) + wait_ns:
                return name
        return None


def silent_reason(name: str, *, sim: bool, wall_silence_ns: int, sim_silence_ns: int | None, stale_loop_s: float,
                  hung_s: float) -> str | None:
    """Why loop process ``name`` counts as silent now, or None.

    Real robot (``sim`` False): silent after ``stale_loop_s`` of wall-clock time (as ever).
    Simulated robot: silent when the simulator has run ``stale_loop_s`` past its last beat
    (``sim_silence_ns``; None for the simulator's own process, which has no other clock), or when it
    has not beaten for ``hung_s`` of wall-clock time."""
    if not sim:
        if wall_silence_ns > stale_loop_s * 1e9:
            return f"no heartbeat for {wall_silence_ns * 1e-6:.0f} ms (limit {stale_loop_s * 1e3:.0f} ms)"
        return None
    if sim_silence_ns is not None and sim_silence_ns > stale_loop_s * 1e9:
        return (f"no heartbeat for {sim_silence_ns * 1e-6:.0f} ms of simulated time "
                f"(limit {stale_loop_s * 1e3:.0f} ms)")
    if wall_silence_ns > hung_s * 1e9:
        return f"no heartbeat for {wall_silence_ns * 1e-9:.1f} s of wall-clock time (hung; limit {hung_s:g} s)"
    return None
