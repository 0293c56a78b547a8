"""Preloaded by the daemon's multiprocessing forkserver (and only there): names that process
``kpid-forkserver`` in the process list instead of ``python3 -B -c from multiprocessing.forkserver …``
(see :func:`kpid.daemon.entry.set_process_name`). Its children rename themselves after their role."""

from kpid.daemon.entry import set_process_name

set_process_name("kpid-forkserver", "kpid-forkserver (the daemon's loops are forked from here)")
