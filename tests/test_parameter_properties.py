"""Property-based tests of every node's parameters through the parameter services (hypothesis).

One lockstep graph for the whole module (plate_sim.autostart=False: nothing
steps, the CPU stays free). For each node the parameters and their
descriptors are discovered through the services `ros2 param` uses
(list_parameters, describe_parameters, get_parameters); from the descriptors
hypothesis generates requests:

- invalid values, which must be refused: numbers outside the descriptor's
  range (also just outside, where rclpy's own check has a tolerance), NaN and
  +-Inf, wrong types (a string for a double, a bool for an integer, arrays for
  scalars, ...), strings outside the allowed choices, the documented rules of
  arrays (three different sensors of 1..4; three non-negative weights summing
  to 1; three negative observer poles), NOT_SET (undeclaring), undeclared
  names, and any value for a read-only parameter;
- valid values: in-range numbers, choices, booleans, integer literals for
  doubles (`ros2 param set /maglev/controller kp 5000` sends an INTEGER). A
  node may still refuse one because of another parameter (y_min < y_max,
  the differentiator window); then like an invalid one. An integer literal k
  gets the verdict of k.0. Accepted values read back exactly and are restored
  at once;
- atomic requests of several valid changes with one invalid member, which must
  be refused as a whole; non-atomic requests, where each member stands alone.

After every refused request the result has successful=False and a non-empty
reason, and get_parameters returns exactly the values from before. At the end
every node still answers, its /diagnostics agree with its parameters, the
launcher saw no traceback and rclpy's use_sim_time is untouched.

The number of cases is printed in the terminal summary:
``parameter property cases: N (plate_sim: n, ...)``.
"""
from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any

import pytest
from graph_harness import GraphProcess, TestNode, WaitTimeout, full_name, unique_domain_id
from hypothesis import HealthCheck, given, note, settings
from hypothesis import strategies as st
from rclpy.parameter import Parameter, parameter_value_to_python

from maglev_msgs_py import contract

pytestmark = pytest.mark.graph

T = Parameter.Type
NODES = ("plate_sim", "sensor", "estimator", "controller", "allocator")
#: rclpy's own parameters: only requests it must refuse are sent (a valid use_sim_time would break lockstep)
FOREIGN = ("use_sim_time", "start_type_description_service")
#: Hypothesis examples per node and test; the whole file runs in about 1.5 minutes on 2 cores.
EXAMPLES = {"invalid": 200, "valid": 100, "atomic": 75, "each": 50}
CALL_TIMEOUT = 10.0
#: Valid values that would change what the graph does beyond the parameter itself: never sent.
NEVER_VALID = {("plate_sim", "autostart"): (True,)}  # would start stepping the plate

CASES: Counter = Counter()  # node -> requests sent
OUTCOMES: Counter = Counter()  # "accepted" / "refused" -> requests
DEAD: dict[str, str] = {}  # node -> why it stopped answering


# ---------------------------------------------------------------- the graph and the services


@pytest.fixture(scope="module")
def graph(request):
    _register_summary(request.config)
    dom = unique_domain_id()
    # one container: each node has its own parameter services there too, and any node that dies takes it down
    with GraphProcess(mode="lockstep", overrides={"plate_sim.autostart": False}, domain_id=dom,
                      args=["--container"]) as g, \
            TestNode(dom) as t:
        g.wait_ready(t, timeout=120)
        time.sleep(1.0)  # discovery of anything else on the domain
        extra = {n: k for n in NODES if (k := servers(t, n)) != 1}
        assert not extra, f"domain {dom}: parameter servers per node {extra}, expected one each"
        yield g, t
        if DEAD or not g.alive():
            g.dump()


@dataclass
class Spec:
    """One parameter as its descriptor tells it."""
    node: str
    name: str
    type: T
    read_only: bool
    lo: Any = None
    hi: Any = None
    choices: tuple | None = None
    foreign: bool = False

    @property
    def writable(self) -> bool:
        return not self.read_only and not self.foreign


