"""The full-install path: `colcon build` of src/ into a temporary workspace, as a ROS 2 user would.

Uses the venv's colcon (colcon-core, colcon-ros, catkin-pkg, ament-package from
requirements.txt). src/ is copied to a temporary directory first, so the build
sees one consistent snapshot and writes nothing into the checkout. Checks:
catkin_pkg accepts every package.xml and colcon identifies each package as
ros.ament_python (otherwise it silently builds plain Python without the ament
hooks; this colcon has no `list` verb, so the build log's identification
lines are read instead), the ament index and the executables sit where
`ros2 run` looks, and an installed executable started with the environment of
install/setup.bash joins the ROS graph and stops on SIGINT.
"""
from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from graph_harness import GraphProcess, TestNode, descendants, ros_env, unique_domain_id

from maglev_bringup.graph.launcher import read_graph
from maglev_msgs_py.contract import TEARDOWN_SIGNAL

pytestmark = pytest.mark.graph

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src"
COLCON = Path(sys.executable).parent / "colcon"
PACKAGES = ("maglev_msgs_py", "maglev_common", "maglev_control", "maglev_plant_sim", "maglev_bringup")
PYVER = f"python{sys.version_info.major}.{sys.version_info.minor}"
#: How a node stops on SIGINT: by itself, by the signal's default action (during its imports), or by its teardown
#: watchdog after closing its outputs (node_tools.run; rclpy's teardown did not return in time).
STOPPED = (0, -signal.SIGINT, -TEARDOWN_SIGNAL)


def _snapshot_ignore(directory, names):
    return [n for n in names if n in ("__pycache__", "build", "install", "log", ".pytest_cache")
            or n.endswith(".egg-info") or n.endswith(".pyc")]


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """A built colcon workspace: {"ws", "install", "seconds", "output"}."""
    if not COLCON.exists():
        pytest.fail(f"{COLCON} missing: run scripts/setup.sh (colcon-core, colcon-ros are in requirements.txt)")
    ws = tmp_path_factory.mktemp("colcon_ws")
    shutil.copytree(SRC, ws / "src", ignore=_snapshot_ignore)
    env = ros_env(unique_domain_id())
    env["COLCON_HOME"] = str(ws / "colcon_home")  # no user defaults (e.g. --symlink-install) leak in
    for var in ("AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH", "CMAKE_PREFIX_PATH"):
        env.pop(var, None)
    t0 = time.monotonic()
    r = subprocess.run([str(COLCON), "--log-base", "log", "build", "--base-paths", "src",
                        "--build-base", "build", "--install-base", "install"],
                       cwd=ws, env=env, capture_output=True, text=True, timeout=600)
    seconds = time.monotonic() - t0
    output = r.stdout + r.stderr
    print(f"colcon build: {seconds:.1f} s")
    assert r.returncode == 0, f"colcon build failed ({r.returncode}):\n{output[-6000:]}"
    return {"ws": ws, "install": ws / "install", "seconds": seconds, "output": output}


@pytest.fixture(scope="module")
def setup_env(workspace):
    """os.environ as `source install/setup.bash` leaves it (run by bash, like a user's shell)."""
    base = {k: v for k, v in os.environ.items()
            if k not in ("AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH", "PYTHONPATH")}
    r = subprocess.run(["bash", "-c", f"source {workspace['install']}/setup.bash && env -0"],
                       env=base, capture_output=True, timeout=60)
    assert r.returncode == 0, r.stderr.decode()
    env = dict(item.split("=", 1) for item in r.stdout.decode().split("\0") if "=" in item)
    return env


def test_package_xml_is_valid_for_catkin_pkg():
    from catkin_pkg.package import parse_package
    for pkg in PACKAGES:
        package = parse_package(str(SRC / pkg / "package.xml"))  # warnings only
        package.validate()  # raises InvalidPackage with the reason
        assert package.name == pkg
        assert package.get_build_type() == "ament_python"


