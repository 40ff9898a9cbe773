"""How the view names the graph's parameters for Foxglove, and checks what a client asks to set.

A parameter is ``<node>.<name>`` with the node's full name, as foxglove_bridge names them:
``/maglev/controller.kp``, ``/maglev/plate_sim.faults.current_additive.value`` (a node name has no
dot, so the first dot after the node splits). Only the nodes of the graph
(maglev_msgs_py.contract.NODES in NAMESPACE) are bridged. A value is set through that node's
own parameter service, so the node's validation (type, range, choices, its all-or-nothing
check) decides, and its reason is what the client is told. What can be refused before asking a
node (a name outside the graph, no value, a value no ROS parameter can hold) is refused here,
each with one line.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from maglev_msgs_py import contract


def full_name(node: str, name: str) -> str:
    """The view's name of `node`'s parameter `name`.

    Parameters
    ----------
    node : str
        A node of the graph, "controller" or "/maglev/controller".
    name : str
        The parameter, e.g. "kp".

    Returns
    -------
    str
        ``"/maglev/controller.kp"``.
    """
    return f"{node_path(node)}.{name}"


def node_path(node: str) -> str:
    """The full name of a node of the graph.

    Parameters
    ----------
    node : str
        "controller" or a full name.

    Returns
    -------
    str
        "/maglev/controller" (a full name as it is).
    """
    return node if node.startswith("/") else f"{contract.NAMESPACE}/{node}"


def split(full: str, nodes: Sequence[str] = contract.NODES) -> tuple[str, str]:
    """The node (short name) and the parameter of a view's parameter name.

    Parameters
    ----------
    full : str
        E.g. ``"/maglev/controller.kp"``.
    nodes : sequence of str
        The nodes that are bridged (short names).

    Returns
    -------
    (str, str)
        ``("controller", "kp")``.

    Raises
    ------
    ValueError
        With the reason, when the name is not ``/maglev/<node>.<parameter>`` of a bridged node.
    """
    if not isinstance(full, str) or not full:
        raise ValueError(f"parameter name {full!r} is not /maglev/<node>.<parameter>")
    prefix = contract.NAMESPACE + "/"
    node, dot, name = full[len(prefix):].partition(".") if full.startswith(prefix) else ("", "", "")
    if not dot or not node or not name:
        raise ValueError(f"parameter name {full!r} is not {prefix}<node>.<parameter> "
                         f"(e.g. {full_name(contract.CONTROLLER_NODE, 'kp')})")
    if node not in nodes:
        raise ValueError(f"unknown parameter {full}: no node {prefix}{node} in the graph "
                         f"(nodes: {', '.join(nodes)})")
    return node, name


def to_view(value):
    """A ROS parameter's value (rclpy's Python value) as the view sends it.

    Parameters
    ----------
    value : bool, int, float, str, bytes or a sequence of them
        What ``rclpy.parameter.parameter_value_to_python`` gives.

    Returns
    -------
    bool, int, float, str or list
        Arrays (array.array, numpy) as lists; NaN and infinities of a double as their text ("nan", "inf"),
        which JSON cannot carry.
    """
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    return [to_view(v) for v in value]


def from_client(value):
    """A value a client sent, checked for what a ROS parameter can hold.

    Parameters
    ----------
    value : object
        The value of a ``setParameters`` entry as the server decoded it.

    Returns
    -------
    bool, int, float, str or list
        The value to send to the node (the node decides whether its parameter takes it).

    Raises
    ------
    ValueError
        For no value (an unset), a dict, an array of mixed types or of arrays: the reason, one line.
    """
    if value is None:
        raise ValueError("no value given (deleting a parameter is not supported)")
    if isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, Mapping):
        raise ValueError("a dict is not a ROS parameter value")
    if isinstance(value, (bytes, bytearray)):
        return bytes(value)
    if isinstance(value, Sequence):
        items = list(value)
        kinds = {bool if isinstance(v, bool) else (float if isinstance(v, (int, float)) else type(v))
                 for v in items}
        if len(kinds) > 1 or not kinds <= {bool, float, str}:
            raise ValueError("an array must hold only numbers, only booleans or only strings")
        if kinds == {float} and any(isinstance(v, float) for v in items):
            return [float(v) for v in items]
        return items
    raise ValueError(f"a {type(value).__name__} is not a ROS parameter value")


def reason(node: str, name: str, text: str) -> str:
    """A node's reason for refusing a value, as one line (rclpy's for an undeclared name says which).

    Parameters
    ----------
    node, name : str
        The node (short or full name) and the parameter.
    text : str
        The reason in the node's SetParametersResult.

    Returns
    -------
    str
        The reason on one line; rclpy's "Invalid access to undeclared parameter(s)" becomes
        ``unknown parameter <name>: <node> has no such parameter``.
    """
    text = " ".join(str(text).split())
    if "undeclared parameter" in text:
        return f"unknown parameter {name}: {node_path(node)} has no such parameter"
    return text or "no reason given"


def plan_set(items: Sequence[tuple[str, object]], nodes: Sequence[str] = contract.NODES):
    """A client's ``setParameters`` request as one request per node, and what is refused before asking.

    Parameters
    ----------
    items : sequence of (str, object)
        (view name, value) in the client's order.
    nodes : sequence of str
        The bridged nodes (short names).

    Returns
    -------
    (dict, list)
        ``{node: {parameter: value}}`` (each node's values go to it in one request, so its
        all-or-nothing check sees them together), and ``[(view name, reason)]`` refused here.
    """
    per_node: dict[str, dict] = {}
    refused: list[tuple[str, str]] = []
    for full, value in items:
        try:
            node, name = split(full, nodes)
            per_node.setdefault(node, {})[name] = from_client(value)
        except ValueError as exc:
            refused.append((str(full), str(exc)))
    return per_node, refused