@dataclass
class NodeInfo:
    node: str
    specs: dict  # name -> Spec
    initial: dict  # name -> value (Python; arrays as lists)

    def writable(self) -> list:
        return [s for s in self.specs.values() if s.writable]


_INFO: dict[str, NodeInfo] = {}


def _call(t: TestNode, node: str, request, what: str):
    """request(client) -> future; its result. A node that stops answering fails every later case at once."""
    if node in DEAD:
        raise AssertionError(f"{full_name(node)} stopped answering earlier: {DEAD[node]}")
    try:
        return t._result(request(t.param_client(node, CALL_TIMEOUT)), CALL_TIMEOUT, f"{what} on {full_name(node)}")
    except WaitTimeout as exc:
        DEAD[node] = str(exc)
        raise


def get_values(t: TestNode, node: str, names) -> dict:
    names = list(names)
    res = _call(t, node, lambda c: c.get_parameters(names), "get_parameters")
    assert len(res.values) == len(names), f"get_parameters answered {len(res.values)} of {len(names)} values"
    out = {}
    for n, v in zip(names, res.values):
        x = parameter_value_to_python(v)
        out[n] = list(x) if isinstance(x, (list, tuple)) or type(x).__name__ == "array" else x
    return out


def set_atomically(t: TestNode, node: str, params: list) -> tuple[bool, str]:
    res = _call(t, node, lambda c: c.set_parameters_atomically(params), "set_parameters_atomically")
    return bool(res.result.successful), res.result.reason


def set_each(t: TestNode, node: str, params: list) -> list[tuple[bool, str]]:
    res = _call(t, node, lambda c: c.set_parameters(params), "set_parameters")
    assert len(res.results) == len(params)
    return [(bool(r.successful), r.reason) for r in res.results]


def discover(t: TestNode, node: str) -> NodeInfo:
    if node in _INFO:
        return _INFO[node]
    names = t.list_params(node)
    names = [n for n in names if not n.startswith("qos_overrides.")]
    res = _call(t, node, lambda c: c.describe_parameters(names), "describe_parameters")
    specs = {}
    for name, d in zip(names, res.descriptors):
        assert d.name == name
        foreign = name in FOREIGN
        if foreign and d.dynamic_typing:
            continue  # no request of any type is certain to be refused
        assert foreign or not d.dynamic_typing, f"{node}.{name} is dynamically typed"
        spec = Spec(node, name, T(d.type), d.read_only, foreign=foreign)
        if d.floating_point_range:
            r = d.floating_point_range[0]
            spec.lo, spec.hi = min(r.from_value, r.to_value), max(r.from_value, r.to_value)
        elif d.integer_range:
            r = d.integer_range[0]
            spec.lo, spec.hi = min(r.from_value, r.to_value), max(r.from_value, r.to_value)
        if d.additional_constraints.startswith("one of: "):
            spec.choices = tuple(c.strip() for c in d.additional_constraints[len("one of: "):].split(","))
        assert foreign or d.description, f"{node}.{name} has no description"
        specs[name] = spec
    info = NodeInfo(node, specs, get_values(t, node, specs))
    _INFO[node] = info
    return info


# ---------------------------------------------------------------- strategies

TEXT = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=12)
INT64 = st.integers(-2 ** 63, 2 ** 63 - 1)
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)
FINITE = st.floats(allow_nan=False, allow_infinity=False)
NONFINITE = st.sampled_from([math.nan, math.inf, -math.inf])
ANY_OF_TYPE = {
    T.BOOL: st.booleans(),
    T.INTEGER: INT64,
    T.DOUBLE: ANY_FLOAT,
    T.STRING: TEXT,
    T.BYTE_ARRAY: st.lists(st.binary(min_size=1, max_size=1), max_size=4),
    T.BOOL_ARRAY: st.lists(st.booleans(), max_size=4),
    T.INTEGER_ARRAY: st.lists(INT64, max_size=5),
    T.DOUBLE_ARRAY: st.lists(ANY_FLOAT, max_size=5),
    T.STRING_ARRAY: st.lists(TEXT, max_size=4),
}


