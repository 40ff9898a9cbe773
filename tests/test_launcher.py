"""`maglev launch` and the Graph API: processes, namespace, parameters, domain isolation, signals, failures.

Most tests run a throwaway graph: tests/fixtures/dummy_node.py behind a
generated distribution `maglev_dummy` whose console_scripts entry points name
it (so the launcher resolves "package/executable" exactly as for the real
nodes). One smoke test starts the real graph from the package's maglev.yaml.
"""
from __future__ import annotations

import importlib.util
import os
import py_compile
import signal
import subprocess
import sys
import time
import types
from pathlib import Path

import pytest
import yaml

from graph_harness import GraphProcess, TestNode, descendants, ros_env, unique_domain_id

from maglev_bringup.graph import launcher
from maglev_bringup.config import default_path
from maglev_bringup.errors import ConfigError
from maglev_msgs_py import scheduling
from maglev_msgs_py.contract import TEARDOWN_SIGNAL

HERE = Path(__file__).resolve().parent
FIXTURES = HERE / "fixtures"
LAUNCH_FILE = HERE.parent / "src" / "maglev_bringup" / "launch" / "maglev.launch.py"
DUMMY_EXES = ("plate_sim", "alpha", "beta")
READY_TIMEOUT = 60.0
STOP_BOUND = 30.0  # generous: a clean stop takes about a second here


@pytest.fixture(scope="module")
def dummy_site(tmp_path_factory) -> Path:
    """A directory with the distribution maglev_dummy: executables plate_sim, alpha, beta -> dummy_node."""
    site = tmp_path_factory.mktemp("site")
    info = site / "maglev_dummy-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: maglev_dummy\nVersion: 0.1.0\n")
    eps = ["[console_scripts]"]
    for exe in DUMMY_EXES:
        (site / f"fake_{exe}.py").write_text(
            f"import sys\nfrom dummy_node import main\nif __name__ == '__main__':\n    sys.exit(main({exe!r}))\n")
        eps.append(f"{exe} = fake_{exe}:main")
    (info / "entry_points.txt").write_text("\n".join(eps) + "\n")
    return site


