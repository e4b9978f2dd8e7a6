"""CPU priority of the real-time session's helpers (camera drivers, perception workers).

The control loop must win the CPU whenever it wakes up. Linux offers two
levers that need no privileges for lowering one's own priority:

* niceness (``online.worker_nice``): a smaller CPU share, but under EEVDF a
  waking control thread may still wait for a niced worker's time slice;
* the ``SCHED_IDLE`` policy (``online.worker_policy = "idle"``): the worker
  runs only on CPU time nobody else wants, and a waking normal thread
  preempts it at once.
"""

from __future__ import annotations

import os

__all__ = ["WORKER_POLICIES", "lower_priority"]

WORKER_POLICIES = ("normal", "batch", "idle")


def lower_priority(nice: int, policy: str = "normal", tid: int = 0) -> None:
    """Make thread ``tid`` (0: the calling process) yield the CPU to the control loop.

    Parameters
    ----------
    nice : int
        Niceness added (0 leaves it).
    policy : {"normal", "batch", "idle"}
        Scheduling policy: ``SCHED_OTHER`` (unchanged), ``SCHED_BATCH`` or ``SCHED_IDLE``.
        Where the platform or the permissions refuse, the thread keeps running
        at its previous priority (a helper must never fail to start over this).
    """
    if nice > 0:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + nice)
        except OSError:  # pragma: no cover - not permitted
            pass
    sched = {"batch": getattr(os, "SCHED_BATCH", None), "idle": getattr(os, "SCHED_IDLE", None)}.get(policy)
    if sched is None:
        return
    try:
        os.sched_setscheduler(tid, sched, os.sched_param(0))
    except OSError:  # pragma: no cover - not permitted
        pass