def _param(name, type_, value) -> Parameter:
    return Parameter(name, type_, value)


def wrong_type(spec: Spec):
    """Values of another type than the descriptor's (an INTEGER for a DOUBLE is not wrong: converted)."""
    same = {spec.type}
    if spec.type == T.DOUBLE:
        same.add(T.INTEGER)
    if spec.type == T.DOUBLE_ARRAY:
        same.add(T.INTEGER_ARRAY)
    others = [k for k in ANY_OF_TYPE if k not in same]
    return st.sampled_from(others).flatmap(lambda k: ANY_OF_TYPE[k].map(lambda v: _param(spec.name, k, v)))


def _bad_sensors(v):
    return not (len(v) == 3 and len(set(v)) == 3 and all(1 <= x <= 4 for x in v))


def _bad_weights(v):
    return not (len(v) == 3 and all(x >= 0 for x in v) and abs(sum(v) - 1.0) < 1e-3)


def _bad_poles(v):
    return not (len(v) == 3 and all(x < 0 for x in v))


#: Rules of array parameters, as their descriptions state them: (node, name) -> invalid values.
ARRAY_RULES = {
    ("sensor", "sensors"): st.one_of(
        st.lists(st.integers(-10, 10), max_size=5), st.lists(INT64, max_size=4)).filter(_bad_sensors)
        .map(lambda v: (T.INTEGER_ARRAY, v)),
    ("allocator", "a"): st.one_of(
        st.lists(FINITE, max_size=5).filter(_bad_weights).map(lambda v: (T.DOUBLE_ARRAY, v)),
        st.lists(st.integers(-3, 3), max_size=4).filter(_bad_weights).map(lambda v: (T.INTEGER_ARRAY, v))),
    ("estimator", "observer_poles"): st.one_of(
        st.lists(FINITE, max_size=5).filter(_bad_poles).map(lambda v: (T.DOUBLE_ARRAY, v)),
        st.lists(st.integers(-5000, 5000), max_size=4).filter(_bad_poles).map(lambda v: (T.INTEGER_ARRAY, v))),
}
#: Valid values of array parameters.
ARRAY_VALID = {
    ("sensor", "sensors"): st.permutations([1, 2, 3, 4]).map(lambda v: (T.INTEGER_ARRAY, v[:3])),
    ("allocator", "a"): st.tuples(st.floats(0, 1), st.floats(0, 1)).map(
        lambda w: (T.DOUBLE_ARRAY, [min(w), max(w) - min(w), 1.0 - max(w)])),
    ("estimator", "observer_poles"): st.lists(st.floats(-5000.0, -50.0), min_size=3, max_size=3)
    .map(lambda v: (T.DOUBLE_ARRAY, v)),
}
#: Combinations that break a cross-parameter rule; every value is in its own range.
CROSS_RULES = {
    "sensor": st.floats(0.0, 0.01).flatmap(
        lambda y_max: st.floats(y_max, 0.01).map(
            lambda y_min: [_param("y_min", T.DOUBLE, y_min), _param("y_max", T.DOUBLE, y_max)])),
    "allocator": st.one_of(
        st.floats(0.5e-3, 5.5e-3).flatmap(lambda h_max: st.floats(h_max, 5.5e-3).map(
            lambda h_min: [_param("h_min", T.DOUBLE, h_min), _param("h_max", T.DOUBLE, h_max)])),
        st.just([_param("i_max", T.DOUBLE, 0.0)])),  # in [0, 8] but must be positive
}


