"""What this machine sustains in real time: a short calibration before the graph starts (``maglev launch``).

In real time the plate steps a block every M / f_s whether or not the graph has answered the last one.
Per block the graph does the five stages' arithmetic, codes five messages and moves 5.5 of them (five
publishes, six takes: the currents go to the plate and to the estimator). :func:`message_cost`
measures the CPU one message costs here: a ping-pong of the data path's block messages with a child
process (a process per node), or within this process (a container). With the stages' and codecs' time
per block measured by the caller (``maglev_bringup.offline.calibration``), :func:`sustainable_period`
gives the shortest period the machine keeps up with: the CPU per block, times :func:`node_overhead`
(the nodes' own work around those: their executors, callbacks, stream checks, DDS), on one core.

One core in both compositions: a block's work is a chain. The plate waits for the allocator's currents of
one block before its next tick, and each node waits for the one before it, so the stages and their hops run
one after another, and a second core does not shorten the chain (it takes only the work beside it:
diagnostics, the estimator's copy of the currents). A process per node measured here took 3.1 ms of CPU per
block at M = 96 (1.02 cores at 333 Hz) and held the plate only on a good hour: a model that spread the work
over the two cores said 1.15 ms. With less than one core idle (:func:`free_cores`, measured before the graph
starts) the chain takes longer in proportion.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import dataclass

import psutil

__all__ = ["MESSAGES_PER_BLOCK", "NODE_OVERHEAD", "NODE_OVERHEAD_PROCESSES", "Capacity", "message_cost",
           "node_overhead", "sustainable_period", "free_cores"]

#: Data-path messages per block: raw, conditioned, estimates, command, currents (taken twice): 5 publishes, 6 takes.
MESSAGES_PER_BLOCK = 5.5
#: The graph's CPU per block against stages + codecs + messages, in one container process (measured: its figures,
#: date and command are in docs/performance.md, "The launcher's start-up line").
NODE_OVERHEAD = 1.6
#: The same with a process per node (under SCHED_FIFO at M = 96; docs/performance.md): the five executors and their
#: DDS threads each wake per block.
NODE_OVERHEAD_PROCESSES = 2.1


def node_overhead(container: bool) -> float:
    """The graph's CPU per block against its stages + messages: :data:`NODE_OVERHEAD` in a container,
    :data:`NODE_OVERHEAD_PROCESSES` with a process per node."""
    return NODE_OVERHEAD if container else NODE_OVERHEAD_PROCESSES

_ECHO = r"""
import sys, rclpy
from rclpy.experimental import EventsExecutor
from sensor_msgs.msg import JointState
from maglev_msgs_py import qos
rclpy.init()
node = rclpy.create_node("maglev_calibration_echo")
pub = node.create_publisher(JointState, sys.argv[2], qos.DATA)
node.create_subscription(JointState, sys.argv[1], pub.publish, qos.DATA, raw=True)
print("ready", flush=True)
ex = EventsExecutor()
ex.add_node(node)
while rclpy.ok():
    ex.spin_once(timeout_sec=0.5)
