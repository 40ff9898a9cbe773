"""The one parameters file of the graph and of the in-process simulator, and how it is read (without ROS).

The file is a ROS 2 parameters file (node name -> ros__parameters). Nested
mappings become dotted parameter names, as rcl's parser does, and the `/**`
section applies to every node.

``--set NODE.PARAM=VALUE`` (``maglev launch``, ``maglev sim``) is read here too, once:
:func:`parse_overrides` and :func:`override_value` check the text, :func:`apply_overrides` puts the
values into a loaded configuration for the in-process simulator.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from maglev_msgs_py.contract import NODES

from .errors import ConfigError


def default_path() -> Path:
    """The package's parameters file, maglev_bringup/config/maglev.yaml."""
    return Path(str(resources.files("maglev_bringup") / "config" / "maglev.yaml"))


def paper_path() -> Path:
    """The paper's own set beside it, maglev_bringup/config/maglev_paper.yaml (the same keys; M = 1, the paper's
    gains, no compensation): what `maglev sim table3 --params <it>` runs as the paper did."""
    return Path(str(resources.files("maglev_bringup") / "config" / "maglev_paper.yaml"))


def dds_profiles_path(localhost: bool = False) -> Path:
    """The package's Fast DDS profiles: maglev_bringup/config/fastdds.xml (a 50 ms heartbeat), or with `localhost`
    fastdds_localhost.xml (the same, and LOCALHOST discovery over UDP on 127.0.0.1 only; see the files)."""
    name = "fastdds_localhost.xml" if localhost else "fastdds.xml"
    return Path(str(resources.files("maglev_bringup") / "config" / name))


def check_keys(where: str, data: dict, allowed, required=(), error=None) -> None:
    """Raise `error` (ConfigError) with one line for a key of `data` not in `allowed`, or a `required` one missing."""
    error = error or ConfigError
    unknown = sorted(str(k) for k in data if k not in allowed)
    if unknown:
        raise error(f"{where}: unknown key{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} "
                    f"(allowed: {', '.join(allowed)})")
    for key in required:
        if key not in data:
            raise error(f"{where}: missing key '{key}'")


def read_yaml(path: Path, what: str = "configuration file", error=None):
    """Parsed YAML of `path`; a missing, unreadable or broken file raises `error` (ConfigError) with one line.

    The line names the file and, for a syntax error, where it is:
    ``bad.yaml:3:5: not valid YAML: expected ',' or ']', but got '<stream end>'``.
    """
    error = error or ConfigError
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise error(f"{what} not found: {path}") from None
    except IsADirectoryError:
        raise error(f"{what} {path} is a directory, not a YAML file") from None
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise error(f"{what} {path} is not a text (UTF-8) file") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(path)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        context = getattr(exc, "context", None)
        detail = f"{problem} ({context})" if context else problem
        raise error(f"{where}: not valid YAML: {' '.join(str(detail).split())}") from None


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def load(path: str | Path | Mapping | None = None) -> dict[str, dict[str, Any]]:
    """{node name (e.g. 'controller'): flat parameter dict} with `/**` merged in.

    `path` is the parameters file (default :func:`default_path`), or a configuration that is already
    loaded (e.g. by :func:`apply_overrides`), returned as a copy.
    """
    if isinstance(path, Mapping):
        return {str(node): dict(params) for node, params in path.items()}
    path = Path(path) if path else default_path()
    data = read_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of node names to ros__parameters")
    common: dict[str, Any] = {}
    nodes: dict[str, dict[str, Any]] = {}
    for key, section in data.items():
        if not isinstance(section, dict) or "ros__parameters" not in section:
            raise ConfigError(f"{path}: section {key!r} has no ros__parameters")
        params = _flatten(section["ros__parameters"] or {})
        if key in ("/**", "**"):
            common.update(params)
        else:
            nodes[str(key).rsplit("/", 1)[-1]] = params
    out = {name: {**common, **nodes.get(name, {})} for name in set(nodes) | set(NODES)}
    return out


def parse_overrides(items: Iterable[str]) -> dict[str, str]:
    """``NODE.PARAM=VALUE`` strings of ``--set`` as {"NODE.PARAM": "VALUE"}, the value still YAML text.

    Parameters
    ----------
    items : iterable of str
        The ``--set`` arguments, e.g. ``controller.kp=4000.0``.

    Returns
    -------
    dict
        {"NODE.PARAM": "VALUE"}; a later item for the same key wins.

    Raises
    ------
    ConfigError
        One line for an item that is not NODE.PARAM=VALUE or whose VALUE is not YAML (:func:`override_value`).
    """
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        node, dot, param = key.partition(".")
        if not sep or not dot or not node or not param:
            raise ConfigError(f"--set {item!r}: expected NODE.PARAM=VALUE (e.g. controller.kp=4000.0)")
        override_value(key, value)
        out[key] = value
    return out


def override_value(key: str, text: str) -> Any:
    """The value of ``--set KEY=TEXT``: `text` read as YAML (a scalar or a list).

    Parameters
    ----------
    key : str
        NODE.PARAM, for the error line.
    text : str
        The value as typed.

    Returns
    -------
    bool, int, float, str or list

    Raises
    ------
    ConfigError
        If `text` is empty, not YAML, a mapping or null.
    """
    try:
        parsed = yaml.safe_load(f"v: {text}\n")
    except yaml.YAMLError:
        parsed = None
    if not text.strip() or not isinstance(parsed, dict) or list(parsed) != ["v"] or parsed["v"] is None \
            or isinstance(parsed["v"], dict):
        raise ConfigError(f"--set {key}={text}: the value is not a YAML scalar or list")
    return parsed["v"]


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, (list, tuple)):
        return "a list"
    return "a string"


def apply_overrides(cfg: Mapping[str, Mapping[str, Any]], overrides: Mapping[str, str],
                    source: str | Path | None = None) -> dict[str, dict[str, Any]]:
    """A copy of the loaded configuration `cfg` with the ``--set`` values of `overrides` in it.

    Only a parameter that the file gives the node (its own section or ``/**``) can be set, with a value
    of the same kind (a number for a number, and so on), so that a misspelt name or value is an error
    and never silently ignored.

    Parameters
    ----------
    cfg : mapping
        {node: {parameter: value}} as :func:`load` returns it.
    overrides : mapping of str to str
        {"NODE.PARAM": "VALUE"} as :func:`parse_overrides` returns it.
    source : str or Path, optional
        The parameters file, for the error line (default: the package's maglev.yaml).

    Returns
    -------
    dict
        {node: {parameter: value}}; `cfg` is not changed.

    Raises
    ------
    ConfigError
        One line for an unknown node, a parameter the file does not give that node, or a value of
        another kind.
    """
    out = load(cfg)
    where = Path(source).name if source else default_path().name
    for key, text in overrides.items():
        node, _, param = key.partition(".")
        if node not in NODES:
            raise ConfigError(f"--set {key}={text}: no node {node!r} (nodes: {', '.join(NODES)})")
        if param not in out[node]:
            raise ConfigError(f"--set {key}={text}: {where} gives {node} no parameter {param!r} "
                              f"(its parameters: {', '.join(sorted(out[node]))})")
        value, old = override_value(key, text), out[node][param]
        if _kind(value) != _kind(old):
            raise ConfigError(f"--set {key}={text}: {param} is {_kind(old)} ({old!r} in {where}), "
                              f"got {_kind(value)}")
        out[node][param] = value
    return out
