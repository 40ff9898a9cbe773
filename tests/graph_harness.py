"""Helpers for tests that run the maglev graph (a plain module, not a test file).

Every graph test runs on a private ROS domain, discovers on this machine only,
and waits for conditions with generous timeouts (2 cores, latency tails of
tens of ms: never assert tight timing)::

    from graph_harness import GraphProcess, TestNode, unique_domain_id
    from maglev_msgs_py import contract, qos
    from sensor_msgs.msg import JointState

    def test_something():
        dom = unique_domain_id()
        with GraphProcess(mode="lockstep", overrides={"controller.kp": 4000.0}, domain_id=dom) as graph, \\
                TestNode(dom) as t:
            graph.wait_ready(t, timeout=60)                      # all nodes in /maglev
            currents = t.subscribe_collect(contract.CURRENTS, JointState, qos.DATA)
            t.wait_for(lambda: len(currents) >= 10, 30, "10 current messages")
            ok, reason = t.set_param("controller", "kp", 6000)   # like `ros2 param set`
            assert ok, reason
            assert t.get_param("controller", "kp") == 6000.0
            ok, message = t.call_trigger(contract.CLEAR_FAULTS)

Pieces:

- ``unique_domain_id()``: a ROS_DOMAIN_ID in 1..101, different on every call
  and in every process (start from pid and time; each id is reserved with a
  lock file in the temp dir for the life of the process, so concurrent test
  runs on this machine do not collide). ``MAGLEV_TEST_DOMAIN_ID=<n>`` in the
  environment forces that id.
- ``ros_env(domain_id)``: a copy of os.environ for child processes on that
  domain with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.
- ``GraphProcess``: ``maglev launch`` as a subprocess (mode, params file,
  ``overrides={"node.param": value}``, extra CLI args) on the given domain;
  ``wait_ready(test_node)`` (every node in the graph and answering a
  parameter request), ``wait_output(text)``, ``output()``,
  ``stop(sig)`` -> exit status. Leaving the ``with`` block stops it (SIGINT,
  then SIGKILL of the launcher and its nodes by pid) and prints its output
  when the block raised, so a failing test shows what the nodes said.
- ``TestNode``: an rclpy context bound to the domain inside the test process,
  one node spun by a MultiThreadedExecutor in a background thread;
  ``wait_for(predicate, timeout, what)`` (raises WaitTimeout, an
  AssertionError, naming `what`), ``subscribe_collect(topic, type, qos)`` ->
  a list that fills, ``call_trigger(service)`` -> (success, message), and the
  parameter services `ros2 param` uses (AsyncParameterClient):
  ``set_param(node, name, value)`` -> (ok, reason), ``get_param``,
  ``list_params``, ``describe_param``. `node` is "controller" (in /maglev) or a
  full name "/maglev/controller".
"""
from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

NAMESPACE = "/maglev"
DOMAIN_RANGE = range(1, 102)  # 1..101: valid for Fast DDS with the default port ranges on Linux
_LOCK_DIR = Path(tempfile.gettempdir()) / "maglev-ros-domains"
_held: dict[int, int] = {}  # domain id -> fd of its lock file (kept open for the life of the process)
_held_order: list[int] = []
_calls = [0]


# ---------------------------------------------------------------- domains and environment