@pytest.fixture(scope="module")
def dummy_params(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("params") / "dummy.yaml"
    path.write_text(yaml.safe_dump({
        # use_sim_time in /** and value in the node's own section: the launcher's settings still win
        "/**": {"ros__parameters": {"fs": 32000.0, "use_sim_time": True}},
        "/maglev/alpha": {"ros__parameters": {"value": 2.5}},
        "/maglev/launcher": {"ros__parameters": {
            "mode": "realtime", "nodes": [f"maglev_dummy/{e}" for e in DUMMY_EXES]}},
    }))
    return path


@pytest.fixture
def dummy_env(dummy_site, monkeypatch):
    """PYTHONPATH with the dummy distribution, for the launcher and its children (and this process)."""
    path = os.pathsep.join([str(dummy_site), str(FIXTURES), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    monkeypatch.setenv("PYTHONPATH", path)
    monkeypatch.syspath_prepend(str(dummy_site))
    return dict(os.environ)


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[0]
    except OSError:
        return True
    return state == "Z"


# ---------------------------------------------------------------- without ROS


def test_help_works_without_ros(tmp_path):
    """`maglev launch --help` documents the options and the environment even if rclpy cannot be imported."""
    poison = tmp_path / "poison" / "rclpy"
    poison.mkdir(parents=True)
    (poison / "__init__.py").write_text("raise ImportError('rclpy must not be imported by --help')\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(poison.parent), os.environ.get("PYTHONPATH", "")]))
    for argv in (["-m", "maglev_bringup.cli", "launch", "--help"],):
        r = subprocess.run([sys.executable, *argv], env=env, capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        for text in ("--mode", "lockstep", "realtime", "--params", "--network", "--set", "NODE.PARAM=VALUE",
                     "ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST", "SUBNET", "--exit-on-failure"):
            assert text in r.stdout, f"{text!r} missing from {' '.join(argv)}"


def test_default_yaml_lists_the_graph():
    from maglev_msgs_py import contract
    g = launcher.read_graph()
    assert g.mode in launcher.MODES
    assert [n.node_name for n in g.nodes] == list(contract.NODES)
    assert [(n.package, n.executable) for n in g.nodes] == [
        ("maglev_plant_sim", "plate_sim"), ("maglev_control", "sensor"), ("maglev_control", "estimator"),
        ("maglev_control", "controller"), ("maglev_control", "allocator")]


def test_command_lines(dummy_env, dummy_params):
    g = launcher.Graph(mode="lockstep", params=dummy_params, overrides={"alpha.value": 7, "beta.flag": True,
                                                                        "beta.gains": [1.5, 2.0]})
    cmds = g.commands()
    assert list(cmds) == list(DUMMY_EXES)
    for label, argv in cmds.items():
        assert argv[:3] == [sys.executable, "-m", f"fake_{label}"]
        ros = argv[argv.index("--ros-args"):]
        assert ros[1:3] == ["-r", "__ns:=/maglev"]
        files = [ros[i + 1] for i, a in enumerate(ros) if a == "--params-file"]
        assert files[0] == str(dummy_params.resolve()) and len(files) == 2
        node_file = yaml.safe_load(Path(files[1]).read_text())  # the node's own section, after the file
        assert list(node_file) == [f"/maglev/{label}"]
        params = node_file[f"/maglev/{label}"]["ros__parameters"]
        assert params["use_sim_time"] is True
        assert params.get("mode") == ("lockstep" if label == "plate_sim" else None)
    assert g.parameters["alpha"]["value"] == "7" and "value" not in g.parameters["beta"]
    assert g.parameters["beta"]["flag"] == "true" and g.parameters["beta"]["gains"] == "[1.5, 2.0]"
    realtime = launcher.Graph(params=dummy_params).parameters  # the file's mode
    assert realtime["alpha"] == {"use_sim_time": "false"}
    assert realtime["plate_sim"] == {"use_sim_time": "false", "mode": "realtime"}
    g.stop()
    assert not Path(files[1]).exists()  # the generated files go with the graph


#: how a node that was asked to stop exits: 0, by SIGINT, or by its teardown watchdog (node_tools.run)
STOPPED = (0, -signal.SIGINT, -TEARDOWN_SIGNAL)


def _stopped(exe: str, out: str) -> bool:
    """Whether the launcher's output `out` shows node `exe` stopped: its own last line, or the launcher's word that
    rclpy's teardown hung in the middleware and the node's watchdog ended it (a clean stop too: the outputs were
    closed first; seen once in a full run, 2026-12-19, fc34, in a dummy node's destroy_node)."""
    return f"[{exe}] {exe}: stopped" in out or f"[launch] {exe}: rclpy's teardown did not return" in out


def _children(pid: int) -> list[int]:
    """The pids whose parent is `pid` (/proc)."""
    out = []
    for entry in os.listdir("/proc"):
        try:
            if entry.isdigit() and int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[-1].split()[1]) == pid:
                out.append(int(entry))
        except (OSError, ValueError, IndexError):
            continue
    return out


def _threads(pid: int) -> list[str]:
    """The names of a process's threads (/proc/PID/task/*/comm)."""
    names = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            names.append((task / "comm").read_text().strip())
        except OSError:
            continue
    return names


def test_discovery_environment():
    """LOCALHOST by default (as SYSTEM_DEFAULT with the localhost profile, below), the user's range else."""
    env = launcher.child_env({})
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
    assert launcher.discovery(env).startswith("ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (UDP on 127.0.0.1 only")
    user = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF", "ROS_DOMAIN_ID": "17"}
    assert launcher.discovery(launcher.child_env(user)) == "ROS_AUTOMATIC_DISCOVERY_RANGE=OFF"
    assert launcher.child_env(user)["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "OFF"
    assert launcher.child_env(user)["ROS_DOMAIN_ID"] == "17"
    assert launcher.child_env(user, network=True)["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    assert launcher.child_env(user, domain_id=5)["ROS_DOMAIN_ID"] == "5"


def test_the_graph_gets_its_fast_dds_transport_unless_the_user_chose_one():
    """A 50 ms heartbeat (a sample lost in a stall is repaired before the plate trips) and UDP only (a process
    that stalled does not come back deaf): LOCALHOST discovery as SYSTEM_DEFAULT with config/fastdds_localhost.xml
    (rmw_fastrtps's own LOCALHOST always adds shared memory), the other ranges with config/fastdds.xml and the
    built-in UDPv4; each unless the environment says otherwise."""
    env = launcher.child_env({})
    path = Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"])
    text = path.read_text()
    assert path.name == "fastdds_localhost.xml" and "<heartbeatPeriod>" in text
    assert "<useBuiltinTransports>false</useBuiltinTransports>" in text and "<type>UDPv4</type>" in text
    assert "SHM" not in text.split("-->")[-1] and "127.0.0.1" in text
    env = launcher.child_env({}, network=True)
    path = Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"])
    assert path.name == "fastdds.xml" and "<heartbeatPeriod>" in path.read_text()
    assert env["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4" and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    for key in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
        env = launcher.child_env({key: "/my/profiles.xml"})
        assert env[key] == "/my/profiles.xml" and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
        assert [k for k in env if k.endswith("_DEFAULT_PROFILES_FILE")] == [key]
    assert launcher.child_env({"FASTDDS_BUILTIN_TRANSPORTS": "DEFAULT"})["FASTDDS_BUILTIN_TRANSPORTS"] == "DEFAULT"


def test_the_real_time_priority_reaches_the_nodes_environment(dummy_env, dummy_params, tmp_path):
    """--rt-priority / the file's rt_priority become MAGLEV_RT_PRIORITY of every node (0: the user's own, if any);
    a bad one is a ConfigError naming where it came from."""
    ENV = scheduling.ENV
    assert ENV not in launcher.child_env({}) and launcher.child_env({}, rt_priority=20)[ENV] == "20"
    assert launcher.child_env({ENV: "7"})[ENV] == "7" and launcher.child_env({ENV: "7"}, rt_priority=9)[ENV] == "9"
    assert launcher.read_graph().rt_priority == 0  # maglev.yaml: the normal scheduler
    assert launcher.Graph(params=dummy_params, env={}).rt_priority == 0
    g = launcher.Graph(params=dummy_params, env={}, rt_priority=30)
    assert g.rt_priority == 30 and g.env[ENV] == "30"
    with pytest.raises(ConfigError, match="--rt-priority: .*1 to 99"):
        launcher.Graph(params=dummy_params, rt_priority=120)
    data = yaml.safe_load(dummy_params.read_text())
    for value, why in ((15, None), (100, "1 to 99"), ("high", "an integer")):
        data["/maglev/launcher"]["ros__parameters"]["rt_priority"] = value
        path = tmp_path / f"rt_{value}.yaml"
        path.write_text(yaml.safe_dump(data))
        if why is None:
            assert launcher.read_graph(path).rt_priority == 15
            assert launcher.Graph(params=path, env={}).env[ENV] == "15"
        else:
            with pytest.raises(ConfigError, match=f"rt_{value}.yaml: /maglev/launcher rt_priority: .*{why}"):
                launcher.read_graph(path)


def test_configuration_errors_are_one_line(dummy_env, dummy_params, tmp_path):
    env = ros_env(unique_domain_id(), dummy_env)
    bad = tmp_path / "bad.yaml"
    bad.write_text("/maglev/launcher:\n  ros__parameters:\n    nodes: [maglev_dummy/nosuch]\n")
    cases = [(["--params", str(dummy_params), "--set", "nosuch.value=1"], "no node 'nosuch'"),
             (["--params", str(dummy_params), "--set", "novalue"], "NODE.PARAM=VALUE"),
             (["--params", str(dummy_params), "--set", "alpha.value=a: b"], "not a YAML scalar"),
             (["--params", str(bad)], "no executable 'nosuch' in package 'maglev_dummy'"),
             (["--params", str(tmp_path / "missing.yaml")], "not found"),
             (["--params", str(dummy_params), "--rt-priority", "100"], "--rt-priority: real-time priority must be")]
    for args, text in cases:
        r = subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "launch", *args], env=env,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert "maglev: error:" in r.stderr and text in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_launch_file_compiles_and_names_the_yaml_nodes(monkeypatch, tmp_path):
    """maglev.launch.py (full installs only) compiles and builds one Node per YAML entry, like `maglev launch`."""
    py_compile.compile(str(LAUNCH_FILE), doraise=True, cfile=str(tmp_path / "maglev.launch.pyc"))
    made = []

    class Recorder:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs = args, kwargs
            made.append(self)

    class LaunchConfiguration:
        values = {"params_file": str(default_path()), "mode": "", "container": "", "rt_priority": ""}

        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return self.values[self.name]

    stubs = {
        "launch": types.ModuleType("launch"), "launch.actions": types.ModuleType("launch.actions"),
        "launch.substitutions": types.ModuleType("launch.substitutions"),
        "launch_ros": types.ModuleType("launch_ros"), "launch_ros.actions": types.ModuleType("launch_ros.actions"),
        "ament_index_python": types.ModuleType("ament_index_python"),
        "ament_index_python.packages": types.ModuleType("ament_index_python.packages"),
    }
    stubs["launch"].LaunchDescription = lambda entities: list(entities)
    stubs["launch.actions"].DeclareLaunchArgument = Recorder
    stubs["launch.actions"].OpaqueFunction = Recorder
    stubs["launch.substitutions"].LaunchConfiguration = LaunchConfiguration
    stubs["launch_ros.actions"].Node = Recorder
    stubs["ament_index_python.packages"].get_package_share_directory = lambda pkg: str(default_path().parent.parent)
    for name, module in stubs.items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location("maglev_launch_file", LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)

    entities = module.generate_launch_description()
    args = {e.args[0]: e.kwargs for e in entities if e.args}
    assert set(args) == {"params_file", "mode", "container", "rt_priority"}
    assert args["params_file"]["default_value"] == str(default_path())
    opaque = [e for e in entities if "function" in e.kwargs]
    assert len(opaque) == 1
    graph = launcher.read_graph()
    for mode in ("", "realtime"):
        LaunchConfiguration.values["mode"] = mode
        nodes = opaque[0].kwargs["function"](object())
        effective = mode or graph.mode
        assert [(n.kwargs["package"], n.kwargs["executable"]) for n in nodes] == \
            [(s.package, s.executable) for s in graph.nodes]
        for n, s in zip(nodes, graph.nodes):
            assert n.kwargs["namespace"] == "maglev" and n.kwargs["name"] == s.node_name
            assert n.kwargs["parameters"][0] == str(default_path())
            assert n.kwargs["parameters"][1] == launcher.node_parameters(s, effective)
            assert n.kwargs["parameters"][1]["use_sim_time"] == (effective == "lockstep")
            assert ("mode" in n.kwargs["parameters"][1]) == (s.executable == "plate_sim")
            assert n.kwargs["additional_env"] == launcher.transport_env()  # the graph's Fast DDS transport
    LaunchConfiguration.values.update(mode="realtime", container="true")  # one process: the container
    (node,) = opaque[0].kwargs["function"](object())
    assert (node.kwargs["package"], node.kwargs["executable"]) == ("maglev_bringup", "maglev_container")
    assert node.kwargs["arguments"] == ["--mode", "realtime", *(f"{s.package}/{s.executable}" for s in graph.nodes)]
    assert node.kwargs["parameters"] == [str(default_path())] and node.kwargs["namespace"] == "maglev"
    LaunchConfiguration.values.update(rt_priority="40")  # rt_priority:=40: every process's environment
    (node,) = opaque[0].kwargs["function"](object())
    assert node.kwargs["additional_env"] == {**launcher.transport_env(), scheduling.ENV: "40"}
    LaunchConfiguration.values.update(rt_priority="400")
    with pytest.raises(RuntimeError, match="rt_priority: .*1 to 99"):
        opaque[0].kwargs["function"](object())


# ---------------------------------------------------------------- with ROS (dummy graph)


@pytest.mark.graph
def test_launch_graph_namespace_params_domain_and_sigint(dummy_env, dummy_params):
    dom = unique_domain_id()
    other = unique_domain_id()
    assert other != dom
    with GraphProcess(mode="lockstep", params=dummy_params, overrides={"alpha.value": 7.5}, domain_id=dom,
                      env=dummy_env) as graph, TestNode(dom) as t:
        graph.wait_ready(t, READY_TIMEOUT)
        assert f"ROS_DOMAIN_ID={dom}" in graph.wait_output("ROS_DOMAIN_ID=")
        assert "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST" in graph.wait_output("ROS_DOMAIN_ID=")
        graph.wait_output("[alpha] alpha: up in /maglev")  # child lines are prefixed with [name]
        # UDP only: no node runs a shared-memory transport (its threads are Fast DDS's dds.shm.*)
        nodes = _children(graph.proc.pid)
        shm = [t for pid in nodes for t in _threads(pid) if t.startswith("dds.shm")]
        assert len(nodes) == len(DUMMY_EXES) and not shm, shm
        # parameters: the file, the launcher's own and --set overrides
        assert t.get_param("alpha", "value") == 7.5
        assert t.get_param("beta", "value") == 1.0
        assert t.get_param("plate_sim", "mode") == "lockstep"
        assert t.get_param("alpha", "mode") == "none"
        assert t.get_param("alpha", "use_sim_time") is True
        # another domain does not see the graph (while this one does)
        with TestNode(other, name="maglev_outsider") as outsider:
            time.sleep(3.0)
            assert not {n for n in outsider.node_names() if n.startswith("/maglev/")}
            assert {f"/maglev/{e}" for e in DUMMY_EXES} <= t.node_names()
        children = descendants(graph.proc.pid)
        assert len(children) >= len(DUMMY_EXES)
        t0 = time.monotonic()
        code = graph.stop(signal.SIGINT, timeout=STOP_BOUND)
        assert code == 0, graph.output()
        assert time.monotonic() - t0 < STOP_BOUND
        out = graph.output()
        for exe in DUMMY_EXES:
            assert _stopped(exe, out), out
        assert "stopped cleanly" in out
        assert all(_gone(p) for p in children)
        t.wait_for(lambda: not {n for n in t.node_names() if n.startswith("/maglev/")}, 30,
                   "the nodes to leave the ROS graph")


@pytest.mark.graph
def test_sigterm_stops_cleanly(dummy_env, dummy_params):
    dom = unique_domain_id()
    with GraphProcess(params=dummy_params, domain_id=dom, env=dummy_env) as graph, TestNode(dom) as t:
        graph.wait_ready(t, READY_TIMEOUT)
        assert t.get_param("alpha", "use_sim_time") is False  # realtime: the file's mode
        assert t.get_param("plate_sim", "mode") == "realtime"
        assert graph.stop(signal.SIGTERM, timeout=STOP_BOUND) == 0, graph.output()
        assert "SIGTERM: stopping" in graph.output()


@pytest.mark.graph
def test_the_nodes_stop_when_their_launcher_is_killed(dummy_env, dummy_params):
    """SIGKILL of the launcher (a killed experiment, a test's timeout) leaves no orphan: each node sees its parent
    gone (contract.PARENT_ENV) and stops as on SIGTERM."""
    dom = unique_domain_id()
    with GraphProcess(params=dummy_params, domain_id=dom, env=dummy_env) as graph, TestNode(dom) as t:
        graph.wait_ready(t, READY_TIMEOUT)
        nodes = _children(graph.proc.pid)
        assert len(nodes) == len(DUMMY_EXES)
        graph.proc.kill()
        graph.proc.wait(timeout=STOP_BOUND)
        t.wait_for(lambda: all(_gone(p) for p in nodes), STOP_BOUND, "the orphaned nodes to stop")


@pytest.mark.graph
def test_crashing_node_is_reported_and_the_others_keep_running(dummy_env, dummy_params):
    dom = unique_domain_id()
    with GraphProcess(params=dummy_params, overrides={"alpha.crash_after": 1.0}, domain_id=dom,
                      env=dummy_env) as graph, TestNode(dom) as t:
        line = graph.wait_output("alpha exited on its own", timeout=READY_TIMEOUT)
        assert "code 3" in line
        assert sum("exited on its own" in ln for ln in graph.lines()) == 1
        t.wait_nodes(["plate_sim", "beta"], READY_TIMEOUT)
        time.sleep(1.0)
        assert graph.alive()
        assert t.get_param("beta", "value") == 1.0
        assert graph.stop(signal.SIGINT, timeout=STOP_BOUND) == 1, graph.output()  # a node failed


@pytest.mark.graph
def test_exit_on_failure_stops_the_graph(dummy_env, dummy_params):
    dom = unique_domain_id()
    with GraphProcess(params=dummy_params, overrides={"beta.crash_after": 1.0}, domain_id=dom, env=dummy_env,
                      args=["--exit-on-failure"]) as graph:
        graph.wait_output("beta exited on its own", timeout=READY_TIMEOUT)
        code = graph.proc.wait(STOP_BOUND)
        assert code == 1, graph.output()
        assert _stopped("alpha", graph.output())


@pytest.mark.graph
def test_graph_api_and_sigkill_of_stragglers(dummy_env, dummy_params):
    dom = unique_domain_id()
    lines = []
    with TestNode(dom) as t:
        with launcher.Graph(params=dummy_params, overrides={"beta.ignore_signals": True},
                            env=ros_env(dom, dummy_env), output=lambda *a: lines.append(a),
                            stop_timeout=3.0) as g:
            assert g.domain_id == str(dom)
            g.wait_ready(t.node, READY_TIMEOUT)
            assert g.alive() and not g.missing(t.node)
            t.wait_responsive(DUMMY_EXES, READY_TIMEOUT)  # constructed, so beta ignores signals by now
            codes = g.stop()
        assert codes["alpha"] in STOPPED and codes["plate_sim"] in STOPPED
        assert codes["beta"] == -signal.SIGKILL
        assert g.clean_stop is False
        assert not g.alive() and not g.any_alive()
        assert any(label == "launch" and "killed after" in line and "beta" in line for label, _, line in lines)
        # before SIGKILL, where it was stuck: every thread's stack (SIGUSR1, faulthandler in node_tools.run)
        assert any(label == "launch" and "their threads (SIGUSR1)" in line for label, _, line in lines)
        assert any(label == "beta" and "most recent call first" in line for label, _, line in lines), lines
        assert _stopped("alpha", "\n".join(f"[{label}] {line}" for label, _, line in lines))


@pytest.mark.graph
def test_a_teardown_that_never_returns_ends_by_the_nodes_watchdog(dummy_env, dummy_params):
    """A node whose destroy_node never returns (rclpy's did in two of eight runs of the tests) ends
    TEARDOWN_LIMIT_S after SIGINT by its watchdog with its stacks printed, before the launcher's SIGKILL; the stop
    still counts as clean."""
    dom = unique_domain_id()
    lines = []
    with TestNode(dom) as t:
        with launcher.Graph(params=dummy_params, overrides={"beta.hang_in_teardown": True},
                            env=ros_env(dom, dummy_env), output=lambda *a: lines.append(a)) as g:
            g.wait_ready(t.node, READY_TIMEOUT)
            t.wait_responsive(DUMMY_EXES, READY_TIMEOUT)
            start = time.monotonic()
            codes = g.stop()
            took = time.monotonic() - start
    assert codes["beta"] == -TEARDOWN_SIGNAL, (codes, lines)
    assert codes["alpha"] in STOPPED
    assert took < g.stop_timeout, took  # the watchdog, not the launcher's SIGKILL
    assert g.clean_stop is True
    assert ("beta", "stdout", "beta: hanging in destroy_node on purpose") in lines
    assert any(label == "beta" and "destroy_node" in line for label, _, line in lines if "File" in line), lines
    assert any(label == "launch" and "beta: rclpy's teardown did not return" in line for label, _, line in lines)
    assert not any(label == "launch" and "killed after" in line for label, _, line in lines)


@pytest.mark.graph
def test_wait_ready_fails_fast_when_a_node_dies(dummy_env, dummy_params):
    dom = unique_domain_id()
    with TestNode(dom) as t, launcher.Graph(params=dummy_params, overrides={"alpha.crash_after": 0.5},
                                            env=ros_env(dom, dummy_env), output=lambda *a: None) as g:
        t.wait_for(lambda: g.failures, READY_TIMEOUT, "the crash of alpha")
        assert g.failures == [("alpha", 3)]
        with pytest.raises(RuntimeError, match="alpha"):
            g.wait_ready(t.node, 5.0)


@pytest.mark.graph
@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs CAP_SYS_NICE here")
def test_rt_priority_puts_every_node_process_under_sched_fifo(dummy_env, dummy_params):
    """Graph(rt_priority=N): each node process, once up, runs every thread under SCHED_FIFO and logs one line."""
    dom = unique_domain_id()
    lines = []
    with TestNode(dom) as t, launcher.Graph(params=dummy_params, env=ros_env(dom, dummy_env), rt_priority=1,
                                            output=lambda *a: lines.append(a)) as g:
        g.wait_ready(t.node, READY_TIMEOUT)
        t.wait_responsive(DUMMY_EXES, READY_TIMEOUT)
        t.wait_for(lambda: sum("SCHED_FIFO priority 1" in line for _, _, line in lines) == len(DUMMY_EXES),
                   READY_TIMEOUT, "the scheduling line of every node")
        for label, pid in g.pids().items():
            policies = set()
            for tid in os.listdir(f"/proc/{pid}/task"):
                try:
                    policies.add(os.sched_getscheduler(int(tid)))
                except ProcessLookupError:  # a thread that ended meanwhile
                    pass
            assert policies == {os.SCHED_FIFO}, (label, policies)


def test_unknown_node_in_overrides_is_an_error(dummy_env, dummy_params):
    with pytest.raises(ConfigError, match="no node 'gamma'"):
        launcher.Graph(params=dummy_params, overrides={"gamma.value": 1})


# ---------------------------------------------------------------- the real graph


@pytest.mark.graph
def test_real_graph_smoke():
    """The package's maglev.yaml: all five nodes come up in /maglev (lockstep), then stop on SIGINT."""
    from maglev_msgs_py import contract
    dom = unique_domain_id()
    with GraphProcess(mode="lockstep", domain_id=dom) as graph, TestNode(dom) as t:
        graph.wait_ready(t, 120.0)
        assert set(graph.nodes) == set(contract.NODES)
        assert t.get_param("plate_sim", "mode") == "lockstep"
        assert t.get_param("controller", "use_sim_time") is True
        time.sleep(2.0)
        assert graph.alive() and "exited on its own" not in graph.output(), graph.output()
        assert graph.stop(signal.SIGINT, timeout=STOP_BOUND) == 0, graph.output()


def test_launch_bag_refuses_an_existing_bag_before_starting_anything(tmp_path, capsys):
    """`maglev launch --bag DIR` adds a recorder of the run; an existing DIR is one error line, nothing started."""
    from maglev_bringup.cli import main
    (tmp_path / "old").mkdir()
    assert main(["launch", "--bag", str(tmp_path / "old")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "already exists" in err and "maglev: error:" in err
