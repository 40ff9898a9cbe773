"""The maglev graph as child processes, without the `launch` package (what `maglev launch` starts).

The graph is described by the `/maglev/launcher` section of the parameters
file (the package's maglev.yaml by default)::

    /maglev/launcher:
      ros__parameters:
        mode: lockstep
        container: false
        rt_priority: 0       # 1-99: SCHED_FIFO for the nodes' threads (MAGLEV_RT_PRIORITY)
        nodes: [maglev_plant_sim/plate_sim, maglev_control/sensor, ...]

Each "package/executable" entry is resolved the way `ros2 run` names it: the
console_scripts entry point `executable` of the installed distribution
`package` (importlib.metadata, so it works in a venv with `pip install -e` and
in a colcon install alike). Each node runs as its own process::

    sys.executable -m <module> --ros-args -r __ns:=/maglev --params-file FILE --params-file NODE.yaml

or, with --container (or `container: true` in the section), all of them in one::

    sys.executable -m maglev_bringup.graph.container PKG/EXE ... --ros-args -r __ns:=/maglev \
        --params-file FILE --params-file NODE1.yaml --params-file NODE2.yaml ...

NODE.yaml is generated (in a temporary directory removed at stop) with the
node's own section `/maglev/<node>` holding use_sim_time (true in lockstep),
mode (plate_sim only) and the --set overrides. Not `-p name:=value`: rcl files
a `-p` under `/**`, and when FILE has a `/**` section before the node's own
section, the node's section in FILE wins over `-p` whatever the order on the
command line. A later file's node section always wins.

Python API (tests, experiment runner)::

    with Graph(mode="lockstep", overrides={"controller.kp": 4000.0}) as g:
        g.wait_ready(rclpy_node, timeout=60)   # processes alive and visible in the ROS graph
        ...
    # leaving the block stops every node (SIGINT, SIGKILL after stop_timeout)

Nothing here imports rclpy: `maglev launch --help` works without ROS, and
both launchers (this and maglev.launch.py) take the node list and the
per-node settings (:func:`node_parameters`) from here.
"""
from __future__ import annotations

import atexit
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import yaml

from maglev_msgs_py import scheduling
from maglev_msgs_py.contract import NAMESPACE, PARENT_ENV, TEARDOWN_LIMIT_S, TEARDOWN_SIGNAL

from ..config import default_path, dds_profiles_path, override_value, read_yaml
from ..errors import ConfigError

MODES = ("lockstep", "realtime")
#: the node that receives `-p mode:=<mode>` (it owns /clock in lockstep mode)
MODE_NODE = "plate_sim"
DISCOVERY_ENV = "ROS_AUTOMATIC_DISCOVERY_RANGE"
#: what the nodes get for LOCALHOST discovery, with config/fastdds_localhost.xml (see transport_env)
LOCALHOST_AS = "SYSTEM_DEFAULT"
#: Fast DDS reads its XML profiles from the file these name (the first one set); the graph's own otherwise
DDS_PROFILES_ENV = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
#: Fast DDS's choice of built-in transports (DEFAULT: shared memory and UDP; the graph's: UDPv4)
BUILTIN_TRANSPORTS_ENV = "FASTDDS_BUILTIN_TRANSPORTS"
DEFAULT_STOP_TIMEOUT = 10.0
#: the label of the one process of a graph started with container=True, and its module
CONTAINER_LABEL = "container"
CONTAINER_MODULE = "maglev_bringup.graph.container"
#: Seconds a node that SIGINT and SIGTERM did not stop is given to print its threads' stacks before SIGKILL
DUMP_WAIT_S = 0.5
#: exit statuses of a node that count as a clean stop after SIGINT/SIGTERM
_CLEAN_CODES = (0, -signal.SIGINT, -signal.SIGTERM, 128 + signal.SIGINT, 128 + signal.SIGTERM)
#: A node whose rclpy teardown outlived its watchdog (node_tools.run; its outputs were closed before it):
#: stopped, with its stacks printed and a line from the launcher.
_TEARDOWN_CODES = (-TEARDOWN_SIGNAL, 128 + TEARDOWN_SIGNAL)
_STOPPED_CODES = _CLEAN_CODES + _TEARDOWN_CODES

# ---------------------------------------------------------------- description