def invalid_request(spec: Spec):
    """One Parameter the node must refuse."""
    options = [wrong_type(spec), st.just(_param(spec.name, T.NOT_SET, None))]
    if spec.foreign:
        if spec.read_only:
            options.append(ANY_OF_TYPE[spec.type].map(lambda v: _param(spec.name, spec.type, v)))
        return st.one_of(options)
    if spec.read_only:  # any value, its current one included
        options.append(ANY_OF_TYPE[spec.type].map(lambda v: _param(spec.name, spec.type, v)))
        return st.one_of(options)
    k, name = spec.type, spec.name
    if k == T.DOUBLE:
        options.append(NONFINITE.map(lambda v: _param(name, T.DOUBLE, v)))
        if spec.lo is not None:
            lo, hi = spec.lo, spec.hi
            below = st.one_of(st.floats(max_value=lo, exclude_max=True, allow_nan=False),
                              st.just(math.nextafter(lo, -math.inf)), st.just(lo - abs(lo) * 1e-7 - 1e-300))
            above = st.one_of(st.floats(min_value=hi, exclude_min=True, allow_nan=False),
                              st.just(math.nextafter(hi, math.inf)), st.just(hi + abs(hi) * 1e-7 + 1e-300))
            options.append(st.one_of(below, above).filter(lambda v: not lo <= v <= hi)
                           .map(lambda v: _param(name, T.DOUBLE, v)))
            ints = []  # integer literals outside the range
            if math.ceil(lo) - 1 >= -2 ** 63:
                ints.append(st.integers(-2 ** 63, math.ceil(lo) - 1))
            if math.floor(hi) + 1 <= 2 ** 63 - 1:
                ints.append(st.integers(math.floor(hi) + 1, 2 ** 63 - 1))
            options.append(st.one_of(ints).filter(lambda v: not lo <= v <= hi)
                           .map(lambda v: _param(name, T.INTEGER, v)))
    elif k == T.INTEGER and spec.lo is not None:
        lo, hi = spec.lo, spec.hi
        ints = [st.integers(-2 ** 63, lo - 1)] if lo > -2 ** 63 else []
        if hi < 2 ** 63 - 1:
            ints.append(st.integers(hi + 1, 2 ** 63 - 1))
        options.append(st.one_of(ints).map(lambda v: _param(name, T.INTEGER, v)))
    elif k == T.STRING and spec.choices:
        mangled = [c.upper() for c in spec.choices] + [f" {c}" for c in spec.choices] + [c + "\n" for c in spec.choices]
        options.append(st.one_of(TEXT, st.sampled_from(mangled)).filter(lambda v: v not in spec.choices)
                       .map(lambda v: _param(name, T.STRING, v)))
    elif k == T.DOUBLE_ARRAY:
        options.append(st.tuples(st.lists(FINITE, max_size=4), NONFINITE, st.integers(0, 4)).map(
            lambda a: _param(name, T.DOUBLE_ARRAY, a[0][:a[2]] + [a[1]] + a[0][a[2]:])))
    rule = ARRAY_RULES.get((spec.node, spec.name))
    if rule is not None:
        options.append(rule.map(lambda tv: _param(name, *tv)))
    return st.one_of(options)


def valid_request(spec: Spec):
    """One Parameter within the descriptor (the node may still refuse it for another parameter's sake)."""
    k, name = spec.type, spec.name
    never = NEVER_VALID.get((spec.node, spec.name), ())
    if k == T.BOOL:
        return st.sampled_from([b for b in (False, True) if b not in never]).map(lambda v: _param(name, T.BOOL, v))
    if k == T.DOUBLE:
        if spec.lo is None:
            return FINITE.map(lambda v: _param(name, T.DOUBLE, v))
        lo, hi = spec.lo, spec.hi
        options = [st.floats(lo, hi), st.sampled_from([lo, hi])]
        if math.ceil(lo) <= math.floor(hi):
            # an integer literal, as `ros2 param set` sends `5000`
            options.append(st.integers(math.ceil(lo), math.floor(hi)).map(lambda v: ("int", v)))
        return st.one_of(options).map(
            lambda v: _param(name, T.INTEGER, v[1]) if isinstance(v, tuple) else _param(name, T.DOUBLE, v))
    if k == T.INTEGER:
        lo = -2 ** 63 if spec.lo is None else spec.lo
        hi = 2 ** 63 - 1 if spec.hi is None else spec.hi
        return st.integers(lo, hi).map(lambda v: _param(name, T.INTEGER, v))
    if k == T.STRING:
        return (st.sampled_from(spec.choices) if spec.choices else TEXT).map(lambda v: _param(name, T.STRING, v))
    rule = ARRAY_VALID.get((spec.node, spec.name))
    if rule is not None:
        return rule.map(lambda tv: _param(name, *tv))
    return ANY_OF_TYPE[k].map(lambda v: _param(name, k, v))