def test_colcon_identifies_ros_ament_python(workspace):
    log = (workspace["ws"] / "log" / "latest_build" / "logger_all.log").read_text()
    found = dict((name, kind) for kind, name in
                 re.findall(r"Package '[^']*' with type '([^']+)' and name '([^']+)'", log))
    assert {pkg: found.get(pkg) for pkg in PACKAGES} == {pkg: "ros.ament_python" for pkg in PACKAGES}
    for pkg in PACKAGES:  # the hook colcon-ros adds for ament packages only
        assert (workspace["install"] / pkg / "share" / pkg / "hook" / "ament_prefix_path.dsv").is_file(), pkg


def test_ament_index_executables_and_data(workspace):
    install = workspace["install"]
    for pkg in PACKAGES:
        assert (install / pkg / "share" / "ament_index" / "resource_index" / "packages" / pkg).is_file(), pkg
        assert (install / pkg / "share" / pkg / "package.xml").is_file(), pkg
    for spec in read_graph().nodes:  # every node the launchers start, where `ros2 run` looks
        exe = install / spec.package / "lib" / spec.package / spec.executable
        assert exe.is_file() and os.access(exe, os.X_OK), f"{spec.package}/{spec.executable}: no {exe}"
    for exe in ("maglev", "recorder", "experiment", "maglev_container"):  # ros2 run maglev_bringup <exe>
        assert os.access(install / "maglev_bringup" / "lib" / "maglev_bringup" / exe, os.X_OK), exe
    share = install / "maglev_bringup" / "share" / "maglev_bringup"
    assert (share / "config" / "maglev.yaml").read_text() == \
        (SRC / "maglev_bringup" / "maglev_bringup" / "config" / "maglev.yaml").read_text()
    assert (share / "launch" / "maglev.launch.py").is_file()
    site = install / "maglev_bringup" / "lib" / PYVER / "site-packages" / "maglev_bringup"
    for data in ("scenarios/vertical.yaml", "sweeps/fig4.yaml", "sweeps/graph_gamma_i0.yaml"):  # package data
        assert (site / data).is_file(), data


