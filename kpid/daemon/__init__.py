"""The realtime daemon (``kpid run``): the kernel's loops as processes under a supervisor.

Process layout (one Python process each; ``ps -o comm`` shows the names)::

    kpid (supervisor, main process)     start/watch/stop, mode machine relay, progress line, sd_notify
    ├── kpid-backend    500 Hz  FIFO P     MuJoCo G1 in real time: LowState out, LowCmd in, demo task
    ├── kpid-impedance  500 Hz  FIFO P     ArmKernel.control_tick; enforces modes and faults
    ├── kpid-estimator  200 Hz  FIFO P-5   ArmKernel.estimator_tick
    ├── kpid-adaptation 100 Hz  FIFO P-10  ArmKernel.adapt on the impedance process' snapshot
    ├── kpid-gateway    100 Hz  normal     Zenoh: contracts, references, state, events, status, modes
    └── kpid-logger      10 Hz  normal     rings -> MCAP (one file per run, rotated by size)

(the children are forked by multiprocessing's forkserver, itself a child of the supervisor).
Inside, latest values travel through seqlock slots in one shared-memory segment and log records
and events through bounded SPSC rings (:mod:`~kpid.daemon.layout` lists every region and its
single writer); no loop waits on Zenoh, disk or another process. Each loop releases its ticks
on a common grid (epoch + k·period + its phase), records lateness, step cost and slack per tick
(:mod:`~kpid.daemon.timing`), and beats a heartbeat the supervisor watches.

Modes and faults: :mod:`~kpid.daemon.impedance_proc` (idle = damping, hold, active, fault =
damping until reset); supervision: :mod:`~kpid.daemon.supervisor`.

Platform notes: the seqlock and ring rely on stores becoming visible in program order, which
x86-64 guarantees; on aarch64 (the G1's Jetson) they need memory fences (a few lines of C, not
written yet).
"""
