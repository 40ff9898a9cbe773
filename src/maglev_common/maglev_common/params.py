"""Building the stages' configuration dataclasses from flat parameter dictionaries (SI units).

The same dictionaries come from a ROS 2 parameters file (`maglev sim`) and
from a node's declared parameters, so both build identical stages.
"""
from __future__ import annotations

import math
from dataclasses import MISSING, fields
from typing import Any, Mapping

from maglev_msgs_py.contract import DEFAULT_BLOCK_SIZE, DEFAULT_FS


def _coerce(name: str, default: Any, value: Any) -> Any:
    """Convert value to the type of the field's default (int literals for floats are fine)."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"parameter {name} must be true or false, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"parameter {name} must be a number, got {value!r}")
        return float(value)
    if isinstance(default, int):
        if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, float) and value.is_integer())):
            raise ValueError(f"parameter {name} must be an integer, got {value!r}")
        return int(value)
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"parameter {name} must be a list, got {value!r}")
        kind = type(default[0]) if default else None
        if kind is float:
            return tuple(float(x) for x in value)
        return tuple(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError(f"parameter {name} must be a string, got {value!r}")
        return value
    return value


def config_from_params(cls, params: Mapping[str, Any], prefix: str = ""):
    """A stage's configuration from a flat parameter dictionary.

    Parameters
    ----------
    cls : dataclass type
        The configuration class (e.g. ``SensorConfig``); its fields' defaults give the types.
    params : mapping of str to value
        Parameters by name; keys that name no field are ignored, missing fields keep their default.
    prefix : str
        Prefix of the keys that belong to `cls` ("" for none).

    Returns
    -------
    cls
        The instance (integer literals for float fields converted).

    Raises
    ------
    ValueError
        If a value has the wrong type, or `cls` refuses it.
    """
    kwargs = {}
    for f in fields(cls):
        key = prefix + f.name
        if key in params:
            default = f.default if f.default is not MISSING else f.default_factory()
            kwargs[f.name] = _coerce(key, default, params[key])
    return cls(**kwargs)


def is_finite_number(x: Any) -> bool:
    """Whether `x` is a finite real number.

    Parameters
    ----------
    x : object
        Any value.

    Returns
    -------
    bool
        True for a finite int or float (a bool is not a number here).
    """
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def sampling(params: dict) -> tuple[float, int]:
    """The sample rate and the block size of a parameter dictionary.

    Parameters
    ----------
    params : dict
        A node's parameters; ``fs`` (Hz) and ``block_size``, the graph-wide values (defaults
        contract.DEFAULT_FS, contract.DEFAULT_BLOCK_SIZE where absent).

    Returns
    -------
    fs : float
        Sample rate f_s, Hz.
    M : int
        Samples per block; the control period is M / f_s.

    Raises
    ------
    ValueError
        If fs is not positive or M is below 1.
    """
    fs = float(params.get("fs", DEFAULT_FS))
    M = int(params.get("block_size", DEFAULT_BLOCK_SIZE))
    if not fs > 0 or M < 1:
        raise ValueError(f"need fs > 0 and block_size >= 1, got fs={fs}, block_size={M}")
    return fs, M