def test_setup_bash_environment_and_ros2_run_lookup(workspace, setup_env):
    install = workspace["install"]
    prefixes = setup_env["AMENT_PREFIX_PATH"].split(os.pathsep)
    paths = setup_env["PYTHONPATH"].split(os.pathsep)
    for pkg in PACKAGES:
        assert str(install / pkg) in prefixes
        assert str(install / pkg / "lib" / PYVER / "site-packages") in paths
    # what `ros2 run` and `ros2 launch` resolve through the ament index, and which code Python imports
    probe = ("import os, maglev_control, maglev_bringup\n"
             "from ament_index_python.packages import get_package_prefix, get_package_share_directory\n"
             "from maglev_bringup.graph.launcher import read_graph, resolve_module\n"
             "for s in read_graph().nodes:\n"
             "    exe = os.path.join(get_package_prefix(s.package), 'lib', s.package, s.executable)\n"
             "    print('exe', os.access(exe, os.X_OK), exe, resolve_module(s.package, s.executable))\n"
             "print('share', get_package_share_directory('maglev_bringup'))\n"
             "print('file', maglev_control.__file__)\n"
             "print('file', maglev_bringup.__file__)\n")
    r = subprocess.run([sys.executable, "-c", probe], env=ros_env(unique_domain_id(), setup_env),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    exes = [ln.split() for ln in lines if ln.startswith("exe ")]
    assert len(exes) == len(read_graph().nodes)
    for _, ok, path, module in exes:
        assert ok == "True" and path.startswith(str(install)), path
        assert module.startswith(("maglev_control.", "maglev_plant_sim.")), module
    assert f"share {install}/maglev_bringup/share/maglev_bringup" in lines
    for ln in lines:
        if ln.startswith("file "):  # the installed copy, not the venv's editable one
            assert ln[5:].startswith(str(install)), ln


@contextlib.contextmanager
def installed(argv, env):
    """An installed executable as its own process (own session); killed if still running at the end, and its
    output printed to stderr if the test failed."""
    proc = subprocess.Popen([str(a) for a in argv], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        yield proc
    except BaseException:
        if proc.poll() is None:
            proc.kill()
        print(proc.communicate(timeout=10)[0].decode(errors="replace"), file=sys.stderr)
        raise
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_installed_executables_form_the_graph_as_ros2_run_starts_them(workspace, setup_env):
    """Each node from install/<pkg>/lib/<pkg>/<exe> (where `ros2 run` finds it): together they step in lockstep."""
    from sensor_msgs.msg import JointState

    from maglev_msgs_py import contract, qos
    install = workspace["install"]
    params = install / "maglev_bringup" / "share" / "maglev_bringup" / "config" / "maglev.yaml"
    dom = unique_domain_id()
    nodes = read_graph().nodes
    with contextlib.ExitStack() as stack, TestNode(dom) as t:
        procs = [stack.enter_context(installed(
            [install / spec.package / "lib" / spec.package / spec.executable, "--ros-args", "-r", "__ns:=/maglev",
             "--params-file", params, "-p", "use_sim_time:=true"], ros_env(dom, setup_env))) for spec in nodes]
        t.wait_nodes([f"/maglev/{spec.node_name}" for spec in nodes], timeout=90)
        t.wait_responsive([spec.node_name for spec in nodes], timeout=90)
        assert t.get_param("sensor", "notch_frequency") == 942.0  # from the installed maglev.yaml
        currents = t.subscribe_collect(contract.CURRENTS, JointState, qos.DATA)
        t.wait_for(lambda: len(currents) >= 200, 120, "200 control steps of the installed graph")
        for proc in procs:
            proc.send_signal(signal.SIGINT)
        codes = [proc.wait(timeout=30) for proc in procs]
        assert all(code in STOPPED for code in codes), codes  # each stopped cleanly


def test_installed_container_hosts_nodes_in_one_process(workspace, setup_env):
    """`ros2 run maglev_bringup maglev_container PKG/EXE ...`: the nodes, their parameters, one process."""
    install = workspace["install"]
    exe = install / "maglev_bringup" / "lib" / "maglev_bringup" / "maglev_container"
    params = install / "maglev_bringup" / "share" / "maglev_bringup" / "config" / "maglev.yaml"
    dom = unique_domain_id()
    argv = [exe, "--mode", "lockstep", "maglev_control/sensor", "maglev_control/allocator",
            "--ros-args", "-r", "__ns:=/maglev", "--params-file", params]
    with installed(argv, ros_env(dom, setup_env)) as proc, TestNode(dom) as t:
        t.wait_nodes(["/maglev/sensor", "/maglev/allocator"], timeout=60)
        t.wait_responsive(["sensor", "allocator"], timeout=60)
        assert t.get_param("sensor", "notch_frequency") == 942.0  # the file, for each hosted node
        assert t.get_param("allocator", "i_max") == 8.0
        assert t.get_param("allocator", "use_sim_time") is True  # --mode lockstep
        assert descendants(proc.pid) == []  # no child processes: both nodes live in this one
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) in STOPPED


def test_maglev_launch_from_the_install(workspace, setup_env):
    """`maglev launch` also runs from a colcon install (entry points from the installed egg-info)."""
    install = workspace["install"]
    dom = unique_domain_id()
    with GraphProcess(domain_id=dom, env=setup_env) as graph, TestNode(dom) as t:
        graph.wait_ready(t, 120)
        line = graph.wait_output("ROS_DOMAIN_ID=")
        assert f"params {install}/maglev_bringup/lib/" in line, line  # the installed package's maglev.yaml
        assert graph.stop(signal.SIGINT, timeout=40) == 0, graph.output()
