"""The maglev graph for a full ROS 2 install (colcon workspace, `launch` and `launch_ros` present).

    ros2 launch maglev_bringup maglev.launch.py [mode:=lockstep|realtime] [params_file:=FILE]
                                                [container:=true|false] [rt_priority:=N]

Starts the same nodes as `maglev launch`: the "package/executable" entries of
the parameters file's /maglev/launcher section (default:
share/maglev_bringup/config/maglev.yaml), each in namespace /maglev with the
file as its parameters, use_sim_time true in lockstep mode and `mode` for
plate_sim (maglev_bringup.graph.launcher decides both, for both launchers).
container:=true (or `container: true` in the file) starts them all in one
process instead: `maglev_bringup maglev_container`, as `maglev launch --container`.
rt_priority:=N (1-99, or `rt_priority` in the file) runs every node process's threads under
SCHED_FIFO at priority N once its nodes are up (MAGLEV_RT_PRIORITY, maglev_msgs_py.scheduling).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from maglev_bringup.graph.launcher import MODES, node_parameters, read_graph, transport_env
from maglev_msgs_py import scheduling
from maglev_msgs_py.contract import NAMESPACE as _NS

NAMESPACE = _NS.lstrip("/")  # launch_ros takes the namespace without its leading slash


def default_params_file() -> str:
    return os.path.join(get_package_share_directory("maglev_bringup"), "config", "maglev.yaml")


def node_env(rt_priority):
    """The nodes' additional environment: the graph's Fast DDS transport, MAGLEV_RT_PRIORITY when 1-99."""
    env = transport_env()
    if rt_priority:
        env[scheduling.ENV] = str(rt_priority)
    return env


def graph_nodes(params_file, mode="", container="", rt_priority=""):
    """launch_ros Node actions for the graph in `params_file` (mode/container/rt_priority "" = the file's)."""
    graph = read_graph(params_file)
    mode = mode or graph.mode
    if mode not in MODES:
        raise RuntimeError(f"mode must be one of {', '.join(MODES)}; got {mode!r}")
    if container not in ("", "true", "false"):
        raise RuntimeError(f"container must be true or false; got {container!r}")
    try:
        env = node_env(scheduling.priority(rt_priority) if rt_priority != "" else graph.rt_priority)
    except ValueError as exc:
        raise RuntimeError(f"rt_priority: {exc}") from None
    if (container == "true") if container else graph.container:
        # one process; the container adds each node's use_sim_time/mode for `mode` itself
        return [Node(package="maglev_bringup", executable="maglev_container", name="container",
                     namespace=NAMESPACE, output="screen", parameters=[str(graph.params_file)],
                     additional_env=env,
                     arguments=["--mode", mode, *(f"{s.package}/{s.executable}" for s in graph.nodes)])]
    return [
        # name given: launch_ros files the dict under /maglev/<name>, which wins over the file's
        # sections (under /** it could lose to the node's own section of the file)
        Node(package=spec.package, executable=spec.executable, name=spec.node_name, namespace=NAMESPACE,
             output="screen", parameters=[str(graph.params_file), node_parameters(spec, mode)],
             additional_env=env)
        for spec in graph.nodes
    ]


def _launch_setup(context, *args, **kwargs):
    params_file = LaunchConfiguration("params_file").perform(context)
    mode = LaunchConfiguration("mode").perform(context)
    container = LaunchConfiguration("container").perform(context)
    rt_priority = LaunchConfiguration("rt_priority").perform(context)
    return graph_nodes(params_file, mode, container, rt_priority)


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default_params_file(),
                              description="ROS 2 parameters file given to every node (its /maglev/launcher "
                                          "section lists the nodes)"),
        DeclareLaunchArgument("mode", default_value="",
                              description="lockstep | realtime (empty: the file's /maglev/launcher mode)"),
        DeclareLaunchArgument("container", default_value="",
                              description="true: every node in one process (maglev_container); false: a process "
                                          "per node (empty: the file's /maglev/launcher container)"),
        DeclareLaunchArgument("rt_priority", default_value="",
                              description="1-99: every node process's threads under SCHED_FIFO at this priority "
                                          "once up; 0: the normal scheduler (empty: the file's /maglev/launcher "
                                          "rt_priority)"),
        OpaqueFunction(function=_launch_setup),
    ])
