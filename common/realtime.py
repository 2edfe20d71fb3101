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


def realtime_permitted(priority: int = 10) -> tuple[bool, str]:
    """Whether this process may use SCHED_FIFO, without changing any running thread.

    The scheduling class is per thread on Linux: the probe asks for it in a short-lived
    thread of its own, so the caller (e.g. a master about to spawn ``slave --realtime``)
    can say up front whether the child will get it. Returns (permitted, sentence)."""
    import threading

    out: list[tuple[bool, str]] = []
    th = threading.Thread(target=lambda: out.append(request_realtime(priority)),
                          name="realtime-probe", daemon=True)
    th.start()
    th.join(5.0)
    return out[0] if out else (False, "SCHED_FIFO probe did not finish; assuming refused")
