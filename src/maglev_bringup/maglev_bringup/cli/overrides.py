"""``--set NODE.PARAM=VALUE`` for the in-process commands (`maglev sim`, `maglev stability`, `maglev tune`).

The text is read and put into the configuration by :func:`maglev_bringup.config.apply_overrides` (a parameter the
file gives that node, a value of the same kind); then the value is checked as the node itself checks it when
`maglev launch --set` starts the graph: against that parameter's declared range, choices and finiteness
(:meth:`maglev_msgs_py.parameters.Param.check`, the node module's ``PARAMS``). So a value the graph would refuse
is refused in-process too, with the same reason, rather than simulated. A shared gain set where a law has its
own (``--set controller.kd=...`` with ``kd_mfc_u`` not 0) does not reach that law: one line on stderr says so.
"""
from __future__ import annotations

import sys
from pathlib import Path

from maglev_control import laws
from maglev_msgs_py import contract

from .. import config as configuration
from ..errors import ConfigError


def node_params() -> dict:
    """{node name: {parameter name: Param}} of the five nodes, from their modules' ``PARAMS``."""
    # the node modules import rclpy: only when a --set is checked (start-up time)
    from maglev_control.nodes import allocator_node, controller_node, estimator_node, sensor_node
    from maglev_plant_sim import plate_node
    modules = {contract.PLATE_NODE: plate_node, contract.SENSOR_NODE: sensor_node,
               contract.ESTIMATOR_NODE: estimator_node, contract.CONTROLLER_NODE: controller_node,
               contract.ALLOCATOR_NODE: allocator_node}
    return {node: {p.name: p for p in module.PARAMS} for node, module in modules.items()}


def apply_sets(items, cfg: dict, source=None) -> dict:
    """The configuration `cfg` with the ``--set`` items in it, each checked as its node checks it.

    Parameters
    ----------
    items : list of str
        The ``--set`` arguments, ``NODE.PARAM=VALUE``.
    cfg : dict
        Parameters per node (:func:`maglev_bringup.config.load`).
    source : str or Path, optional
        The parameters file, for the error line.

    Returns
    -------
    dict
        A new configuration; `cfg` is not changed.

    Raises
    ------
    ConfigError
        One line: a malformed item, an unknown node or parameter, a value of another kind, or one outside what
        the node declares (range, choices, finite).
    """
    overrides = configuration.parse_overrides(items)
    out = configuration.apply_overrides(cfg, overrides, source)
    if not overrides:
        return out
    specs = node_params()
    for key, text in overrides.items():
        node, _, name = key.partition(".")
        spec = specs.get(node, {}).get(name)
        if spec is None:
            continue  # a file key the node does not declare (checked by the node, e.g. a fault's sub-key)
        value = out[node][name]
        if isinstance(spec.default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)  # as the node's pre-set takes an integer for a double
        reason = spec.check(value)
        if reason is not None:
            where = Path(source).name if source else configuration.default_path().name
            raise ConfigError(f"--set {key}={text}: {reason} (the {node} node refuses it; {where})")
    for line in shadowed(overrides, out):
        print(f"maglev: note: {line}", file=sys.stderr)
    return out


def shadowed(overrides, cfg: dict) -> list:
    """Which laws a ``--set`` of a shared gain (``controller.kp``, ``controller.kd``) does not reach.

    Parameters
    ----------
    overrides : mapping
        {"NODE.PARAM": "VALUE"} (:func:`maglev_bringup.config.parse_overrides`).
    cfg : dict
        The configuration with them applied.

    Returns
    -------
    list of str
        Per shared gain set, a line naming the laws' own gains that are not 0 (and so take its place), if any.
    """
    ctl = cfg.get(contract.CONTROLLER_NODE, {})
    names = [key.partition(".")[2] for key in overrides if key.partition(".")[0] == contract.CONTROLLER_NODE]
    return [f"--set {contract.CONTROLLER_NODE}.{line}: set those to change them"
            for line in laws.shadow_notes(ctl, names)]
