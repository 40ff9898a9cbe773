"""Real-time scheduling of a node process: SCHED_FIFO for its threads once its nodes are up.

    MAGLEV_RT_PRIORITY=50 ros2 run maglev_control controller      # or: maglev launch --rt-priority 50

A real-time loop on a shared machine misses its deadlines when the scheduler gives its core to something else
for tens of milliseconds. Linux's SCHED_FIFO policy (priorities 1-99) runs a thread whenever it is ready, ahead of
every normal (SCHED_OTHER) thread, as ros2_control runs its control thread. :func:`apply` switches every
thread of this process (the executor's, and Fast DDS's receive and event threads) to SCHED_FIFO at one
priority; threads started later inherit it. It is applied after the nodes are constructed, so that loading the
kernels and building the filters run under the normal scheduler.

BLAS is limited to one thread first (threadpoolctl): its worker threads wait for work by spinning, and two
processes whose BLAS threads spin at a real-time priority on two cores starved each other (under
``chrt -f 20``, the sensor's notch design, a small scipy ``solve``, had not returned after 8 minutes).
Every matrix of a stage is small enough for one thread.

Linux's real-time throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 0.95 s of each second by default)
keeps a runaway real-time thread from locking the machine. Setting SCHED_FIFO needs CAP_SYS_NICE (root) or an
RLIMIT_RTPRIO at least the priority (``ulimit -r``, /etc/security/limits.conf); without it the process keeps
the normal scheduler and says so in one line.

No rclpy here: the launcher reads :data:`ENV` and :func:`priority` without ROS.
"""
from __future__ import annotations

import os
from typing import Mapping

from threadpoolctl import threadpool_limits

#: The environment variable a node process reads: its SCHED_FIFO priority (1-99); unset or 0: the normal scheduler.
ENV = "MAGLEV_RT_PRIORITY"
#: The priorities SCHED_FIFO takes on Linux (os.sched_get_priority_min/max(SCHED_FIFO)).
PRIORITY_RANGE = (1, 99)


def priority(value) -> int:
    """A real-time priority as given (an int, or text from the environment or a file): 0 or 1-99.

    Parameters
    ----------
    value : int or str or None
        The priority; None or "" is 0 (the normal scheduler).

    Returns
    -------
    int
        0 (the normal scheduler) or a SCHED_FIFO priority in :data:`PRIORITY_RANGE`.

    Raises
    ------
    ValueError
        If `value` is not an integer from 0 to 99 (the message says which value and why).
    """
    if value is None or value == "":
        return 0
    if isinstance(value, bool) or not isinstance(value, (int, str)):
        raise ValueError(f"real-time priority must be an integer from 0 to 99; got {value!r}")
    try:
        p = int(value)
    except ValueError:
        raise ValueError(f"real-time priority must be an integer from 0 to 99; got {value!r}") from None
    lo, hi = PRIORITY_RANGE
    if p != 0 and not lo <= p <= hi:
        raise ValueError(f"real-time priority must be 0 (the normal scheduler) or {lo} to {hi} (SCHED_FIFO); "
                         f"got {p}")
    return p


def from_env(env: Mapping[str, str] | None = None) -> int:
    """The priority :data:`ENV` asks for in `env` (default os.environ); see :func:`priority`."""
    value = (os.environ if env is None else env).get(ENV, "")
    try:
        return priority(value.strip())
    except ValueError as exc:
        raise ValueError(f"{ENV}={value}: {exc}") from None


def apply(prio: int) -> tuple[bool, str]:
    """Run every thread of this process under SCHED_FIFO at `prio`, BLAS on one thread.

    Parameters
    ----------
    prio : int
        0 (nothing is changed) or a SCHED_FIFO priority, 1-99.

    Returns
    -------
    applied : bool
        True when every thread runs under SCHED_FIFO (False for `prio` 0 and without the permission).
    line : str
        One line for the node's log: what was set, or why the normal scheduler stays ("" for `prio` 0).
        A missing permission is not raised: the process runs on under the normal scheduler.
    """
    prio = priority(prio)
    if prio == 0:
        return False, ""
    threadpool_limits(limits=1)  # spinning BLAS workers at a real-time priority starve the machine
    param = os.sched_param(prio)
    switched = 0
    for tid in sorted(int(t) for t in os.listdir("/proc/self/task")):
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
        except ProcessLookupError:  # the thread ended meanwhile
            continue
        except PermissionError as exc:  # the permission is the process's: the first thread meets it
            return False, (f"real-time priority {prio} not permitted ({exc.strerror}; it needs CAP_SYS_NICE or "
                           f"ulimit -r >= {prio}): this process keeps the normal scheduler")
        switched += 1
    return True, f"real-time scheduling: SCHED_FIFO priority {prio} on {switched} threads, BLAS on one thread"
