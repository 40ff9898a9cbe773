"""Declaring a node's parameters with descriptors, and validating changes all-or-nothing.

A node lists its parameters as :class:`Param` entries (default, description
with units, range, read-only). :func:`declare` declares them and installs the
callbacks in rclpy's order:

1. pre-set: an INTEGER for a DOUBLE parameter is converted (``ros2 param set
   /maglev/controller kp 5000`` sends an integer);
2. rclpy's own checks: type, range, read-only;
3. on-set: a request that names a parameter twice is refused (rclpy would
   store the last copy, whatever the checks made of the first); then the
   node's ``validate(candidate)`` sees the full candidate set
   (current values with the changes applied) and returns None or a reason;
   a reason rejects the whole request and nothing changes;
4. still on-set, as the last step: the node's ``apply(candidate, changed)``
   takes the new values. If it raises, the request is rejected with the
   exception's message, the node attributes apply rebound are restored and
   rclpy stores nothing: a value the node cannot take (a differentiator
   window longer than the estimator's history, say) is refused, never half
   applied, and never ends the node (an exception in a parameter callback
   would end the process). rclpy stores the values right after the on-set
   callbacks succeed. It calls the newest callback first: one a node adds
   after :func:`declare` runs before this one; the only one added before it
   is rclpy's own use_sim_time handler, which refuses nothing that passed the
   type check. ``apply`` must take every value or raise before changing
   anything outside the node's attributes; it sees the old values through
   ``node.get_parameter`` (use ``candidate``).
"""
from __future__ import annotations

import difflib
import math
import traceback
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)
from rclpy.parameter import Parameter

from .contract import GRAPH_WIDE

_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}


@dataclass(frozen=True)
class Param:
    name: str
    default: Any
    description: str
    range: tuple | None = None  #: (low, high), inclusive
    read_only: bool = False
    choices: Sequence[str] | None = None  #: allowed strings

    @property
    def type(self) -> int:
        d = self.default
        if isinstance(d, (list, tuple)):
            if all(isinstance(x, bool) for x in d):
                return ParameterType.PARAMETER_BOOL_ARRAY
            if all(isinstance(x, int) and not isinstance(x, bool) for x in d):
                return ParameterType.PARAMETER_INTEGER_ARRAY
            if all(isinstance(x, (int, float)) for x in d):
                return ParameterType.PARAMETER_DOUBLE_ARRAY
            return ParameterType.PARAMETER_STRING_ARRAY
        return _TYPES[type(d)]

    def descriptor(self) -> ParameterDescriptor:
        desc = ParameterDescriptor(name=self.name, type=self.type, read_only=self.read_only)
        text = self.description
        if self.choices:
            text += f" One of: {', '.join(self.choices)}."
            desc.additional_constraints = f"one of: {', '.join(self.choices)}"
        desc.description = text
        if self.range is not None and self.type == ParameterType.PARAMETER_DOUBLE:
            desc.floating_point_range = [FloatingPointRange(from_value=float(self.range[0]),
                                                            to_value=float(self.range[1]), step=0.0)]
        elif self.range is not None and self.type == ParameterType.PARAMETER_INTEGER:
            desc.integer_range = [IntegerRange(from_value=int(self.range[0]), to_value=int(self.range[1]), step=1)]
        return desc

    def check(self, value: Any) -> str | None:
        """Checks rclpy does not do: finiteness, choices, element ranges of arrays."""
        if isinstance(value, float) and not math.isfinite(value):
            return f"{self.name} must be finite, got {value}"
        if self.choices is not None and value not in self.choices:
            return f"{self.name} must be one of {', '.join(self.choices)}; got {value!r}"
        if isinstance(value, (list, tuple)) and any(isinstance(x, float) and not math.isfinite(x) for x in value):
            return f"{self.name} must have finite elements"
        if self.range is not None and isinstance(value, (int, float)) and not isinstance(value, bool):
            lo, hi = self.range
            if not lo <= value <= hi:
                return f"{self.name} = {value} is outside [{lo}, {hi}]"
        return None


def graph_wide_params() -> list[Param]:
    """The graph-wide values every node declares (contract.GRAPH_WIDE: fs, block_size), read-only.

    Their values come from the parameters file's ``/**`` section, the one place a graph sets them; a change
    while the graph runs would break the stream, so none is taken.

    Returns
    -------
    list of Param
    """
    return [Param(name, default, f"{text} Graph-wide: set once in the parameters file's /** section; fixed.",
                  limits, read_only=True) for name, (default, limits, text) in GRAPH_WIDE.items()]


def _to_python(p: Parameter) -> Any:
    v = p.value
    if isinstance(v, (list, tuple)) or type(v).__name__ == "array":
        return list(v)
    return v


