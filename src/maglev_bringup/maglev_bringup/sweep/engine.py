"""Running the points of a sweep on Dask (``dask.distributed``), or serially in this process.

* Default, the embedded cluster: a ``LocalCluster`` with one single-threaded worker *process* per core
  (``processes=True``, no dashboard), started for the sweep and closed at its end.
* ``--scheduler tcp://HOST:PORT``: the same points on an existing cluster (``dask scheduler`` and
  ``dask worker`` processes started from the project's venv); only the client is closed at the end.
* ``serial=True``: every point in this process, one after the other (no Dask; the reference for the
  tests and the benchmark's bare run).

Each point is one task (:func:`maglev_bringup.sweep.points.run_point`). Results come back through
``as_completed`` in the order they finish, and ``on_row`` (the table and the progress bar) sees each one
at once. Ctrl-C cancels the points not yet finished and closes the client and the cluster cleanly; the
finished rows are already written. A task that fails as a task (a worker lost, a bug in the sweep) is
reported and gets no row, so a re-run tries it again; a point's own failure (an invalid value, a numerical
error) is a row and never fails the task.
"""
from __future__ import annotations

import contextlib
import logging
import os
import secrets
import signal
import threading
from dataclasses import dataclass, field

from ..errors import SweepError


def default_workers() -> int:
    """One worker per core available to this process."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


@dataclass
class Outcome:
    """What became of the submitted points."""

    done: int = 0  #: rows received
    failed: list = field(default_factory=list)  #: [(point, message)] of tasks that failed as tasks
    interrupted: bool = False  #: stopped by Ctrl-C
    where: str = ""  #: "serial", "LocalCluster (2 workers)" or the scheduler's address


def _probe() -> str:
    """Run on every worker before the points: the worker can import the sweep's point code (and warms it up)."""
    from maglev_bringup.sweep import points
    points.warm_up()
    return "ok"


def _task(point):
    from .points import run_point
    return run_point(point)


def _run_serial(points, on_row, outcome: Outcome) -> Outcome:
    from .points import run_point, warm_up
    outcome.where = "serial (this process)"
    try:
        warm_up()
        for p in points:
            on_row(p, run_point(p))
            outcome.done += 1
    except KeyboardInterrupt:
        outcome.interrupted = True
    return outcome


def describe_failure(result) -> str:
    """One line for a task that failed as a task (as_completed's (type, exception, traceback) or an exception)."""
    exc = result[1] if isinstance(result, tuple) and len(result) == 3 else result
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}" if isinstance(exc, BaseException) else str(exc)


def connect(scheduler: str | None, workers: int | None):
    """(client, cluster or None, description): a LocalCluster of `workers` processes or a client of `scheduler`."""
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"cannot reach the Dask scheduler at {scheduler}: {' '.join(str(exc).split())}") from None
        return client, None, f"scheduler {scheduler}"
    n = int(workers or default_workers())
    if n < 1:
        raise SweepError(f"--workers must be >= 1, got {n}")
    # no dashboard; the scheduler's HTTP routes (/health) on a free loopback port, not on 8787; no statistical
    # profiler in the workers (it samples the computing thread's stack every 10 ms, for a dashboard we lack)
    import dask
    with _workers_ignore_sigint(), dask.config.set({"distributed.worker.profile.enabled": False}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                               host="127.0.0.1", scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                               silence_logs=logging.ERROR)
    return Client(cluster), cluster, f"LocalCluster ({n} worker process{'es' if n > 1 else ''})"


@contextlib.contextmanager
def _workers_ignore_sigint():
    """Ctrl-C in a terminal goes to the whole foreground process group, the LocalCluster's worker processes
    too, which would die with a traceback each. Started while SIGINT is ignored, they keep ignoring it (an
    ignored signal stays ignored across exec, and Python then installs no KeyboardInterrupt handler), and
    this process stops them when it closes the cluster; they also exit when this process dies (distributed
    watches the parent). SIGINT is ignored here only while the workers start."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _check_workers(client, where: str, log) -> None:
    try:
        n = len(client.scheduler_info().get("workers", {}))
    except Exception:  # noqa: BLE001  (an old scheduler without the info: the probe below still runs)
        n = -1
    if n == 0:
        log(f"maglev sweep: {where} has no worker yet; the points wait until one joins")
        return
    try:
        client.run(_probe)
    except Exception as exc:  # noqa: BLE001  (whatever the worker raised while importing the project)
        raise SweepError(f"the Dask workers of {where} cannot run maglev points ({describe_failure(exc)}); "
                         f"start them from the project's venv (.venv/bin/dask worker ...)") from None


def execute(points, on_row, scheduler: str | None = None, workers: int | None = None, serial: bool = False,
            log=None, on_start=None) -> Outcome:
    """Run `points`; ``on_row(point, row)`` is called in this thread as each finishes.

    scheduler: address of an existing Dask scheduler (else a LocalCluster of `workers` processes, default
    one per core); serial: no Dask at all. log(text): where notes go (stderr lines). on_start(description)
    is called once the workers are ready (the progress bar starts there). Returns the Outcome; Ctrl-C
    returns it with ``interrupted`` set after cancelling what was pending.
    """
    log = log or (lambda text: None)
    outcome = Outcome()
    if serial:
        if on_start:
            on_start("serial (this process)")
        return _run_serial(points, on_row, outcome)
    from distributed import as_completed
    client = cluster = None
    futures = []
    try:
        client, cluster, outcome.where = connect(scheduler, workers)
        _check_workers(client, outcome.where, log)
        if on_start:
            on_start(outcome.where)
        token = secrets.token_hex(4)
        by_key = {}
        for p in points:
            f = client.submit(_task, p, key=f"maglev-point-{p.config_hash}-{token}", pure=False)
            by_key[f.key] = p
            futures.append(f)
        for future, result in as_completed(futures, with_results=True, raise_errors=False):
            point = by_key[future.key]
            if future.status == "finished":
                on_row(point, result)
                outcome.done += 1
            else:
                outcome.failed.append((point, describe_failure(result)))
                log(f"maglev sweep: point {point.index} ({point.config_hash}) failed as a task, no row: "
                    f"{describe_failure(result)}")
    except KeyboardInterrupt:
        outcome.interrupted = True
    finally:
        if client is not None:
            pending = [f for f in futures if not f.done()]
            try:
                if pending:
                    client.cancel(pending)
            except Exception:  # noqa: BLE001  (the scheduler may already be gone; closing is what matters)
                pass
            try:
                client.close(timeout=10)
            except Exception:  # noqa: BLE001
                pass
        if cluster is not None:
            try:
                cluster.close(timeout=20)
            except Exception:  # noqa: BLE001
                pass
    return outcome