@dataclass(frozen=True)
class NodeSpec:
    """One node of the graph: `package/executable`, and the module `python -m` runs."""
    package: str
    executable: str
    module: str | None = None  #: resolved from the entry points when None
    name: str | None = None    #: ROS node name (default: the executable's name)

    @property
    def node_name(self) -> str:
        return self.name or self.executable

    @property
    def label(self) -> str:
        return self.node_name


@dataclass
class GraphSpec:
    mode: str
    nodes: list[NodeSpec]
    params_file: Path
    container: bool = False  #: every node in one process (maglev_bringup.graph.container)
    rt_priority: int = 0  #: SCHED_FIFO priority of the nodes' threads, 1-99; 0: the normal scheduler


def _normalise(dist_name: str) -> str:
    return re.sub(r"[-_.]+", "_", dist_name).lower()


def entry_point(package: str, executable: str) -> metadata.EntryPoint:
    """The console_scripts entry point `executable` of distribution `package` (as `ros2 run` names it)."""
    candidates = []
    for ep in metadata.entry_points(group="console_scripts"):
        if ep.name != executable:
            continue
        dist = getattr(ep, "dist", None)
        dist_name = dist.metadata["Name"] if dist is not None else None
        if dist_name is not None and _normalise(dist_name) == _normalise(package):
            return ep
        candidates.append(dist_name or "?")
    hint = f" (it exists in {', '.join(sorted(set(candidates)))})" if candidates else ""
    raise ConfigError(f"no executable {executable!r} in package {package!r}{hint}: not among the installed "
                      "console_scripts entry points; after adding it to setup.py re-run scripts/setup.sh "
                      "(or colcon build)")


def resolve_module(package: str, executable: str) -> str:
    """The module of console script `executable` of distribution `package`."""
    return entry_point(package, executable).value.split(":", 1)[0].strip()


def _launcher_section(data: Any) -> dict | None:
    if not isinstance(data, dict):
        return None
    for key, section in data.items():
        if str(key).rstrip("/").rsplit("/", 1)[-1] == "launcher" and isinstance(section, dict):
            return section.get("ros__parameters") or {}
    return None


def read_graph(params_file: str | Path | None = None) -> GraphSpec:
    """The mode and node list of the `/maglev/launcher` section (falls back to the package default)."""
    path = Path(params_file).resolve() if params_file else default_path()
    data = read_yaml(path, "parameters file")
    section = _launcher_section(data)
    if section is None or "nodes" not in section:
        if params_file is None or path == default_path():
            raise ConfigError(f"{path}: no /maglev/launcher section with a nodes list")
        section = _launcher_section(yaml.safe_load(default_path().read_text())) or {}
    mode = section.get("mode", "lockstep")
    if mode not in MODES:
        raise ConfigError(f"{path}: /maglev/launcher mode must be one of {', '.join(MODES)}; got {mode!r}")
    entries = section.get("nodes")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{path}: /maglev/launcher nodes must be a non-empty list of 'package/executable'")
    nodes = parse_nodes(entries, f"{path}: /maglev/launcher nodes")
    container = section.get("container", False)
    if not isinstance(container, bool):
        raise ConfigError(f"{path}: /maglev/launcher container must be true or false; got {container!r}")
    try:
        rt = scheduling.priority(section.get("rt_priority", 0))
    except ValueError as exc:
        raise ConfigError(f"{path}: /maglev/launcher rt_priority: {exc}") from None
    return GraphSpec(mode=mode, nodes=nodes, params_file=path, container=container, rt_priority=rt)


def parse_nodes(entries: Iterable, where: str) -> list[NodeSpec]:
    """NodeSpecs of "package/executable" entries; ConfigError (prefixed `where`) for a bad or repeated one."""
    nodes = []
    for entry in entries:
        parts = str(entry).split("/")
        if len(parts) != 2 or not all(parts):
            raise ConfigError(f"{where}: entry {entry!r} is not 'package/executable'")
        nodes.append(NodeSpec(parts[0], parts[1]))
    labels = [n.label for n in nodes]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise ConfigError(f"{where}: {', '.join(dup)} more than once")
    return nodes


def node_parameters(spec: NodeSpec, mode: str) -> dict[str, Any]:
    """Parameters the launcher sets on top of the file: use_sim_time, and mode for plate_sim."""
    params: dict[str, Any] = {"use_sim_time": mode == "lockstep"}
    if spec.executable == MODE_NODE:
        params["mode"] = mode
    return params