def unique_domain_id() -> int:
    """A ROS_DOMAIN_ID in 1..101 that no other process using this helper holds (env override: MAGLEV_TEST_DOMAIN_ID)."""
    forced = os.environ.get("MAGLEV_TEST_DOMAIN_ID")
    if forced:
        return int(forced)
    _LOCK_DIR.mkdir(parents=True, exist_ok=True)
    n = len(DOMAIN_RANGE)
    _calls[0] += 1
    start = (os.getpid() * 7919 + time.time_ns() // 1_000_000 + 37 * _calls[0]) % n
    for k in range(n):
        dom = DOMAIN_RANGE[(start + k) % n]
        if dom in _held:
            continue
        fd = os.open(_LOCK_DIR / f"{dom}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _held[dom] = fd
        _held_order.append(dom)
        return dom
    if _held_order:  # every id taken: reuse the oldest of our own
        dom = _held_order.pop(0)
        _held_order.append(dom)
        return dom
    raise RuntimeError("every ROS domain id 1..101 is reserved by other processes")


def ros_env(domain_id: int, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment for a child process on `domain_id`, discovering on this machine only."""
    env = dict(os.environ if base is None else base)
    env["ROS_DOMAIN_ID"] = str(int(domain_id))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.pop("ROS_STATIC_PEERS", None)
    env["PYTHONUNBUFFERED"] = "1"
    return env


class WaitTimeout(AssertionError):
    """A condition a test waited for did not come true in time."""


def wait_for(predicate: Callable[[], Any], timeout: float, what: str, poll: float = 0.05,
             detail: Callable[[], str] | None = None):
    """Poll `predicate` until it returns something truthy (returned); WaitTimeout naming `what` otherwise."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            extra = f": {detail()}" if detail is not None else ""
            raise WaitTimeout(f"timed out after {timeout:g} s waiting for {what}{extra}")
        time.sleep(poll)


def full_name(node: str) -> str:
    return node if node.startswith("/") else f"{NAMESPACE}/{node}"


# ---------------------------------------------------------------- processes


def _children_of(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[-1].split()
        if len(fields) > 1 and int(fields[1]) == pid:
            out.append(int(entry))
    return out


def descendants(pid: int) -> list[int]:
    """Pids of every process below `pid` (read from /proc)."""
    out, todo = [], [pid]
    while todo:
        kids = _children_of(todo.pop())
        out += kids
        todo += kids
    return out


def _kill_pids(pids: Iterable[int]) -> None:
    for p in pids:
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass


def format_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    return repr(value) if isinstance(value, (int, float)) else str(value)


class GraphProcess:
    """`maglev launch` in a subprocess on a private domain; a context manager.

    GraphProcess(mode=None, params=None, overrides=None, domain_id=None, args=(), env=None)
      overrides  {"controller.kp": 4000.0} -> --set controller.kp=4000.0
      args       extra `maglev launch` arguments (e.g. ["--exit-on-failure"])
      domain_id  default: unique_domain_id()
    """

    def __init__(self, mode: str | None = None, params: str | Path | None = None,
                 overrides: Mapping[str, Any] | None = None, domain_id: int | None = None,
                 args: Sequence[str] = (), env: Mapping[str, str] | None = None,
                 nodes: Sequence[str] | None = None, stop_timeout: float = 30.0):
        self.domain_id = unique_domain_id() if domain_id is None else domain_id
        self.params = str(params) if params else None
        self.argv = [sys.executable, "-m", "maglev_bringup.cli", "launch"]
        if mode:
            self.argv += ["--mode", mode]
        if self.params:
            self.argv += ["--params", self.params]
        for key, value in (overrides or {}).items():
            self.argv += ["--set", f"{key}={format_value(value)}"]
        self.argv += list(args)
        self.env = ros_env(self.domain_id, env)
        self.stop_timeout = stop_timeout
        if nodes is None:
            from maglev_bringup.graph.launcher import read_graph
            nodes = [n.node_name for n in read_graph(self.params).nodes]
        self.nodes = list(nodes)  #: node names expected in /maglev
        self.proc: subprocess.Popen | None = None
        self._lines: list[str] = []
        self._lock = threading.Lock()
        self._reader: threading.Thread | None = None

    def start(self) -> "GraphProcess":
        # own session: signals we send reach the launcher only; it forwards them to the nodes
        self.proc = subprocess.Popen(self.argv, env=self.env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        return self

    def _read(self) -> None:
        for raw in iter(self.proc.stdout.readline, b""):
            with self._lock:
                self._lines.append(raw.decode("utf-8", "replace").rstrip("\n"))
        self.proc.stdout.close()

    def lines(self) -> list[str]:
        with self._lock:
            return list(self._lines)

    def output(self) -> str:
        return "\n".join(self.lines())

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def wait_output(self, text: str, timeout: float = 30.0, since: int = 0) -> str:
        """Wait for an output line containing `text` (among the lines from number `since` on); returns it."""
        def found():
            return next((ln for ln in self.lines()[since:] if text in ln), None)
        return wait_for(found, timeout, f"output line containing {text!r}", detail=self._tail)

    def _tail(self, n: int = 40) -> str:
        return "launcher output (last lines):\n" + "\n".join(self.lines()[-n:])

    def missing(self, test_node: "TestNode") -> list[str]:
        seen = test_node.node_names()
        return [n for n in self.nodes if f"{NAMESPACE}/{n}" not in seen]

    def wait_ready(self, test_node: "TestNode", timeout: float = 60.0, responsive: bool = True) -> None:
        """Wait until every node of the graph is visible from `test_node` (fails early if the launcher exits).

        responsive: also wait until each node answers a parameter request. A node's
        name shows in the graph while its constructor still runs; an answer means
        it is constructed and spinning.
        """
        deadline = time.monotonic() + timeout

        def ready():
            if not self.alive():
                raise AssertionError(f"maglev launch exited with {self.proc.returncode} before the graph was "
                                     f"ready\n{self._tail(80)}")
            return not self.missing(test_node)
        wait_for(ready, timeout, f"nodes {', '.join(self.nodes)} in {NAMESPACE} (domain {self.domain_id})",
                 poll=0.2, detail=lambda: f"missing {self.missing(test_node)}\n{self._tail()}")
        if responsive:
            try:
                test_node.wait_responsive(self.nodes, max(1.0, deadline - time.monotonic()))
            except WaitTimeout as exc:
                raise WaitTimeout(f"{exc}\n{self._tail()}") from None

    def send_signal(self, sig: int) -> None:
        if self.alive():
            self.proc.send_signal(sig)

    def stop(self, sig: int = signal.SIGINT, timeout: float | None = None) -> int | None:
        """Signal the launcher, wait, then SIGKILL it and its nodes by pid; its exit status."""
        if self.proc is None:
            return None
        timeout = self.stop_timeout if timeout is None else timeout
        if self.proc.poll() is None:
            kids = descendants(self.proc.pid)
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                kids = sorted(set(kids) | set(descendants(self.proc.pid)))
                self.proc.kill()
                self.proc.wait()
                _kill_pids(kids)
                with self._lock:
                    self._lines.append(f"[graph_harness] launcher did not stop within {timeout:g} s: killed")
        if self._reader is not None:
            self._reader.join(timeout=5.0)
        return self.proc.returncode

    def dump(self, file=None) -> None:
        print(f"----- maglev launch output (domain {self.domain_id}): {' '.join(self.argv)}", file=file or sys.stderr)
        print(self.output(), file=file or sys.stderr)
        print("----- end of maglev launch output", file=file or sys.stderr)

    def __enter__(self) -> "GraphProcess":
        return self.start()

    def __exit__(self, exc_type, exc, tb) -> None:
        self.stop()
        if exc_type is not None:
            self.dump()


# ---------------------------------------------------------------- the test's own ROS node


class TestNode:
    """An rclpy node on `domain_id` inside the test process, spun in a background thread."""

    __test__ = False  # not a pytest test class

    def __init__(self, domain_id: int, name: str = "maglev_test", namespace: str = "/", threads: int = 2):
        import rclpy
        from rclpy.executors import MultiThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # rmw reads it at init: tests stay on this machine
        self.domain_id = domain_id
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f"{name}_{os.getpid()}_{domain_id}", namespace=namespace, context=self.context)
        self.executor = MultiThreadedExecutor(num_threads=threads, context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True, name=f"TestNode-{domain_id}")
        self._thread.start()
        self._keep: list[Any] = []  # subscriptions and clients
        self._param_clients: dict[str, Any] = {}
        self._trigger_clients: dict[str, Any] = {}

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException
        try:
            while not self._stop.is_set():
                self.executor.spin_once(timeout_sec=0.1)
        except ExternalShutdownException:
            pass

    def close(self) -> None:
        """Stop the spinning thread first, then the executor, the node and the context. (Shut down while the thread
        still waited in it, the executor dropped its guard condition under the thread: "AttributeError: 'NoneType'
        object has no attribute 'handle'" in the thread, a pytest warning, once in a fresh run, 2026-12-18.)"""
        import rclpy
        self._stop.set()
        self._thread.join(timeout=5.0)
        # rclpy Jazzy's Executor.shutdown destroys its guard condition without waiting for the callbacks in flight
        # (it tests `not self._is_shutdown` after setting it): a handler the last spin_once gave the pool then fails
        # on that guard ("cannot use Destroyable", printed as an exception never retrieved). So the pool first.
        self.executor._executor.shutdown(wait=True)
        try:
            self.executor.shutdown(timeout_sec=5.0)
        finally:
            self.node.destroy_node()
            rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> "TestNode":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- waiting and the graph

    def wait_for(self, predicate: Callable[[], Any], timeout: float = 30.0, what: str = "condition",
                 poll: float = 0.05, detail: Callable[[], str] | None = None):
        return wait_for(predicate, timeout, what, poll, detail)

    def node_names(self) -> set[str]:
        """Full names ("/maglev/sensor") of the nodes this node sees."""
        return {(ns.rstrip("/") + "/" + name) for name, ns in self.node.get_node_names_and_namespaces()}

    def wait_nodes(self, names: Iterable[str], timeout: float = 60.0) -> None:
        want = {full_name(n) for n in names}
        self.wait_for(lambda: want <= self.node_names(), timeout, f"nodes {sorted(want)}",
                      poll=0.2, detail=lambda: f"missing {sorted(want - self.node_names())}")

    def wait_responsive(self, names: Iterable[str], timeout: float = 60.0) -> None:
        """Wait until each node answers list_parameters (constructed and spinning)."""
        deadline = time.monotonic() + timeout
        for name in names:
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise WaitTimeout(f"timed out after {timeout:g} s waiting for {full_name(name)} to answer "
                                      "a parameter request")
                try:
                    self.list_params(name, timeout=min(left, 5.0))
                    break
                except WaitTimeout:
                    continue

    def _result(self, future, timeout: float, what: str):
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout):
            future.cancel()
            raise WaitTimeout(f"timed out after {timeout:g} s waiting for {what}")
        exc = future.exception()
        if exc is not None:
            raise exc
        return future.result()

    # -- topics and services

    def subscribe_collect(self, topic: str, msg_type, qos=None, raw: bool = False) -> list:
        """Subscribe and return the list the messages are appended to (raw=True: serialized bytes)."""
        from rclpy.qos import QoSProfile
        qos = qos if qos is not None else QoSProfile(depth=1000)
        out: list = []
        sub = self.node.create_subscription(msg_type, topic, out.append, qos, raw=raw)
        self._keep.append(sub)
        return out

    def publisher(self, topic: str, msg_type, qos=None):
        from rclpy.qos import QoSProfile
        pub = self.node.create_publisher(msg_type, topic, qos if qos is not None else QoSProfile(depth=10))
        self._keep.append(pub)
        return pub

    def call_trigger(self, service: str, timeout: float = 15.0) -> tuple[bool, str]:
        """Call a std_srvs/Trigger service; (success, message)."""
        from std_srvs.srv import Trigger
        client = self._trigger_clients.get(service)
        if client is None:
            client = self._trigger_clients[service] = self.node.create_client(Trigger, service)
        if not client.wait_for_service(timeout_sec=timeout):
            raise WaitTimeout(f"service {service} not available after {timeout:g} s")
        response = self._result(client.call_async(Trigger.Request()), timeout, f"a response from {service}")
        return bool(response.success), response.message

    # -- parameters (the services `ros2 param` calls)

    def param_client(self, node: str, timeout: float = 15.0):
        from rclpy.parameter_client import AsyncParameterClient
        name = full_name(node)
        client = self._param_clients.get(name)
        if client is None:
            client = self._param_clients[name] = AsyncParameterClient(self.node, name)
        if not client.wait_for_services(timeout_sec=timeout):
            raise WaitTimeout(f"parameter services of {name} not available after {timeout:g} s")
        return client

    def set_param(self, node: str, name: str, value: Any, timeout: float = 15.0) -> tuple[bool, str]:
        """Like `ros2 param set`: the value's Python type gives the parameter type (5 -> INTEGER)."""
        from rclpy.parameter import Parameter
        client = self.param_client(node, timeout)
        response = self._result(client.set_parameters([Parameter(name, value=value)]), timeout,
                                f"set_parameters on {full_name(node)}")
        result = response.results[0]
        return bool(result.successful), result.reason

    def set_params(self, node: str, values: Mapping[str, Any], atomically: bool = True,
                   timeout: float = 15.0) -> tuple[bool, str]:
        """Several parameters in one request (atomically: all or nothing)."""
        from rclpy.parameter import Parameter
        client = self.param_client(node, timeout)
        params = [Parameter(k, value=v) for k, v in values.items()]
        call = client.set_parameters_atomically if atomically else client.set_parameters
        response = self._result(call(params), timeout, f"set_parameters on {full_name(node)}")
        if atomically:
            return bool(response.result.successful), response.result.reason
        bad = [r.reason for r in response.results if not r.successful]
        return not bad, "; ".join(bad)

    def get_param(self, node: str, name: str, timeout: float = 15.0) -> Any:
        """The parameter's value as Python (arrays as lists); KeyError if it is not set."""
        from rcl_interfaces.msg import ParameterType
        from rclpy.parameter import parameter_value_to_python
        client = self.param_client(node, timeout)
        response = self._result(client.get_parameters([name]), timeout, f"get_parameters on {full_name(node)}")
        if not response.values or response.values[0].type == ParameterType.PARAMETER_NOT_SET:
            raise KeyError(f"{full_name(node)} has no parameter {name!r}")
        value = parameter_value_to_python(response.values[0])
        return list(value) if not isinstance(value, (str, bytes)) and hasattr(value, "__len__") else value

    def list_params(self, node: str, prefixes: Sequence[str] | None = None, timeout: float = 15.0) -> list[str]:
        client = self.param_client(node, timeout)
        response = self._result(client.list_parameters(list(prefixes) if prefixes else None), timeout,
                                f"list_parameters on {full_name(node)}")
        return sorted(response.result.names)

    def describe_param(self, node: str, name: str, timeout: float = 15.0):
        """The rcl_interfaces/ParameterDescriptor (description, ranges, read_only)."""
        client = self.param_client(node, timeout)
        response = self._result(client.describe_parameters([name]), timeout,
                                f"describe_parameters on {full_name(node)}")
        if not response.descriptors:
            raise KeyError(f"{full_name(node)} has no parameter {name!r}")
        return response.descriptors[0]
