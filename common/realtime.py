"""Real-time scheduling for the fixed-rate loops of both sites (SCHED_FIFO).

One request used by the slave's 500 Hz loop and the master's loop thread. It never
fails the run: without the privilege (root, CAP_SYS_NICE or an rtprio limit) the process
keeps normal priority and the returned sentence says so.
"""

from __future__ import annotations

import os


def request_realtime(priority: int = 10, *, reset_on_fork: bool = False) -> tuple[bool, str]:
    """Ask for SCHED_FIFO at ``priority`` for the calling thread.

    ``reset_on_fork``: children started later (the page process, a spawned slave) do
    not inherit the real-time class. Returns (granted, a sentence saying what happened).
    """
    if not hasattr(os, "sched_setscheduler"):
        return False, "SCHED_FIFO not available on this platform; running with normal priority"
    policy = os.SCHED_FIFO | (os.SCHED_RESET_ON_FORK if reset_on_fork else 0)
    try:
        lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
        prio = max(lo, min(hi, priority))
        os.sched_setscheduler(0, policy, os.sched_param(prio))
    except PermissionError:
        return False, ("SCHED_FIFO refused (needs root or CAP_SYS_NICE, or an rtprio limit in "
                       "/etc/security/limits.conf); running with normal priority")
    except OSError as exc:
        return False, f"SCHED_FIFO refused ({exc.strerror}); running with normal priority"
    return True, f"running with SCHED_FIFO priority {prio}"