def declare(node, params: Sequence[Param], overrides: Mapping[str, Any] | None = None,
            validate: Callable[[dict], str | None] | None = None,
            apply: Callable[[dict, set], None] | None = None) -> dict:
    """Declare `params` on `node` and install the callbacks; returns the current values."""
    by_name = {p.name: p for p in params}
    defaults = dict(overrides or {})

    def pre_set(parameters):
        out = []
        for p in parameters:
            spec = by_name.get(p.name)
            if spec is not None and spec.type == ParameterType.PARAMETER_DOUBLE \
                    and p.type_ == Parameter.Type.INTEGER:
                p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            elif spec is not None and spec.type == ParameterType.PARAMETER_DOUBLE_ARRAY \
                    and p.type_ == Parameter.Type.INTEGER_ARRAY:
                p = Parameter(p.name, Parameter.Type.DOUBLE_ARRAY, [float(x) for x in p.value])
            out.append(p)
        return out

    def on_set(parameters):
        names = [p.name for p in parameters]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:  # rclpy would store the last; the validation must not judge one copy and store another
            return SetParametersResult(successful=False,
                                       reason=f"{', '.join(twice)} given more than once in one request")
        candidate = values(node, params)
        changed = set()
        for p in parameters:
            spec = by_name.get(p.name)
            if spec is None:
                continue
            value = _to_python(p)
            reason = spec.check(value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            candidate[p.name] = value
            changed.add(p.name)
        if validate is not None and changed:
            try:
                reason = validate(candidate)
            except Exception as exc:  # noqa: BLE001 - an exception here would end the node
                reason = _reason(node, "validating", exc)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        if apply is not None and changed:
            saved = dict(vars(node))
            try:
                apply(candidate, changed)
            except Exception as exc:  # noqa: BLE001 - refuse the request, keep the node alive
                now = vars(node)
                for k in [k for k in now if k not in saved]:
                    del now[k]
                for k, v in saved.items():
                    if now.get(k) is not v:
                        now[k] = v
                return SetParametersResult(successful=False, reason=_reason(node, "applying", exc))
        return SetParametersResult(successful=True)

    node.add_pre_set_parameters_callback(pre_set)
    # A parameters file or `-p name:=5000` gives an INTEGER for a DOUBLE parameter; rclpy would
    # refuse to declare it. rclpy offers no public way to read overrides, hence the private dict.
    overrides_in = getattr(node, "_parameter_overrides", {})
    for p in params:
        ov = overrides_in.get(p.name)
        if ov is None:
            continue
        if p.type == ParameterType.PARAMETER_DOUBLE and ov.type_ == Parameter.Type.INTEGER:
            overrides_in[p.name] = Parameter(p.name, Parameter.Type.DOUBLE, float(ov.value))
        elif p.type == ParameterType.PARAMETER_DOUBLE_ARRAY and ov.type_ == Parameter.Type.INTEGER_ARRAY:
            overrides_in[p.name] = Parameter(p.name, Parameter.Type.DOUBLE_ARRAY, [float(x) for x in ov.value])
        elif ov.type_ != Parameter.Type.NOT_SET and Parameter.Type.from_parameter_value(ov.value) != \
                Parameter.Type(p.type):
            raise ValueError(f"parameter {p.name}: expected a {Parameter.Type(p.type).name.lower()}, "
                             f"got {ov.value!r}")
    for p in params:
        default = defaults.get(p.name, p.default)
        if p.type == ParameterType.PARAMETER_DOUBLE and isinstance(default, int) and not isinstance(default, bool):
            default = float(default)
        if p.type == ParameterType.PARAMETER_DOUBLE_ARRAY:
            default = [float(x) for x in default]
        node.declare_parameter(p.name, default, p.descriptor())
    unknown = sorted(name for name in overrides_in if not node.has_parameter(name))
    if unknown:  # rclpy ignores them without a word: an old name (late_age) would look taken
        node.get_logger().warning(unknown_overrides(unknown, [p.name for p in params]))
    current = values(node, params)
    for p in params:  # the file's values pass the same checks as live changes
        reason = p.check(current[p.name])
        if reason:
            raise ValueError(f"parameter file: {reason}")
    if validate is not None:
        reason = validate(current)
        if reason:
            raise ValueError(f"parameter file: {reason}")
    node.add_on_set_parameters_callback(on_set)
    return current


def unknown_overrides(unknown: Sequence[str], known: Sequence[str]) -> str:
    """The one line for parameters a file or ``-p`` gave a node that does not declare them (ignored), with the
    declared names they are close to (``difflib``).

    Examples
    --------
    >>> unknown_overrides(["late_age"], ["late_periods", "max_age", "kp"])
    'parameters this node does not have, ignored: late_age (did you mean max_age or late_periods?)'
    """
    parts = []
    for name in unknown:
        close = difflib.get_close_matches(name, known, n=2, cutoff=0.6)
        parts.append(f"{name} (did you mean {' or '.join(close)}?)" if close else name)
    return f"parameters this node does not have, ignored: {', '.join(parts)}"


#: Exceptions a stage raises for values it cannot take: their message is the reason.
_EXPECTED = (ValueError, TypeError, ArithmeticError)


def _reason(node, stage: str, exc: Exception) -> str:
    """The rejection reason for an exception of validate/apply (unexpected ones are logged with their traceback)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, _EXPECTED):
        return text
    node.get_logger().error(f"unexpected error while {stage} parameters (request refused):\n"
                            + "".join(traceback.format_exception(exc)))
    return f"{type(exc).__name__} while {stage} the new values: {text}"


def values(node, params: Sequence[Param]) -> dict:
    return {p.name: _to_python(node.get_parameter(p.name)) for p in params}