def invalid_for(info: NodeInfo):
    """An invalid request for any parameter of the node (read-only, rclpy's own, undeclared names too)."""
    specs = sorted(info.specs.values(), key=lambda s: s.name)
    undeclared = TEXT.map(lambda s: "no_such_" + "".join(c for c in s if c.isalnum())).filter(
        lambda n: n not in info.specs).map(lambda n: _param(n, T.DOUBLE, 1.0))
    return st.one_of(st.sampled_from(specs).flatmap(invalid_request), undeclared)


def changes(info: NodeInfo, min_size=1, max_size=4):
    """Several valid changes of different writable parameters."""
    return st.lists(st.sampled_from(sorted(s.name for s in info.writable())), min_size=min_size,
                    max_size=max_size, unique=True).flatmap(
        lambda names: st.tuples(*[valid_request(info.specs[n]) for n in names]).map(list))


# ---------------------------------------------------------------- the properties


def sent_value(p: Parameter, spec: Spec | None):
    """What the node stores for an accepted parameter (an INTEGER for a DOUBLE becomes a float)."""
    v = list(p.value) if isinstance(p.value, (list, tuple)) else p.value
    if spec is not None and spec.type == T.DOUBLE and p.type_ == T.INTEGER:
        return float(v)
    if spec is not None and spec.type == T.DOUBLE_ARRAY and p.type_ == T.INTEGER_ARRAY:
        return [float(x) for x in v]
    return v


def describe(params) -> str:
    return ", ".join(f"{p.name}={p.value!r} ({p.type_.name})" for p in params)


def count(node: str, accepted: bool) -> None:
    CASES[node] += 1
    OUTCOMES["accepted" if accepted else "refused"] += 1


def servers(t, node: str) -> int:
    """How many servers answer the node's get_parameters (more than one: another graph shares the domain)."""
    return t.node.count_services(f"{full_name(node)}/get_parameters")


def assert_unchanged(t, info: NodeInfo, what: str) -> None:
    now = get_values(t, info.node, info.initial)
    diff = {k: (info.initial[k], now[k]) for k in info.initial if now[k] != info.initial[k]}
    assert not diff, f"{what}: the node's parameters changed (before, after): {diff} " \
                     f"({servers(t, info.node)} server(s) of its parameter services)"


def restore(t, info: NodeInfo, names) -> None:
    names = [n for n in dict.fromkeys(names) if n in info.specs]
    if not names:
        return
    params = [Parameter(n, info.specs[n].type, info.initial[n]) for n in names]
    ok, reason = set_atomically(t, info.node, params)
    assert ok, f"restoring {describe(params)} was refused: {reason}"
    assert_unchanged(t, info, "after restoring")


def check_refused(t, info: NodeInfo, params: list, ok: bool, reason: str) -> None:
    assert not ok, f"{full_name(info.node)} accepted {describe(params)}"
    assert reason and reason.strip(), f"refusal of {describe(params)} without a reason"
    assert_unchanged(t, info, f"refused {describe(params)} (reason {reason!r})")


