"""`maglev nodes|topics|param|fault`: what `ros2 node/topic/param/service` do, for machines without the ros2 CLI.

They call the very services the ros2 CLI calls (rcl_interfaces/srv/*Parameters
on each node, std_srvs/srv/Trigger for faults), on the domain in ROS_DOMAIN_ID.
Values are parsed as YAML, like `ros2 param set` does (so `5000` is an integer,
which the nodes accept for double parameters).
"""
from __future__ import annotations

import sys
import time

import yaml

from maglev_msgs_py import contract

TIMEOUT = 10.0


class RosCliError(RuntimeError):
    """One line for the user."""


def _node_name(node: str) -> str:
    return node if node.startswith("/") else f"{contract.NAMESPACE}/{node}"


class _Session:
    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("maglev_cli", context=self.context, start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def wait(self, future, what: str, timeout: float = TIMEOUT):
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        if not future.done():
            raise RosCliError(f"no answer from {what} within {timeout:g} s (is the graph running on ROS_DOMAIN_ID?)")
        return future.result()

    def discover(self, seconds: float = 1.0) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)

    def params(self, node: str):
        from rclpy.parameter_client import AsyncParameterClient
        client = AsyncParameterClient(self.node, _node_name(node))
        if not client.wait_for_services(timeout_sec=TIMEOUT):
            raise RosCliError(f"node {_node_name(node)} is not running (no parameter services)")
        return client

    def close(self):
        self.node.destroy_node()
        self.executor.shutdown()
        self.rclpy.shutdown(context=self.context)


def _value_text(pv) -> str:
    from rclpy.parameter import parameter_value_to_python
    return repr(parameter_value_to_python(pv))


def cmd_nodes(s: _Session, args) -> int:
    seen: set = set()
    s.discover(1.5)
    for _ in range(10):  # discovery takes a moment (longer on a busy machine): until the list is stable for 1 s
        s.discover(1.0)
        now = {f"{ns.rstrip('/')}/{name}" for name, ns in s.node.get_node_names_and_namespaces()
               if name != "maglev_cli"}
        if now and now == seen:
            break
        seen = now
    for name in sorted(seen):
        print(name, file=args.out)
    return 0


def cmd_topics(s: _Session, args) -> int:
    s.discover()
    for name, types in sorted(s.node.get_topic_names_and_types()):
        if args.types:
            print(f"{name} [{', '.join(types)}]", file=args.out)
        else:
            print(name, file=args.out)
    return 0


def cmd_param(s: _Session, args) -> int:
    client = s.params(args.node)
    if args.action == "list":
        res = s.wait(client.list_parameters(), "list_parameters")
        for n in sorted(res.result.names):
            print(f"  {n}", file=args.out)
        return 0
    if not args.name:
        raise RosCliError(f"param {args.action} needs a parameter name")
    if args.action == "get":
        res = s.wait(client.get_parameters([args.name]), "get_parameters")
        from rcl_interfaces.msg import ParameterType
        if not res.values or res.values[0].type == ParameterType.PARAMETER_NOT_SET:
            raise RosCliError(f"parameter {args.name} is not set on {_node_name(args.node)}")
        print(_value_text(res.values[0]), file=args.out)
        return 0
    if args.action == "describe":
        res = s.wait(client.describe_parameters([args.name]), "describe_parameters")
        d = res.descriptors[0]
        print(f"{d.name}: {d.description}", file=args.out)
        if d.read_only:
            print("  read-only", file=args.out)
        for r in d.floating_point_range:
            print(f"  range [{r.from_value:g}, {r.to_value:g}]", file=args.out)
        for r in d.integer_range:
            print(f"  range [{r.from_value}, {r.to_value}]", file=args.out)
        return 0
    if args.action == "set":
        if args.value is None:
            raise RosCliError("param set needs a value")
        from rclpy.parameter import Parameter
        value = yaml.safe_load(args.value)
        res = s.wait(client.set_parameters([Parameter(args.name, value=value)]), "set_parameters")
        r = res.results[0]
        if r.successful:
            print("Set parameter successful", file=args.out)
            return 0
        print(f"Setting parameter failed: {r.reason}", file=sys.stderr)
        return 1
    raise RosCliError(f"unknown param action {args.action!r}")


def cmd_fault(s: _Session, args) -> int:
    from std_srvs.srv import Trigger
    if args.action == "clear":
        service = contract.CLEAR_FAULTS
    elif args.action == "rearm":
        service = contract.REARM
    else:
        if args.kind not in contract.FAULT_KINDS:
            raise RosCliError(f"fault inject needs a kind: {', '.join(contract.FAULT_KINDS)}")
        settings = {"channel": args.channel, "value": args.value, "at": args.at, "delay": args.delay,
                    "duration": args.duration}
        changes = {f"faults.{args.kind}.{k}": v for k, v in settings.items() if v is not None}
        if changes:
            from rclpy.parameter import Parameter
            client = s.params(contract.PLATE_NODE)
            res = s.wait(client.set_parameters([Parameter(k, value=v) for k, v in changes.items()]), "set_parameters")
            for name, r in zip(changes, res.results):
                if not r.successful:
                    raise RosCliError(f"{name}: {r.reason}")
        service = contract.INJECT_SERVICE[args.kind]
    cli = s.node.create_client(Trigger, service)
    if not cli.wait_for_service(timeout_sec=TIMEOUT):
        raise RosCliError(f"service {service} is not available (is plate_sim running?)")
    res = s.wait(cli.call_async(Trigger.Request()), service)
    print(res.message, file=args.out)
    return 0 if res.success else 1


def add_arguments(sub) -> None:
    n = sub.add_parser("nodes", help="list the running nodes (ros2 node list)")
    n.set_defaults(func=run, ros=cmd_nodes)
    t = sub.add_parser("topics", help="list topics (ros2 topic list)")
    t.add_argument("-t", "--types", action="store_true", help="show message types")
    t.set_defaults(func=run, ros=cmd_topics)
    p = sub.add_parser("param", help="list/get/set/describe a node's parameters (ros2 param ...)")
    p.add_argument("action", choices=("list", "get", "set", "describe"))
    p.add_argument("node", help="e.g. controller or /maglev/controller")
    p.add_argument("name", nargs="?")
    p.add_argument("value", nargs="?", help="YAML value, as ros2 param set parses it")
    p.set_defaults(func=run, ros=cmd_param)
    f = sub.add_parser("fault", help="inject or clear faults on plate_sim, or re-arm its current driver "
                       "(ros2 service call ...)")
    f.add_argument("action", choices=("inject", "clear", "rearm"))
    f.add_argument("kind", nargs="?", help=", ".join(contract.FAULT_KINDS))
    f.add_argument("--channel", type=int, help="magnet or sensor 1..4")
    f.add_argument("--value", type=float, help="A (current_additive), factor (current_multiplicative), m (sensor_step)")
    f.add_argument("--at", type=float, help="sim time of the step, s")
    f.add_argument("--delay", type=float, help="from now, s")
    f.add_argument("--duration", type=float, help="s (0: until cleared)")
    f.set_defaults(func=run, ros=cmd_fault)


def run(args) -> int:
    """Run one command; the middleware may log to stdout at any time, so fd 1 goes to stderr and
    only the answer reaches the real stdout (args.out)."""
    from .stdout import answers_only, start_ros
    with answers_only() as args.out:
        s = start_ros(_Session)
        if s is None:
            return 2
        try:
            return args.ros(s, args)
        except RosCliError as exc:
            print(f"maglev: error: {exc}", file=sys.stderr)
            return 2
        finally:
            s.close()