def format_value(value: Any) -> str:
    """A Python value as YAML text (a str is taken as YAML text already, as on the command line)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    return str(value)


def child_env(env: Mapping[str, str] | None = None, domain_id: int | None = None,
              network: bool = False, rt_priority: int = 0) -> dict[str, str]:
    """The nodes' environment: ROS_DOMAIN_ID as given, discovery LOCALHOST unless set or --network, the graph's
    Fast DDS transport (:func:`transport_env`: LOCALHOST becomes SYSTEM_DEFAULT with a profile that keeps it to
    127.0.0.1 over UDP), MAGLEV_RT_PRIORITY when `rt_priority` is 1-99 (0 leaves what `env` says), and
    contract.PARENT_ENV, this process's pid: the nodes stop when it is gone."""
    out = dict(os.environ if env is None else env)
    if rt_priority:
        out[scheduling.ENV] = str(scheduling.priority(rt_priority))
    if domain_id is not None:
        out["ROS_DOMAIN_ID"] = str(int(domain_id))
    if network:
        out[DISCOVERY_ENV] = "SUBNET"
    elif not out.get(DISCOVERY_ENV):
        out[DISCOVERY_ENV] = "LOCALHOST"
    out.update(transport_env(out))
    out["PYTHONUNBUFFERED"] = "1"  # children's lines arrive when they are written
    out[PARENT_ENV] = str(os.getpid())  # the nodes stop when this process is gone (node_tools.run)
    return out


def transport_env(env: Mapping[str, str] | None = None) -> dict[str, str]:
    """How the graph's Fast DDS transports its messages, where `env` (default os.environ) does not say otherwise.

    UDP only: Fast DDS 2.14's shared-memory transport declares the port of a process that stops reading (a
    stall, a debugger, SIGSTOP) a zombie and regenerates it, and the process, once it runs again, listens on a
    port nobody writes to: deaf until its peers restart. Unless the user named a profiles file:

    - LOCALHOST discovery: rmw_fastrtps realises it with a shared-memory and a UDP transport of its own (no
      environment variable removes the first), so the nodes get ``SYSTEM_DEFAULT`` (rmw leaves the participant
      to the profile) and config/fastdds_localhost.xml, which does what LOCALHOST means over UDP on 127.0.0.1;
    - other ranges: config/fastdds.xml and ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` (unless set).

    Both files set a heartbeat every 50 ms, so a sample lost while a node stalled is repaired within ~50 ms,
    not Fast DDS's default 3 s.
    """
    env = os.environ if env is None else env
    out = {}
    if not any(env.get(k) for k in DDS_PROFILES_ENV):
        localhost = env.get(DISCOVERY_ENV) == "LOCALHOST"
        out[DDS_PROFILES_ENV[0]] = str(dds_profiles_path(localhost))
        if localhost:
            out[DISCOVERY_ENV] = LOCALHOST_AS
    if not env.get(BUILTIN_TRANSPORTS_ENV):
        out[BUILTIN_TRANSPORTS_ENV] = "UDPv4"
    return out


def discovery(env: Mapping[str, str]) -> str:
    """The nodes' discovery range in `env` (a :func:`child_env`) as a user reads it: LOCALHOST as such."""
    value = env.get(DISCOVERY_ENV, "")
    if value == LOCALHOST_AS and Path(env.get(DDS_PROFILES_ENV[0], "")) == dds_profiles_path(localhost=True):
        return f"{DISCOVERY_ENV}=LOCALHOST (UDP on 127.0.0.1 only: config/fastdds_localhost.xml)"
    return f"{DISCOVERY_ENV}={value}"


# ---------------------------------------------------------------- processes


@dataclass
class _Child:
    """One process of the graph: a node, or (container) every node."""
    label: str
    argv: list[str]
    proc: subprocess.Popen | None = None
    threads: list[threading.Thread] = field(default_factory=list)


