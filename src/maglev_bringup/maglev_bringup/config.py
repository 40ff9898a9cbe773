"""The one parameters file of the graph and of the in-process simulator, and how it is read (without ROS).

The file is a ROS 2 parameters file (node name -> ros__parameters). Nested
mappings become dotted parameter names, as rcl's parser does, and the `/**`
section applies to every node.
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from maglev_msgs_py.contract import NODES

from .errors import ConfigError


def default_path() -> Path:
    """The package's parameters file, maglev_bringup/config/maglev.yaml."""
    return Path(str(resources.files("maglev_bringup") / "config" / "maglev.yaml"))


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


def load(path: str | Path | None = None) -> dict[str, dict[str, Any]]:
    """{node name (e.g. 'controller'): flat parameter dict} with `/**` merged in."""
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