def check_valid_single(t, info: NodeInfo, p: Parameter) -> bool:
    """Accepted and read back exactly, or refused with a reason and nothing changed; True if accepted."""
    spec = info.specs[p.name]
    ok, reason = set_atomically(t, info.node, [p])
    count(info.node, ok)
    note(f"{describe([p])} -> {ok} {reason!r}")
    if not ok:
        check_refused(t, info, [p], ok, reason)
        return False
    got = get_values(t, info.node, [p.name])[p.name]
    assert got == sent_value(p, spec), f"{p.name}: sent {p.value!r}, reads back {got!r}"
    now = get_values(t, info.node, info.initial)
    others = {k for k in info.initial if k != p.name and now[k] != info.initial[k]}
    assert not others, f"setting {p.name} also changed {sorted(others)}"
    restore(t, info, [p.name])
    return True


def hypothesis_settings(kind: str):
    return settings(max_examples=EXAMPLES[kind], deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                           HealthCheck.data_too_large])


@pytest.mark.parametrize("node", NODES)
def test_invalid_values_are_refused_with_a_reason_and_change_nothing(graph, node):
    _, t = graph
    info = discover(t, node)

    @hypothesis_settings("invalid")
    @given(invalid_for(info))
    def prop(p):
        ok, reason = set_atomically(t, node, [p])
        count(node, ok)
        check_refused(t, info, [p], ok, reason)
        # the same request through set_parameters (what `ros2 param set` calls)
        [(ok, reason)] = set_each(t, node, [p])
        count(node, ok)
        check_refused(t, info, [p], ok, reason)
    prop()


@pytest.mark.parametrize("node", NODES)
def test_valid_values_read_back_exactly_or_are_refused_whole(graph, node):
    _, t = graph
    info = discover(t, node)
    writable = sorted(s.name for s in info.writable())

    @hypothesis_settings("valid")
    @given(st.sampled_from(writable).flatmap(lambda n: valid_request(info.specs[n])))
    def prop(p):
        accepted = check_valid_single(t, info, p)
        spec = info.specs[p.name]
        if spec.type == T.DOUBLE and p.type_ == T.INTEGER:  # the literal k has the verdict of k.0
            as_float = check_valid_single(t, info, Parameter(p.name, T.DOUBLE, float(p.value)))
            assert as_float == accepted, f"{p.name}: {p.value} accepted={accepted}, {float(p.value)} " \
                                         f"accepted={as_float}"
    prop()


@pytest.mark.parametrize("node", NODES)
def test_atomic_requests_with_one_invalid_member_change_nothing(graph, node):
    _, t = graph
    info = discover(t, node)
    foreign = sorted(s.name for s in info.specs.values() if s.foreign)
    bad = st.one_of([invalid_for(info)] + [invalid_request(info.specs[n]) for n in foreign])
    cross = CROSS_RULES.get(node)

    @hypothesis_settings("atomic")
    @given(changes(info, 1, 4), bad, st.integers(0, 4), st.none() if cross is None else st.none() | cross)
    def prop(good, invalid, at, broken):
        params = good[:at] + [invalid] + good[at:]
        if broken is not None:  # or: every member valid in itself, the combination not
            params = [p for p in good if p.name not in {b.name for b in broken}] + broken
        note(describe(params))
        ok, reason = set_atomically(t, node, params)
        count(node, ok)
        check_refused(t, info, params, ok, reason)
    prop()


@pytest.mark.parametrize("node", NODES)
def test_non_atomic_requests_take_each_member_on_its_own(graph, node):
    _, t = graph
    info = discover(t, node)
    writable = sorted(s.name for s in info.writable())
    member = st.one_of(st.sampled_from(writable).flatmap(lambda n: valid_request(info.specs[n])), invalid_for(info))

    @hypothesis_settings("each")
    @given(st.lists(member, min_size=2, max_size=4))
    def prop(params):
        results = set_each(t, node, params)
        expected = dict(info.initial)
        for p, (ok, reason) in zip(params, results):
            count(node, ok)
            if ok:
                assert p.name in info.specs and info.specs[p.name].writable, f"accepted {describe([p])}"
                expected[p.name] = sent_value(p, info.specs[p.name])
            else:
                assert reason, f"refusal of {describe([p])} without a reason"
        now = get_values(t, node, info.initial)
        assert now == expected, f"{describe(params)} -> {results}: parameters {now}, expected {expected}"
        restore(t, info, [p.name for p, (ok, _) in zip(params, results) if ok])
    prop()


