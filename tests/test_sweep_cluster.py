"""`maglev sweep` against separate processes: a `dask scheduler` and a `dask worker` started by their real
commands from the venv, and Ctrl-C (SIGINT) in the middle of a sweep.

Every process a test starts runs in its own session (process group) and is torn down through that group,
first SIGTERM, then SIGKILL. Waits are on conditions with generous timeouts, never on timing.
"""
from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from maglev_bringup.sweep.table import read

pytestmark = [pytest.mark.slow, pytest.mark.graph]

FIXTURES = Path(__file__).parent / "fixtures"
TINY = FIXTURES / "sweep_tiny.yaml"
BIN = Path(sys.executable).parent
MAGLEV = BIN / "maglev"
DASK = BIN / "dask"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(condition, timeout: float, what: str, proc=None) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"{what}: the process exited with {proc.returncode}:\n{proc.stderr.read()[-3000:]}")
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.1)


def stop_group(proc: subprocess.Popen, timeout: float = 30.0) -> None:
    """End the process group of `proc` (started with start_new_session): SIGTERM, then SIGKILL."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout)
    with contextlib.suppress(ProcessLookupError, PermissionError):  # workers the group left behind
        os.killpg(proc.pid, signal.SIGKILL)


def accepts(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.fixture
def dask_cluster(tmp_path):
    """A scheduler and one worker process as a user starts them; yields the scheduler's address."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"}
    scheduler = subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                  "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                 env=env, cwd=tmp_path, start_new_session=True)
    worker = None
    try:
        wait_for(lambda: accepts(port), 120, "the dask scheduler", scheduler)
        worker = subprocess.Popen([str(DASK), "worker", address, "--nworkers", "1", "--nthreads", "1",
                                   "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                  env=env, cwd=tmp_path, start_new_session=True)
        from distributed import Client
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(1, timeout=120)
        yield address
    finally:
        if worker is not None:
            stop_group(worker)
        stop_group(scheduler)


def test_same_sweep_on_a_dask_scheduler_and_worker(dask_cluster, tmp_path):
    serial = tmp_path / "serial"
    r = subprocess.run([str(MAGLEV), "sweep", "--spec", str(TINY), "--out", str(serial), "--serial", "--json"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "remote"
    r = subprocess.run([str(MAGLEV), "sweep", "--spec", str(TINY), "--out", str(out), "--scheduler", dask_cluster,
                        "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    answer = json.loads(r.stdout.strip().splitlines()[-1])
    assert answer["points"] == 4 and answer["stable"] == 2 and answer["failed"] == 0
    assert f"scheduler {dask_cluster}" in r.stderr
    strip = lambda rows: [{k: v for k, v in row.items() if k != "wall_s"} for row in rows]  # noqa: E731
    assert strip(read(out / "points.csv")) == strip(read(serial / "points.csv"))


def test_an_unreachable_scheduler_is_a_user_error(tmp_path):
    r = subprocess.run([str(MAGLEV), "sweep", "--spec", str(TINY), "--out", str(tmp_path),
                        "--scheduler", f"tcp://127.0.0.1:{free_port()}"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("maglev: error: cannot reach the Dask scheduler at tcp://127.0.0.1:"), r.stderr
    assert "Traceback" not in r.stderr


def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            children = Path(f"/proc/{p}/task/{p}/children").read_text().split()
        except OSError:
            continue
        out += [int(c) for c in children]
        todo += [int(c) for c in children]
    return out


def test_ctrl_c_stops_cleanly_and_keeps_the_finished_points(tmp_path):
    spec = tmp_path / "eight.yaml"
    spec.write_text(TINY.read_text().replace("estimator.alpha: [4, 5]", "estimator.alpha: [3, 4, 5, 6]")
                    .replace("estimator.wc: [840, -5]", "estimator.wc: [840, 1040]")
                    .replace("scenario: sweep_short.yaml", f"scenario: {FIXTURES / 'sweep_short.yaml'}"))
    out = tmp_path / "out"
    cmd = [str(MAGLEV), "sweep", "--spec", str(spec), "--out", str(out), "--workers", "1", "--json"]
    # SIGINT as a terminal's foreground command has it: another test may have left this process ignoring it,
    # and an ignored signal stays ignored in the children
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        table = out / "points.csv"
        wait_for(lambda: table.exists() and len(read(table)) >= 1, 300, "the first finished point", proc)
        workers = _descendants(proc.pid)
        os.kill(proc.pid, signal.SIGINT)  # what Ctrl-C sends to the command
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        stop_group(proc)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "run the same command again to resume" in stderr
    assert "Traceback" not in stderr, stderr
    answer = json.loads(stdout.strip().splitlines()[-1])
    assert answer["interrupted"] is True and 1 <= answer["points"] == len(read(table))
    done = {r["config_hash"]: r for r in read(table)}
    assert answer["points"] < 8 or len(done) == 8
    wait_for(lambda: not [p for p in workers if Path(f"/proc/{p}").exists()
                          and "zombie" not in Path(f"/proc/{p}/status").read_text().lower()],
             60, "the cluster's worker processes to end")
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)  # resume: the rest only
    assert r.returncode == 0, r.stderr
    assert f"{len(done)} already in" in r.stderr
    rows = {row["config_hash"]: row for row in read(table)}
    assert len(rows) == 8 and all(rows[h] == row for h, row in done.items())
