"""Fault-recovery soak: stall or kill a node of the running graph, again and again; does the plate fly again?

    .venv/bin/python bench/bench_recovery.py [--mode lockstep|realtime] [--cycles 100] [--seed 1]
                                             [--block M] [--container] [--rt-priority N]
                                             [--set NODE.PARAM=VALUE ...] [-v] [--smoke]

Starts the real launcher, ``maglev launch --respawn 0.5`` (a subprocess, ROS domain $BENCH_DOMAIN_ID,
default 170), waits until the plate hovers at 2 mm, then repeats cycles of:

1. pick a control-side node at random (sensor, estimator, controller, allocator; the plate is the plant and
   holds the current driver's watchdog) and, at random, stall it (SIGSTOP) or kill it (SIGKILL: the launcher
   respawns it);
2. wait for the trip: the current driver (``/maglev/plate/driver``) ramps the currents to zero and disarms
   (lockstep: after 10 lockstep timeouts; real time: after driver.timeout), and the plate lands; or the
   controller lands it by itself (real time: its estimates came too late, ``keep_up`` landed);
3. resume the node (SIGCONT), or wait until the respawned node publishes its /diagnostics;
4. call the real ``/maglev/plate_sim/rearm`` service (again, while it refuses in real time because the plate
   still lands or the control side does not yet answer steadily) and wait until the plate hovers at 2 mm again (all four
   gaps within 0.1 mm of 2 mm, read from ``/maglev/plate/state``, for a second in a row: a lift-off that passes
   through the band and swings out again has not arrived yet).

With --container every cycle stalls the one process instead (the plate and its current driver too) for a random
0.5-3 s and resumes it; in real time the plate's time line then moves on (maglev_plant_sim.stepper), and the
graph flies through it or trips (``trip`` None: it did not).

A cycle recovers when step 4 succeeds within ``--hover-timeout`` wall seconds; the time to hover is from the
re-arm (or, without a trip, the resume) to the start of that second. A cycle that does not recover prints the
launcher's last lines and the nodes' diagnostics. Prints one line per cycle, then cycles, recoveries, median/max
time to hover; the last line is one JSON object. Lockstep by default with lockstep_timeout 0.2 s (the trip after 2 s).
--smoke: one stall cycle at M = 64.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

HOVER, BAND = 2.0e-3, 0.1e-3
#: Seconds in a row within BAND of HOVER that count as hovering again.
HOLD_S = 1.0
NODES = ("sensor", "estimator", "controller", "allocator")
MODULE = {"sensor": "maglev_control.nodes.sensor_node", "estimator": "maglev_control.nodes.estimator_node",
          "controller": "maglev_control.nodes.controller_node", "allocator": "maglev_control.nodes.allocator_node",
          "plate_sim": "maglev_plant_sim.plate_node"}


class Launch:
    """`maglev launch` in a subprocess of its own session; its output lines are kept."""

    def __init__(self, argv: list[str], env: dict):
        self.argv = argv
        self.proc = subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        self.lines: list[str] = []
        self._lock = threading.Lock()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for raw in iter(self.proc.stdout.readline, b""):
            with self._lock:
                self.lines.append(raw.decode("utf-8", "replace").rstrip("\n"))

    def since(self, n: int) -> list[str]:
        with self._lock:
            return self.lines[n:]

    def count(self) -> int:
        with self._lock:
            return len(self.lines)

    def pid(self, label: str) -> int:
        """The pid of the process running node `label` (read from /proc: the launcher's children)."""
        want = MODULE[label].encode()
        for entry in os.listdir("/proc"):
            if not entry.isdigit():
                continue
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
                ppid = int(stat.rsplit(")", 1)[-1].split()[1])
                cmd = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
            except (OSError, ValueError, IndexError):
                continue
            if ppid == self.proc.pid and (want in cmd or b"maglev_bringup.graph.container" in cmd):
                return int(entry)
        raise RuntimeError(f"no process runs {label}")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()


class Watch:
    """The bench's rclpy node: the plate's truth, the driver's state, /diagnostics, the rearm service."""

    def __init__(self, domain: int):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from std_srvs.srv import Trigger

        from maglev_msgs_py import cdr, contract, qos

        self.contract, self.Trigger = contract, Trigger
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f"bench_recovery_{os.getpid()}", context=self.context)
        self.codec = cdr.JointStateCodec.for_spec(contract.PLATE_STATE_SPEC)
        self.state_raw = None
        self.driver = ""
        self.diag: dict[str, tuple[float, str, dict]] = {}
        self.node.create_subscription(JointState, contract.PLATE_STATE, self._state, qos.DATA, raw=True)
        self.node.create_subscription(String, contract.DRIVER, self._driver, qos.LATCHED)
        self.node.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, self._diag, qos.DIAGNOSTICS)
        self.rearm = self.node.create_client(Trigger, contract.REARM)
        # one thread: the plate's state comes at the block rate, and this node is load on the graph it watches
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._closing = False
        self._spinner = threading.Thread(target=self._spin, daemon=True)
        self._spinner.start()

    def _spin(self):
        # spins until close() asks it to stop; the executor is shut down only after (one thread uses it at a time)
        while not self._closing:
            self.executor.spin_once(timeout_sec=0.1)

    def _state(self, data: bytes) -> None:
        self.state_raw = data

    def _driver(self, msg) -> None:
        self.driver = msg.data

    def _diag(self, msg) -> None:
        now = time.monotonic()
        for st in msg.status:
            self.diag[st.name] = (now, st.message, {kv.key: kv.value for kv in st.values})

    def truth(self):
        """(sim time s, coil currents (4,) A, gaps (4,) m) of the newest plate state, or None."""
        if self.state_raw is None:
            return None
        got = self.codec.decode(self.state_raw)
        if got is None:
            return None
        return got[0] * 1e-9, got[1][:4], got[1][4:8]

    def hovering(self) -> bool:
        """The newest plate state is at 2 mm, and stamped after the last re-arm's block (this node may still be
        taking states from before the trip: seen in cycle 93 of seed 2, counted as hovering at once)."""
        tr = self.truth()
        after = self.contract.driver_rearmed_after(self.driver or "")
        if tr is None or (after is not None and tr[0] * 1e9 <= after):
            return False
        return bool(np.all(np.abs(tr[2] - HOVER) < BAND))

    def landed(self) -> bool:
        """The controller landed the plate by itself (liftoff.KeepUp; the driver stays armed): a re-arm lifts off."""
        return self.diag.get("maglev/controller", (0, "", {}))[2].get("keep_up") == "landed"

    def call_rearm(self, timeout: float = 30.0) -> tuple[bool, str]:
        if not self.rearm.wait_for_service(timeout_sec=timeout):
            return False, "rearm service not available"
        done = threading.Event()
        fut = self.rearm.call_async(self.Trigger.Request())
        fut.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout):
            return False, f"no answer from rearm in {timeout} s"
        res = fut.result()
        return res.success, res.message

    def close(self) -> None:
        import rclpy
        self._closing = True
        self._spinner.join(5.0)  # spinning has stopped: no callback can meet the destroyed node
        self.executor.shutdown(timeout_sec=5.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def held_for(pred, hold: float, timeout: float, poll: float = 0.02) -> tuple[float | None, bool]:
    """Poll `pred` until it has been true for `hold` s in a row: (monotonic time it became true, True), or
    (None, whether it was ever true) after `timeout` s."""
    t0, since, entered = time.monotonic(), None, False
    while time.monotonic() - t0 < timeout:
        now = time.monotonic()
        if pred():
            entered = True
            since = now if since is None else since
            if now - since >= hold:
                return since, True
        else:
            since = None
        time.sleep(poll)
    return None, entered


def wait(pred, timeout: float, poll: float = 0.02):
    """Poll `pred` until true (returns the wall time waited) or `timeout` (returns None)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return time.monotonic() - t0
        time.sleep(poll)
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    ap.add_argument("--cycles", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--block", type=int, default=None, help="block size M of every node (default: maglev.yaml)")
    ap.add_argument("--container", action="store_true", help="every node in one process (then every cycle stalls "
                    "the whole graph, plate included, for 0.5-3 s and resumes it; real time: the driver then trips)")
    ap.add_argument("--rt-priority", type=int, default=0, help="the nodes' SCHED_FIFO priority (maglev launch "
                    "--rt-priority; 0: the normal scheduler)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="NODE.PARAM=VALUE")
    ap.add_argument("--actions", default="stall,kill", help="comma-separated: stall, kill")
    ap.add_argument("--hover-timeout", type=float, default=120.0, help="wall s to hover again after the re-arm")
    ap.add_argument("--trip-timeout", type=float, default=60.0, help="wall s to wait for the driver's trip")
    ap.add_argument("--trace", action="store_true", help="print the plate's state every 2 s while waiting to hover")
    ap.add_argument("-v", "--verbose", action="store_true", help="print the launcher's output as it comes")
    ap.add_argument("--smoke", action="store_true", help="one stall cycle at M = 64 (lockstep unless --mode)")
    args = ap.parse_args()
    if args.smoke:
        args.cycles, args.actions, args.block = 1, "stall", args.block or 64
        args.hover_timeout, args.trip_timeout = min(args.hover_timeout, 60.0), min(args.trip_timeout, 30.0)
    dom = int(os.environ.get("BENCH_DOMAIN_ID", "170"))
    env = dict(os.environ, ROS_DOMAIN_ID=str(dom), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    os.environ.update(ROS_DOMAIN_ID=str(dom), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    overrides = list(args.overrides)
    if args.mode == "lockstep":
        overrides.insert(0, "plate_sim.lockstep_timeout=0.2")
    if args.block:
        overrides += [f"{n}.block_size={args.block}" for n in ("plate_sim",) + NODES]
    argv = [sys.executable, "-m", "maglev_bringup.cli", "launch", "--mode", args.mode, "--respawn", "0.5"]
    argv += ["--container"] if args.container else []
    argv += ["--rt-priority", str(args.rt_priority)] if args.rt_priority else []
    for o in overrides:
        argv += ["--set", o]
    print(f"bench_recovery: {' '.join(argv[2:])} (ROS_DOMAIN_ID={dom}), {args.cycles} cycles, seed {args.seed}",
          flush=True)
    rng = random.Random(args.seed)
    actions = [a.strip() for a in args.actions.split(",") if a.strip()]
    launch = Launch(argv, env)
    watch = Watch(dom)
    printed = [0]

    def echo():
        if args.verbose:
            for ln in launch.since(printed[0]):
                print("   | " + ln, flush=True)
            printed[0] = launch.count()

    def tail(n: int = 40) -> str:
        return "\n".join("   | " + ln for ln in launch.since(max(0, launch.count() - n)))

    results = []
    t_start = time.monotonic()
    try:
        first = wait(lambda: watch.hovering(), 300.0)
        echo()
        if first is None:
            print("bench_recovery: the plate never hovered after the start\n" + tail(), flush=True)
            return 1
        print(f"hovering after the start ({first:.1f} s)", flush=True)
        for k in range(1, args.cycles + 1):
            node = "container" if args.container else rng.choice(NODES)
            action = "stall" if args.container else rng.choice(actions)
            res = {"cycle": k, "node": node, "action": action, "recovered": False}
            mark = launch.count()
            pid = launch.pid("plate_sim" if args.container else node)
            t0 = time.monotonic()
            os.kill(pid, signal.SIGSTOP if action == "stall" else signal.SIGKILL)
            try:
                if args.container:  # the whole graph stops, the plate and its driver too: resume it after a
                    res["stall_s"] = round(rng.uniform(0.5, 3.0), 2)  # while (a debugger's pause); it trips then
                    time.sleep(res["stall_s"])
                    os.kill(pid, signal.SIGCONT)
                tripped = wait(lambda: watch.driver.startswith("disarmed") or watch.landed(), args.trip_timeout)
                res["trip_s"] = None if tripped is None else round(tripped, 2)
                if args.container:
                    pass  # resumed above
                elif action == "stall":
                    if args.mode == "lockstep":  # the landing steps on in sim time; wait until it is done
                        wait(lambda: watch.diag.get("maglev/plate_sim", (0, "", {}))[2].get("state") == "disarmed",
                             30.0)
                    os.kill(pid, signal.SIGCONT)
                else:
                    back = wait(lambda: any(f"respawned {node}" in ln for ln in launch.since(mark)), 60.0)
                    t_back = time.monotonic()
                    alive = back is not None and wait(
                        lambda: watch.diag.get(f"maglev/{node}", (0,))[0] > t_back + 0.1, 60.0) is not None
                    if not alive:
                        res["why"] = "the respawned node never published its diagnostics"
                res["down_s"] = round(time.monotonic() - t0, 2)
                if not watch.driver.startswith("armed") or watch.landed():
                    before = watch.driver
                    ok, msg = watch.call_rearm()
                    # real time: refused while the plate still lands or the control side's answers are not yet
                    # steady (a node just respawned or resumed); an operator retries
                    t_land = time.monotonic()
                    while not ok and "re-arm once" in msg and time.monotonic() - t_land < 20.0:
                        time.sleep(0.1)
                        ok, msg = watch.call_rearm()
                    t_rearm = time.monotonic()
                    # hovering() needs the new status (its block): the old one let a state from before the trip count
                    wait(lambda: watch.driver != before, 5.0)
                    if not ok:
                        res["why"] = f"rearm failed: {msg}"
                else:  # the node came back before the trip
                    t_rearm = time.monotonic()
                    res["no_trip"] = True
                if args.trace:
                    def traced():
                        now = time.monotonic()
                        if now - traced.at > 2.0:
                            traced.at = now
                            tr = watch.truth()
                            pv = watch.diag.get("maglev/plate_sim", (0, "", {}))[2]
                            print(f"   trace +{now - t_rearm:5.1f} s: sim "
                                  f"{None if tr is None else round(tr[0], 3)} s, gaps "
                                  f"{None if tr is None else np.round(tr[2] * 1e3, 3)} mm, steps/s "
                                  f"{pv.get('steps_per_s')}, timeouts {pv.get('lockstep_timeouts')}", flush=True)
                        return watch.hovering()
                    traced.at = 0.0
                    at_hover = traced
                else:
                    at_hover = watch.hovering
                since, entered = held_for(at_hover, HOLD_S, args.hover_timeout)
                res["recovered"] = since is not None
                if since is not None:
                    res["hover_s"] = round(since - t_rearm, 2)
                else:
                    how = f"in the band but never for {HOLD_S:g} s" if entered else "never in the band"
                    res.setdefault("why", f"{how} within {args.hover_timeout:g} s of the re-arm")
            finally:
                if action == "stall":
                    try:
                        os.kill(pid, signal.SIGCONT)
                    except ProcessLookupError:
                        pass
            echo()
            results.append(res)
            tr = watch.truth()
            line = (f"cycle {k:3d}: {action:5s} {node:10s} trip {res.get('trip_s')} s, down {res.get('down_s')} s, "
                    + (f"hover again {res['hover_s']:.2f} s after the re-arm" if res["recovered"] else
                       f"NOT RECOVERED: {res.get('why')}; gaps {None if tr is None else np.round(tr[2] * 1e3, 3)} mm, "
                       f"driver {watch.driver!r}"))
            print(line, flush=True)
            if not res["recovered"]:
                print(tail(60), flush=True)
                for name, (_, msg, values) in sorted(watch.diag.items()):
                    print(f"   diag {name}: {msg} {values}", flush=True)
                if not watch.driver.startswith("armed") or not watch.hovering():
                    # start the next cycle from a flying plate again (once it rests, in real time)
                    wait(lambda: watch.call_rearm()[0], 30.0, poll=0.2)
                    wait(lambda: watch.hovering(), args.hover_timeout)
    finally:
        watch.close()
        launch.stop()
    ok = [r for r in results if r["recovered"]]
    hover = np.array([r["hover_s"] for r in ok]) if ok else np.array([np.nan])
    summary = {"bench": "recovery", "mode": args.mode, "container": args.container, "block": args.block,
               "rt_priority": args.rt_priority,
               "cycles": len(results), "recoveries": len(ok),
               "hover_again_median_s": round(float(np.median(hover)), 2),
               "hover_again_max_s": round(float(np.max(hover)), 2),
               "by_action": {a: sum(1 for r in results if r["action"] == a) for a in actions},
               "no_trip": sum(1 for r in results if r.get("no_trip")),
               "wall_min": round((time.monotonic() - t_start) / 60.0, 1),
               "failed": [{k: r[k] for k in ("cycle", "node", "action", "why") if k in r}
                          for r in results if not r["recovered"]]}
    print(f"cycles {len(results)}, recoveries {len(ok)} ({100.0 * len(ok) / max(1, len(results)):.0f} %), time to "
          f"hover again after the re-arm: median {summary['hover_again_median_s']} s, max "
          f"{summary['hover_again_max_s']} s", flush=True)
    print(json.dumps(summary), flush=True)
    return 0 if len(ok) == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())
