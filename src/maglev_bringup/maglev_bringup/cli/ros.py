"""`maglev nodes|topics|param|fault`: what `ros2 node/topic/param/service` do, for machines without the ros2 CLI.

They call the very services the ros2 CLI calls (:class:`maglev_bringup.graph.client.Client`), on
the domain in ROS_DOMAIN_ID. Values are parsed as YAML, like `ros2 param set` does (so `5000` is
an integer, which the nodes accept for double parameters). The middleware may log to stdout at
any time, so fd 1 goes to stderr and only the answer reaches the real stdout.
"""
from __future__ import annotations

import sys

import yaml

from maglev_msgs_py import contract

from ..errors import GraphError
from .output import answers_only


def add_parser(sub) -> None:
    """Add `maglev nodes`, `topics`, `param` and `fault` to the subparsers `sub`."""
    n = sub.add_parser("nodes", help="list the running nodes (ros2 node list)")
    n.set_defaults(func=run, ros=nodes)
    t = sub.add_parser("topics", help="list topics (ros2 topic list)")
    t.add_argument("-t", "--types", action="store_true", help="show message types")
    t.set_defaults(func=run, ros=topics)
    p = sub.add_parser("param", help="list/get/set/describe a node's parameters (ros2 param ...)")
    p.add_argument("action", choices=("list", "get", "set", "describe"))
    p.add_argument("node", help="e.g. controller or /maglev/controller")
    p.add_argument("name", nargs="?")
    p.add_argument("value", nargs="?", help="YAML value, as ros2 param set parses it")
    p.set_defaults(func=run, ros=param)
    f = sub.add_parser("fault", help="inject or clear faults on plate_sim, or re-arm its current driver "
                       "(ros2 service call ...)")
    f.add_argument("action", choices=("inject", "clear", "rearm"))
    f.add_argument("kind", nargs="?", help=", ".join(contract.FAULT_KINDS))
    f.add_argument("--channel", type=int, help="magnet or sensor 1..4")
    f.add_argument("--value", type=float, help="A (current_additive), factor (current_multiplicative), m (sensor_step)")
    f.add_argument("--at", type=float, help="sim time of the step, s")
    f.add_argument("--delay", type=float, help="from now, s")
    f.add_argument("--duration", type=float, help="s (0: until cleared)")
    f.set_defaults(func=run, ros=fault)


def run(args) -> int:
    """Run one of the commands on a Client of its own; only the answer reaches the real stdout (args.out)."""
    from ..graph.client import Client  # rclpy: imported when the command runs, so `maglev --help` works without ROS
    with answers_only() as args.out:
        client = Client("maglev_cli", parameter_services=False)
        try:
            return args.ros(client, args)
        finally:
            client.close()


def nodes(client, args) -> int:
    """`maglev nodes`: the node names, once discovery has found the same list for 1 s."""
    seen: set = set()
    client.spin(1.5)
    for _ in range(10):  # discovery takes a moment (longer on a busy machine): until the list is stable for 1 s
        client.spin(1.0)
        now = client.node_names()
        if now and now == seen:
            break
        seen = now
    for name in sorted(seen):
        print(name, file=args.out)
    return 0


def topics(client, args) -> int:
    """`maglev topics [-t]`."""
    client.spin(1.0)
    for name, types in client.topics():
        print(f"{name} [{', '.join(types)}]" if args.types else name, file=args.out)
    return 0


def param(client, args) -> int:
    """`maglev param list|get|set|describe NODE [NAME [VALUE]]`; a refused value exits 1, as ros2 param set."""
    if args.action == "list":
        for n in client.list_parameters(args.node):
            print(f"  {n}", file=args.out)
        return 0
    if not args.name:
        raise GraphError(f"param {args.action} needs a parameter name")
    if args.action == "get":
        print(repr(client.get_parameter(args.node, args.name)), file=args.out)
        return 0
    if args.action == "describe":
        d = client.describe_parameter(args.node, args.name)
        print(f"{d.name}: {d.description}", file=args.out)
        if d.read_only:
            print("  read-only", file=args.out)
        for r in d.floating_point_range:
            print(f"  range [{r.from_value:g}, {r.to_value:g}]", file=args.out)
        for r in d.integer_range:
            print(f"  range [{r.from_value}, {r.to_value}]", file=args.out)
        return 0
    if args.value is None:
        raise GraphError("param set needs a value")
    (_, ok, reason), = client.set_parameters(args.node, {args.name: yaml.safe_load(args.value)})
    if ok:
        print("Set parameter successful", file=args.out)
        return 0
    print(f"Setting parameter failed: {reason}", file=sys.stderr)
    return 1


def fault(client, args) -> int:
    """`maglev fault inject KIND [--channel ...] | clear | rearm`: the plate's services; a refusal exits 1."""
    if args.action == "clear":
        service = contract.CLEAR_FAULTS
    elif args.action == "rearm":
        service = contract.REARM
    else:
        if args.kind not in contract.FAULT_KINDS:
            raise GraphError(f"fault inject needs a kind: {', '.join(contract.FAULT_KINDS)}")
        settings = {"channel": args.channel, "value": args.value, "at": args.at, "delay": args.delay,
                    "duration": args.duration}
        changes = {f"faults.{args.kind}.{k}": v for k, v in settings.items() if v is not None}
        if changes:
            client.set_or_fail(contract.PLATE_NODE, changes)
        service = contract.INJECT_SERVICE[args.kind]
    ok, message = client.trigger(service)
    print(message, file=args.out)
    return 0 if ok else 1