class Graph:
    """The maglev graph as child processes; a context manager (start on enter, stop on exit).

    graph = Graph(mode=None, params=None, overrides=None, ...)
      mode        lockstep | realtime (default: the file's /maglev/launcher mode)
      params      parameters file (default: the package's maglev.yaml)
      overrides   {"node.param": value}: that node's parameter, over the file (a str value is
                  YAML text, as after `--set node.param=`)
      nodes       list of NodeSpec or "package/executable" (default: the file's list)
      env, domain_id, network   the children's environment (see child_env)
      output      callable(label, stream, line) for every child line and launcher message
                  (default: print "[label] line" to stdout/stderr)
      exit_on_failure  stop the whole graph when a node dies on its own
      respawn     seconds after which a node that died on its own is started again (None: never),
                  as ros2 launch's respawn=True / respawn_delay
      container   True: every node in one process (maglev_bringup.graph.container; labels and pids then
                  name the one process "container"); False: a process per node; None: the file's
                  /maglev/launcher container (default false)
      rt_priority 1-99: the nodes' threads run under SCHED_FIFO at this priority (maglev_msgs_py.scheduling);
                  0: the normal scheduler; None: the file's /maglev/launcher rt_priority (default 0)
    start(); stop(sig=SIGINT, timeout) -> {label: exit code}; alive(); wait_ready(node, timeout);
    failures: [(label, exit code)] of nodes that died on their own; lines: recent output.
    """

    def __init__(self, mode: str | None = None, params: str | Path | None = None,
                 overrides: Mapping[str, Any] | None = None, nodes: Sequence[NodeSpec | str] | None = None,
                 env: Mapping[str, str] | None = None, domain_id: int | None = None, network: bool = False,
                 output: Callable[[str, str, str], None] | None = None, exit_on_failure: bool = False,
                 stop_timeout: float = DEFAULT_STOP_TIMEOUT, keep_lines: int = 5000, respawn: float | None = None,
                 container: bool | None = None, rt_priority: int | None = None):
        spec = read_graph(params)
        self.params_file = spec.params_file
        self.mode = mode or spec.mode
        if self.mode not in MODES:
            raise ConfigError(f"mode must be one of {', '.join(MODES)}; got {self.mode!r}")
        specs = []
        for n in (nodes if nodes is not None else spec.nodes):
            if isinstance(n, str):
                package, _, exe = n.partition("/")
                n = NodeSpec(package, exe)
            specs.append(n)
        self.nodes: list[NodeSpec] = specs
        try:
            self.rt_priority = spec.rt_priority if rt_priority is None else scheduling.priority(rt_priority)
        except ValueError as exc:
            raise ConfigError(f"--rt-priority: {exc}") from None
        self.env = child_env(env, domain_id, network, self.rt_priority)
        self.output = output or _print_line
        self.exit_on_failure = exit_on_failure
        self.respawn = respawn
        self.stop_timeout = stop_timeout
        self.lines: deque[str] = deque(maxlen=keep_lines)
        self.failures: list[tuple[str, int]] = []
        self.failed = threading.Event()  #: set when a node died on its own
        self.clean_stop: bool | None = None
        self._lock = threading.Lock()
        self._stopping = False
        labels = [s.label for s in specs]
        self.parameters: dict[str, dict[str, str]] = {  #: {label: {param: YAML text}} over the file
            s.label: {k: format_value(v) for k, v in node_parameters(s, self.mode).items()} for s in specs}
        for key, value in (overrides or {}).items():
            node, _, param = key.partition(".")
            if node not in self.parameters:
                raise ConfigError(f"--set {key}=...: no node {node!r} in the graph ({', '.join(labels)})")
            self.parameters[node][param] = text = format_value(value)
            override_value(key, text)
        self.container = spec.container if container is None else bool(container)
        modules = {s.label: s.module or resolve_module(s.package, s.executable) for s in specs}
        self._dir = Path(tempfile.mkdtemp(prefix="maglev-launch-"))
        atexit.register(self.cleanup)
        node_files = {}
        for s in specs:
            node_files[s.label] = node_file = self._dir / f"{s.label}.yaml"
            lines = [f"# generated by maglev launch: {NAMESPACE}/{s.node_name} parameters over {self.params_file}",
                     f"{NAMESPACE}/{s.node_name}:", "  ros__parameters:"]
            lines += [f"    {k}: {v}" for k, v in self.parameters[s.label].items()]
            node_file.write_text("\n".join(lines) + "\n")

        def ros_args(labels):
            files = [a for label in labels for a in ("--params-file", str(node_files[label]))]
            return ["--ros-args", "-r", f"__ns:={NAMESPACE}", "--params-file", str(self.params_file), *files]
        if self.container:
            argv = [sys.executable, "-m", CONTAINER_MODULE, *(f"{s.package}/{s.executable}" for s in specs),
                    *ros_args(labels)]
            self._children = [_Child(CONTAINER_LABEL, argv)]
        else:
            self._children = [_Child(s.label, [sys.executable, "-m", modules[s.label], *ros_args([s.label])])
                              for s in specs]

    # -- command lines

    def cleanup(self) -> None:
        """Kill what is left of the graph and remove its temporary files (also at exit)."""
        self._kill_leftovers()
        shutil.rmtree(self._dir, ignore_errors=True)

    def commands(self) -> dict[str, list[str]]:
        return {c.label: list(c.argv) for c in self._children}

    @property
    def domain_id(self) -> str:
        return self.env.get("ROS_DOMAIN_ID", "0")

    # -- output

    def _emit(self, label: str, stream: str, line: str) -> None:
        with self._lock:
            self.lines.append(f"[{label}] {line}")
        try:
            self.output(label, stream, line)
        except Exception:  # noqa: BLE001 - a broken sink must not kill the reader
            pass

    def say(self, line: str) -> None:
        """A launcher message (stderr, prefixed [launch])."""
        self._emit("launch", "stderr", line)

    def _reader(self, label: str, stream_name: str, stream) -> None:
        for raw in iter(stream.readline, b""):
            self._emit(label, stream_name, raw.decode("utf-8", "replace").rstrip("\r\n"))
        stream.close()

    def _waiter(self, child: _Child) -> None:
        code = child.proc.wait()
        with self._lock:
            stopping = self._stopping
        for t in child.threads:  # its last lines come before the report
            t.join(timeout=5.0)
        if not stopping:
            self.failures.append((child.label, code))
            respawn = self.respawn is not None and not self.exit_on_failure
            self.say(f"{child.label} exited on its own with code {code}"
                     + ("; stopping the graph (--exit-on-failure)" if self.exit_on_failure else
                        f"; respawning it in {self.respawn:g} s" if respawn else "; the other nodes keep running"))
            self.failed.set()
            if self.exit_on_failure:
                threading.Thread(target=self.stop, daemon=True).start()
            elif respawn:
                time.sleep(self.respawn)
                with self._lock:
                    if self._stopping:
                        return
                    self._spawn(child)
                self.say(f"respawned {child.label} (pid {child.proc.pid})")

    # -- lifecycle

    def start(self) -> "Graph":
        if any(c.proc is not None for c in self._children):
            raise RuntimeError("graph already started")
        for child in self._children:
            self._spawn(child)
        return self

    def _spawn(self, child: _Child) -> None:
        # own process group: a terminal's Ctrl-C reaches only the launcher, which forwards it once
        child.proc = subprocess.Popen(child.argv, env=self.env, stdin=subprocess.DEVNULL,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, process_group=0)
        child.threads = []
        for name, stream in (("stdout", child.proc.stdout), ("stderr", child.proc.stderr)):
            t = threading.Thread(target=self._reader, args=(child.label, name, stream), daemon=True)
            t.start()
            child.threads.append(t)
        threading.Thread(target=self._waiter, args=(child,), daemon=True).start()

    def pids(self) -> dict[str, int]:
        return {c.label: c.proc.pid for c in self._children if c.proc is not None}

    def returncodes(self) -> dict[str, int | None]:
        return {c.label: (c.proc.poll() if c.proc else None) for c in self._children}

    def alive(self) -> bool:
        """True while every node process is running."""
        return bool(self._children) and all(c.proc is not None and c.proc.poll() is None for c in self._children)

    def any_alive(self) -> bool:
        return any(c.proc is not None and c.proc.poll() is None for c in self._children)

    def missing(self, node) -> list[str]:
        """Nodes not (yet) visible in the ROS graph as seen by the rclpy `node`."""
        seen = {(ns.rstrip("/") or "/", name) for name, ns in node.get_node_names_and_namespaces()}
        return [n.node_name for n in self.nodes if (NAMESPACE, n.node_name) not in seen]

    def wait_ready(self, node, timeout: float = 60.0, poll: float = 0.2) -> None:
        """Wait until every process runs and every node is in the ROS graph seen by rclpy `node`.

        Raises RuntimeError at once if a process died, TimeoutError (naming the
        missing nodes) after `timeout` seconds. A name shows in the graph while
        the node's constructor still runs; to know that a node answers, call one
        of its services (tests: graph_harness.TestNode.wait_responsive).
        """
        deadline = time.monotonic() + timeout
        while True:
            dead = {k: v for k, v in self.returncodes().items() if v is not None}
            if dead:
                raise RuntimeError(f"maglev graph: node process(es) exited before ready: {dead}")
            missing = self.missing(node)
            if not missing:
                return
            if time.monotonic() > deadline:
                raise TimeoutError(f"maglev graph: after {timeout:.0f} s these nodes are still not in the "
                                   f"ROS graph (domain {self.domain_id}): {', '.join(missing)}")
            time.sleep(poll)

    def send_signal(self, sig: int) -> None:
        for c in self._children:
            if c.proc is not None and c.proc.poll() is None:
                try:
                    c.proc.send_signal(sig)
                except ProcessLookupError:
                    pass

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def stop(self, sig: int = signal.SIGINT, timeout: float | None = None) -> dict[str, int | None]:
        """Send `sig` to every node, SIGTERM to those still running after timeout/2, SIGUSR1 (a maglev node then
        prints its threads' stacks: where it is stuck) and SIGKILL after timeout.

        Returns {label: exit code}; sets `clean_stop` (no node needed SIGKILL and
        each exited with a normal status, or by its teardown watchdog after closing its outputs: then a
        line says so). Idempotent. The second signal is
        there because a node can lose the first one: a SIGINT that arrives while it still imports, before
        node_tools.run installs its handlers, was once swallowed there (1 in 750 stops under load); by the
        SIGTERM the handlers are in place.
        """
        timeout = self.stop_timeout if timeout is None else timeout
        with self._lock:
            first = not self._stopping
            self._stopping = True
        start = time.monotonic()
        if first:
            self.send_signal(sig)
        for fraction, last in ((0.5, False), (1.0, True)):
            deadline = start + fraction * timeout
            for c in self._children:
                if c.proc is None:
                    continue
                try:
                    c.proc.wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
            late = [c for c in self._children if c.proc is not None and c.proc.poll() is None]
            if first and late and not last:
                self.say(f"still running after {fraction * timeout:.0f} s: "
                         f"{', '.join(c.label for c in late)}; sending SIGTERM")
                for c in late:
                    try:
                        c.proc.send_signal(signal.SIGTERM)
                    except ProcessLookupError:
                        pass
        late = [c for c in self._children if c.proc is not None and c.proc.poll() is None]
        if first and late:  # where are they stuck? a maglev node prints its threads' stacks on SIGUSR1 (node_tools.run)
            self.say(f"still running after {timeout:.0f} s: {', '.join(c.label for c in late)}; their threads "
                     "(SIGUSR1), then SIGKILL")
            for c in late:
                try:
                    c.proc.send_signal(signal.SIGUSR1)
                except ProcessLookupError:
                    pass
            time.sleep(DUMP_WAIT_S)
        killed = []
        for c in self._children:
            if c.proc is not None and c.proc.poll() is None:
                killed.append(c.label)
                c.proc.kill()
        for c in self._children:
            if c.proc is not None:
                c.proc.wait()
                for t in c.threads:
                    t.join(timeout=2.0)
        if first:
            shutil.rmtree(self._dir, ignore_errors=True)
        if killed and first:
            self.say(f"killed after {timeout:.0f} s: {', '.join(killed)}")
        codes = self.returncodes()
        if first:
            failed = {lab for lab, _ in self.failures}
            hung = [lab for lab, code in codes.items() if lab not in failed and code in _TEARDOWN_CODES]
            if hung:
                self.say(f"{', '.join(hung)}: rclpy's teardown did not return within {TEARDOWN_LIMIT_S:g} s after "
                         "the outputs were closed; the node's watchdog ended it (its threads' stacks above)")
            self.clean_stop = not killed and all(
                code in _STOPPED_CODES for lab, code in codes.items() if lab not in failed)
            bad = {lab: code for lab, code in codes.items() if lab not in failed and lab not in killed
                   and code not in _STOPPED_CODES}
            if bad:
                self.say("stopped with unexpected exit codes: " + ", ".join(f"{k} {v}" for k, v in bad.items()))
        return codes

    def _kill_leftovers(self) -> None:
        for c in self._children:
            if c.proc is not None and c.proc.poll() is None:
                c.proc.kill()

    def __enter__(self) -> "Graph":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


_print_lock = threading.Lock()


def _print_line(label: str, stream: str, line: str) -> None:
    out = sys.stderr if stream == "stderr" else sys.stdout
    with _print_lock:
        out.write(f"[{label}] {line}\n")
        out.flush()