"""


@dataclass(frozen=True)
class Capacity:
    """The calibration's result.

    Attributes
    ----------
    stages_s : float
        The five stages' time per block with their messages' coding, s.
    message_s : float
        CPU per data-path message (publish + take), s.
    cores : float
        Cores free for the graph.
    container : bool
        Every node in one process (one executor: one core).
    """

    stages_s: float
    message_s: float
    cores: float
    container: bool

    @property
    def period_s(self) -> float:
        """The shortest period this machine sustains, s (:func:`sustainable_period`)."""
        return sustainable_period(self.stages_s, self.message_s, self.cores, self.container)

    def line(self, period: float) -> str:
        """One line for the launcher: the verdict on `period` (s) and the numbers behind it."""
        how = "in one process" if self.container else f"between processes, on {self.cores:.1f} free cores"
        head = (f"real time at M/f_s = {period * 1e3:.3f} ms: this machine sustains about "
                f"{self.period_s * 1e3:.2f} ms per block ({node_overhead(self.container):g} x "
                f"({self.stages_s * 1e3:.2f} ms of stages + {MESSAGES_PER_BLOCK:g} messages x "
                f"{self.message_s * 1e3:.3f} ms) {how}, measured now)")
        if period >= self.period_s:
            return head
        return (f"warning: {head}; expect late blocks, and the controller to land the plate when it cannot keep "
                "up (use lockstep, --container, or a larger block_size)")


def free_cores(window: float = 0.25) -> float:
    """Cores free for the graph now: the idle share of the cores this process may run on, over `window` s.

    Measured (``psutil.cpu_percent`` per core), not the 1-minute load average: that average still holds a graph
    that stopped a few seconds ago, and a launch right after another one would see no free core at all.

    Parameters
    ----------
    window : float
        Seconds to sample the cores' busy time over.

    Returns
    -------
    float
        Idle cores, at least half a core.
    """
    busy = psutil.cpu_percent(interval=window, percpu=True)
    try:
        usable = os.sched_getaffinity(0)
    except AttributeError:  # pragma: no cover - not Linux
        usable = range(len(busy))
    return max(0.5, sum(1.0 - busy[i] / 100.0 for i in usable if i < len(busy)))


def sustainable_period(stages_s: float, message_s: float, cores: float, container: bool) -> float:
    """The shortest control period this machine keeps up with.

    Parameters
    ----------
    stages_s : float
        The five stages' time per block with their messages' coding, s.
    message_s : float
        CPU per data-path message, s.
    cores : float
        Cores free for the graph.
    container : bool
        Every node in one process (one executor), else a process per node: which overhead applies.

    Returns
    -------
    float
        Seconds per block: node_overhead(container) x (stages + MESSAGES_PER_BLOCK messages) on one core, or
        on the idle share of one (the chain of a block runs one stage after another; see the module).
    """
    cpu = node_overhead(container) * (stages_s + MESSAGES_PER_BLOCK * message_s)
    return cpu / min(1.0, float(cores))


def _cpu_s(pid: int) -> float:
    """utime + stime of process `pid`, s."""
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def message_cost(M: int, inter_process: bool, env: dict | None = None, n: int = 300,
                 timeout: float = 20.0) -> float:
    """CPU per data-path message here, s: a ping-pong of n raw blocks of M samples.

    Parameters
    ----------
    M : int
        Samples per block (the message's size).
    inter_process : bool
        Echo from a child process (a process per node); else within this process (a container).
    env : dict, optional
        The child's environment (the graph's: its ROS domain; the topics are private to this calibration).
    n : int
        Round trips.
    timeout : float
        Wall seconds for the whole calibration.

    Returns
    -------
    float
        CPU seconds per message (publish + take, both processes counted), or NaN if it did not finish.
    """
    import numpy as np
    import rclpy
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState

    from maglev_msgs_py import cdr, contract, qos

    tag = f"/maglev_calibration_{os.getpid()}_{time.monotonic_ns() % 1_000_000}"
    ping, pong = tag + "/ping", (tag + "/pong" if inter_process else tag + "/ping")
    env = dict(os.environ if env is None else env)
    child = None
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(env.get("ROS_DOMAIN_ID", "0")))
    try:
        if inter_process:
            child = subprocess.Popen([sys.executable, "-c", _ECHO, ping, pong], env=env, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
            if child.stdout.readline().strip() != b"ready":
                return float("nan")
        node = rclpy.create_node("maglev_calibration", context=ctx)
        codec = cdr.JointStateCodec(contract.RAW_NAMES, M * len(contract.RAW_NAMES))
        got = []
        pub = node.create_publisher(JointState, ping, qos.DATA)
        node.create_subscription(JointState, pong, lambda d: got.append(codec.decode(d)[0]), qos.DATA, raw=True)
        ex = EventsExecutor(context=ctx)
        ex.add_node(node)
        deadline = time.monotonic() + timeout
        blocks = [codec.encode(k + 1, np.zeros((M, len(contract.RAW_NAMES)))) for k in range(n + 1)]
        while not got:  # discovery, both ways
            if time.monotonic() > deadline:
                return float("nan")
            pub.publish(blocks[0])
            ex.spin_once(timeout_sec=0.05)
        ex.spin_once(timeout_sec=0.05)
        c0, k0 = time.process_time(), (_cpu_s(child.pid) if child else 0.0)
        for k in range(1, n + 1):
            pub.publish(blocks[k])
            while not got or got[-1] < k + 1:
                if time.monotonic() > deadline:
                    return float("nan")
                ex.spin_once(timeout_sec=0.05)
        cpu = time.process_time() - c0 + ((_cpu_s(child.pid) - k0) if child else 0.0)
        return cpu / (n * (2 if inter_process else 1))
    finally:
        if child is not None:
            child.terminate()
            try:
                child.wait(5.0)
            except subprocess.TimeoutExpired:
                child.kill()
        rclpy.try_shutdown(context=ctx)