# ---------------------------------------------------------------- fixed cases (bugs found, and the basics)

#: (node, parameters, must be refused?) -- None: accepted or refused, the node must live on.
FIXED = [
    # in range, but longer than the estimator's differentiator history: the post-set callback raised and
    # ended the estimator process (found by the valid-values property); now refused with the reason
    ("estimator", [("T", T.DOUBLE, 0.2)], None),
    ("estimator", [("T", T.DOUBLE, 1.0)], None),
    ("estimator", [("wc", T.DOUBLE, 10.0)], None),
    ("estimator", [("wc", T.INTEGER, 10)], None),
    # three negative poles, but at z = 1 or beyond Nyquist: passed validation, the observer raised on apply
    ("estimator", [("observer_poles", T.DOUBLE_ARRAY, [-1e-9, -800.0, -800.0])], True),
    ("estimator", [("observer_poles", T.DOUBLE_ARRAY, [-1e300, -800.0, -800.0])], True),
    ("estimator", [("observer_poles", T.INTEGER_ARRAY, [-1000000, -1000000, -1000000])], True),
    ("estimator", [("alpha", T.DOUBLE, 5.0), ("T", T.DOUBLE, 0.5)], None),
    ("controller", [("law", T.STRING, "pid")], True),
    ("controller", [("kp", T.INTEGER, 5000)], False),
    ("controller", [("kp", T.DOUBLE, math.nan)], True),
    ("controller", [("kd", T.DOUBLE, math.inf)], True),
    ("controller", [("kp", T.STRING, "5000")], True),
    ("controller", [("fs", T.DOUBLE, 16000.0)], True),
    ("controller", [("kp", T.INTEGER, 6000), ("kd", T.DOUBLE, -3.0)], True),
    ("controller", [("law", T.STRING, "mfc_u"), ("kp", T.DOUBLE, math.nan)], True),
    ("controller", [("reference_delay", T.INTEGER, 1)], True),
    ("sensor", [("hold_limit", T.BOOL, True)], True),
    ("sensor", [("sensors", T.INTEGER_ARRAY, [1, 2, 2])], True),
    ("sensor", [("y_min", T.DOUBLE, 0.009), ("y_max", T.DOUBLE, 0.001)], True),
    ("allocator", [("a", T.INTEGER_ARRAY, [0, 0, 1])], False),
    ("allocator", [("a", T.DOUBLE_ARRAY, [0.5, 0.5, math.nan])], True),
    ("allocator", [("i_max", T.DOUBLE, 0.0)], True),
    # one name twice in an atomic request, the first invalid: the last value won the validation and the
    # request was accepted (found by the atomic-request property in the full suite); now refused
    ("allocator", [("a", T.INTEGER_ARRAY, []), ("a", T.DOUBLE_ARRAY, [0.5, 0.0, 0.5])], True),
    ("allocator", [("a", T.DOUBLE_ARRAY, [0.5, 0.0, 0.5]), ("a", T.DOUBLE_ARRAY, [0.5, 0.0, 0.5])], True),
    ("plate_sim", [("mode", T.STRING, "realtime")], True),
    ("plate_sim", [("truth.m", T.DOUBLE, 1.0)], True),
    ("plate_sim", [("stop_at", T.INTEGER, 3), ("faults.sensor_step.channel", T.INTEGER, 5)], True),
    ("plate_sim", [("use_sim_time", T.STRING, "false")], True),
    ("plate_sim", [("autostart", T.STRING, "true")], True),
]


@pytest.mark.parametrize("node,members,refused", FIXED, ids=[
    f"{n}:{','.join(f'{m[0]}={m[2]!r}' for m in ms)}" for n, ms, _ in FIXED])
