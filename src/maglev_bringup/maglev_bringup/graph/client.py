"""The graph seen from outside: one rclpy node of a command on its own context, and what it asks the graph.

:class:`Client` is what the experiment runner, the ros2-like commands (`maglev nodes`, `topics`,
`param`, `fault`) and the monitor use: the same services the ros2 CLI calls
(rcl_interfaces/srv/*Parameters on each node, std_srvs/srv/Trigger for faults), on the domain
in ROS_DOMAIN_ID. Everything that goes wrong is a :class:`~maglev_bringup.errors.GraphError`
with one line.
"""
from __future__ import annotations

import time

import rclpy
from rcl_interfaces.msg import ParameterType
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.signals import SignalHandlerOptions
from std_srvs.srv import Trigger

from maglev_msgs_py import contract

from ..errors import GraphError

#: Seconds to wait for a node's services and for an answer.
TIMEOUT = 10.0


def node_path(node: str) -> str:
    """The full name of a node of the graph: "controller" -> "/maglev/controller"."""
    return node if node.startswith("/") else f"{contract.NAMESPACE}/{node}"


class Client:
    """An rclpy node on its own context and executor (the graph's domain: ROS_DOMAIN_ID).

    Parameters
    ----------
    name : str
        The node's name.
    args : list of str, optional
        Command-line arguments for rclpy (``--ros-args ...``).
    parameter_services : bool
        Whether the node offers its own parameter services.
    signals : bool
        Whether rclpy installs its signal handlers (False: the command handles SIGINT/SIGTERM).
    executor : callable, optional
        ``executor(context=...)``: the executor class (default SingleThreadedExecutor).

    Raises
    ------
    GraphError
        If rclpy cannot start.
    """

    def __init__(self, name: str, args=None, parameter_services: bool = True, signals: bool = True,
                 executor=None):
        self.context = rclpy.Context()
        try:
            rclpy.init(args=args, context=self.context,
                       signal_handler_options=None if signals else SignalHandlerOptions.NO)
            self.node = rclpy.create_node(name, context=self.context, start_parameter_services=parameter_services)
        except Exception as exc:  # noqa: BLE001 - rclpy raises several kinds: one line
            raise GraphError(f"cannot start rclpy: {' '.join(str(exc).split())}") from None
        self.executor = (executor or SingleThreadedExecutor)(context=self.context)
        self.executor.add_node(self.node)

    # -- spinning
    def spin(self, seconds: float, stop=None) -> None:
        """Run callbacks for `seconds` (or until ``stop()`` is true)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (stop and stop()):
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def wait(self, future, what: str, timeout: float = TIMEOUT):
        """The result of `future`; GraphError after `timeout` s naming `what`."""
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        if not future.done():
            raise GraphError(f"no answer from {what} within {timeout:g} s (is the graph running on ROS_DOMAIN_ID?)")
        return future.result()

    # -- what the graph has
    def node_names(self) -> set[str]:
        """Full names of the nodes discovery has found so far (this one left out)."""
        return {f"{ns.rstrip('/')}/{name}" for name, ns in self.node.get_node_names_and_namespaces()
                if name != self.node.get_name()}

    def topics(self) -> list[tuple[str, list[str]]]:
        """(topic, types) of every topic discovery has found so far, sorted."""
        return sorted(self.node.get_topic_names_and_types())

    # -- parameters
    def parameters(self, node: str, timeout: float = TIMEOUT) -> AsyncParameterClient:
        """A parameter client of `node` ("controller" or a full name) once its services answer."""
        client = AsyncParameterClient(self.node, node_path(node))
        if not client.wait_for_services(timeout_sec=timeout):
            raise GraphError(f"node {node_path(node)} is not running (no parameter services)")
        return client

    def list_parameters(self, node: str) -> list[str]:
        """The names of `node`'s parameters, sorted."""
        return sorted(self.wait(self.parameters(node).list_parameters(), "list_parameters").result.names)

    def get_parameter(self, node: str, name: str):
        """The value of `node`'s parameter `name` (GraphError if it is not set)."""
        res = self.wait(self.parameters(node).get_parameters([name]), "get_parameters")
        if not res.values or res.values[0].type == ParameterType.PARAMETER_NOT_SET:
            raise GraphError(f"parameter {name} is not set on {node_path(node)}")
        return parameter_value_to_python(res.values[0])

    def describe_parameter(self, node: str, name: str):
        """The ParameterDescriptor of `node`'s parameter `name`."""
        return self.wait(self.parameters(node).describe_parameters([name]), "describe_parameters").descriptors[0]

    def set_parameters(self, node: str, values: dict, timeout: float = TIMEOUT) -> list[tuple[str, bool, str]]:
        """Set `values` {name: value} on `node` in one request: (name, successful, reason) per value."""
        res = self.wait(self.parameters(node, timeout).set_parameters(
            [Parameter(k, value=v) for k, v in values.items()]), f"{node}/set_parameters", timeout)
        return [(name, r.successful, r.reason) for name, r in zip(values, res.results)]

    def set_or_fail(self, node: str, values: dict, timeout: float = TIMEOUT) -> None:
        """Set `values` on `node`; GraphError with the node's reason for the first value it refused."""
        for name, ok, reason in self.set_parameters(node, values, timeout):
            if not ok:
                raise GraphError(f"{node}.{name}: {reason}")

    # -- services
    def trigger(self, service: str, timeout: float = TIMEOUT) -> tuple[bool, str]:
        """Call the std_srvs/Trigger `service`: (success, message)."""
        cli = self.node.create_client(Trigger, service)
        if not cli.wait_for_service(timeout_sec=timeout):
            raise GraphError(f"service {service} is not available (is plate_sim running?)")
        res = self.wait(cli.call_async(Trigger.Request()), service, timeout)
        return res.success, res.message

    def close(self) -> None:
        """Destroy the node and shut its context down."""
        try:
            self.executor.shutdown()
        finally:
            self.node.destroy_node()
            rclpy.try_shutdown(context=self.context)