def test_fixed_cases(graph, node, members, refused):
    _, t = graph
    info = discover(t, node)
    params = [Parameter(n, k, v) for n, k, v in members]
    ok, reason = set_atomically(t, node, params)
    count(node, ok)
    if ok:
        assert refused is not True, f"accepted {describe(params)}"
        now = get_values(t, node, [p.name for p in params])
        assert now == {p.name: sent_value(p, info.specs[p.name]) for p in params}
        restore(t, info, [p.name for p in params])
    else:
        assert refused is not False, f"refused {describe(params)}: {reason}"
        check_refused(t, info, params, ok, reason)
    assert t.list_params(node, timeout=CALL_TIMEOUT)  # still alive


@pytest.mark.parametrize("node", NODES)
def test_current_values_choices_and_integer_literals_are_accepted(graph, node):
    """Every writable parameter takes its own value, each of its choices, an integer literal of an integral value."""
    _, t = graph
    info = discover(t, node)
    for spec in info.writable():
        v = info.initial[spec.name]
        requests = [Parameter(spec.name, spec.type, v)]
        if spec.type == T.DOUBLE and float(v).is_integer():
            requests.append(Parameter(spec.name, T.INTEGER, int(v)))
        for c in spec.choices or ():
            requests.append(Parameter(spec.name, T.STRING, c))
        if spec.type == T.BOOL and (not v) not in NEVER_VALID.get((node, spec.name), ()):
            requests.append(Parameter(spec.name, T.BOOL, not v))
        for p in requests:
            ok, reason = set_atomically(t, node, [p])
            count(node, ok)
            assert ok, f"{full_name(node)} refused {describe([p])}: {reason}"
            assert get_values(t, node, [p.name])[p.name] == sent_value(p, spec)
            restore(t, info, [p.name])


def test_every_node_survived_and_reports_what_its_parameters_say(graph):
    """After all the cases: every node answers, nothing changed, /diagnostics agree, no traceback."""
    from diagnostic_msgs.msg import DiagnosticArray

    from maglev_msgs_py import qos
    g, t = graph
    assert not DEAD, DEAD
    assert g.alive(), g.output()[-3000:]
    for node in NODES:
        info = discover(t, node)
        assert_unchanged(t, info, "after all cases")
        if "use_sim_time" in info.initial:
            assert info.initial["use_sim_time"] is True  # lockstep
    diags = t.subscribe_collect(contract.DIAGNOSTICS, DiagnosticArray, qos.DIAGNOSTICS)
    t0 = time.monotonic()
    wanted = {f"maglev/{n}" for n in ("sensor", "controller", "allocator")}

    def statuses():
        out = {}
        for msg in list(diags):
            for s in msg.status:
                out[s.name] = s
        return out
    t.wait_for(lambda: wanted <= set(statuses()), 30, f"diagnostics of {sorted(wanted)}")
    for name, status in statuses().items():
        node = name.split("/", 1)[1]
        if node not in _INFO:
            continue
        params = _INFO[node].initial
        for kv in status.values:
            if kv.key in params:
                assert kv.value == str(params[kv.key]), f"{name}: {kv.key} = {kv.value} but the parameter " \
                                                        f"is {params[kv.key]!r}"
    assert time.monotonic() - t0 < 30
    assert "Traceback" not in g.output(), g.output()[-4000:]


# ---------------------------------------------------------------- the count in the terminal summary


class _Summary:
    def pytest_terminal_summary(self, terminalreporter):
        if not CASES:
            return
        per_node = ", ".join(f"{n}: {CASES[n]}" for n in NODES if CASES[n])
        terminalreporter.write_line(f"parameter property cases: {sum(CASES.values())} ({per_node}; "
                                    f"refused {OUTCOMES['refused']}, accepted {OUTCOMES['accepted']})")


def _register_summary(config) -> None:
    if not config.pluginmanager.has_plugin("maglev-parameter-cases"):
        config.pluginmanager.register(_Summary(), "maglev-parameter-cases")
