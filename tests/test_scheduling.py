"""Real-time scheduling of a node process (maglev_msgs_py.scheduling): MAGLEV_RT_PRIORITY, SCHED_FIFO, BLAS.

Claims: a priority is 0 or 1-99 and anything else is one clear error; 0 changes nothing; 1-99 puts every
thread of the process under SCHED_FIFO with BLAS on one thread; without the permission the process keeps the
normal scheduler and says why in one line (never raises); the launcher and the launch file pass it on.
"""
from __future__ import annotations

import json
import os
import resource
import subprocess
import sys

import pytest

from maglev_msgs_py import scheduling

CHILD = """
import json, os, resource, sys
from maglev_msgs_py import scheduling
from threadpoolctl import threadpool_info
import numpy  # BLAS loaded, its threads started
if sys.argv[1] == "drop":  # no real-time priority allowed: ulimit -r 0, and no CAP_SYS_NICE (not root)
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
    if os.geteuid() == 0:
        os.setuid(65534)  # nobody, after the imports (it may not read root's files)
applied, line = scheduling.apply(int(sys.argv[2]))
policies = sorted({os.sched_getscheduler(int(t)) for t in os.listdir("/proc/self/task")})
blas = sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})
print(json.dumps({"applied": applied, "line": line, "policies": policies, "blas": blas}))
"""


def _child(*args: str) -> dict:
    r = subprocess.run([sys.executable, "-c", CHILD, *args], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def _permitted(prio: int) -> bool:
    return os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= prio


@pytest.mark.parametrize("value, want", [(None, 0), ("", 0), (0, 0), ("0", 0), (1, 1), ("50", 50), (99, 99)])
def test_a_priority_is_0_or_1_to_99(value, want):
    assert scheduling.priority(value) == want


@pytest.mark.parametrize("value, why", [(100, "1 to 99"), (-1, "1 to 99"), ("abc", "an integer"),
                                        (1.5, "an integer"), (True, "an integer"), ("5.0", "an integer")])
def test_anything_else_is_one_clear_error(value, why):
    with pytest.raises(ValueError, match=why):
        scheduling.priority(value)


def test_the_environment_variable_is_named_in_its_error():
    assert scheduling.from_env({}) == 0
    assert scheduling.from_env({scheduling.ENV: " 20 "}) == 20
    with pytest.raises(ValueError, match=f"{scheduling.ENV}=fast: .*an integer"):
        scheduling.from_env({scheduling.ENV: "fast"})


def test_priority_0_changes_nothing():
    before = os.sched_getscheduler(0)
    assert scheduling.apply(0) == (False, "")
    assert os.sched_getscheduler(0) == before


@pytest.mark.graph
@pytest.mark.skipif(not _permitted(1), reason="SCHED_FIFO needs CAP_SYS_NICE or ulimit -r >= 1 here")
def test_every_thread_runs_under_sched_fifo_with_blas_on_one_thread():
    got = _child("keep", "1")
    assert got["applied"] and "SCHED_FIFO priority 1" in got["line"], got
    assert got["policies"] == [os.SCHED_FIFO], got
    assert got["blas"] == [1], got


@pytest.mark.graph
def test_without_the_permission_the_normal_scheduler_stays_and_one_line_says_why():
    got = _child("drop", "1")
    assert not got["applied"] and "not permitted" in got["line"] and "ulimit -r" in got["line"], got
    assert got["policies"] == [os.SCHED_OTHER], got


def test_a_bad_value_stops_a_node_with_one_line(monkeypatch, capsys):
    """node_tools.run reads MAGLEV_RT_PRIORITY before anything else: exit 2 and `maglev: error: ...`."""
    from maglev_msgs_py import node_tools
    monkeypatch.setenv(scheduling.ENV, "100")
    assert node_tools.run(lambda: pytest.fail("no node is built")) == node_tools.EXIT_ERROR
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"maglev: error: {scheduling.ENV}=100: "), err


@pytest.fixture
def throttled(monkeypatch):
    """(now, got, make): a settable clock (now[0], s) for node_tools.Throttled, the lines that reached its logger,
    and make() -> a new Throttled warning once a second to that logger."""
    from maglev_msgs_py import node_tools
    now, got = [100.0], []
    monkeypatch.setattr(node_tools.time, "monotonic", lambda: now[0])

    class Logger:
        warning = got.append
    return now, got, lambda level="warning": node_tools.Throttled(Logger(), level, period=1.0)


def test_a_throttled_log_call_reaches_the_logger_at_most_once_a_period(throttled):
    """node_tools.Throttled: what a node logs at every block reaches rclpy's logger once a period (rclpy's own
    throttle inspects the caller's frame first, 1.5 ms a call: it kept a real-time graph behind)."""
    now, got, make = throttled
    log = make()
    for k in range(25):  # 2.5 s of calls every 0.1 s
        now[0] = 100.0 + k / 10
        log(f"call {k}")
    assert got == ["call 0", "call 10", "call 20"]
    with pytest.raises(ValueError, match="log level must be one of info, warning, error, got 'warn'"):
        make("warn")


def test_a_throttled_log_call_about_something_new_reaches_the_logger_at_once(throttled):
    """node_tools.Throttled with a key: each key at most once a period, a new key at once (a stale stretch of 0.4 s
    within a give-up's warnings was never logged, CI 2026-12-19); faults that alternate log once a period each;
    without a key, the text without its digits is the key."""
    now, got, make = throttled
    log = make()
    keys = ["a"] * 5 + ["ab"] * 3 + ["a", "ab"] * 6  # 0.1 s apart: 1.9 s of calls
    for k, key in enumerate(keys):
        now[0] = 100.0 + k / 10
        log(f"{key} {k}", key=key)
    assert got == ["a 0", "ab 5", "a 10", "ab 15"], got
    got.clear()
    log = make()
    for k, text in enumerate(["late command for t=1.083 s", "late command for t=1.084 s", "no command for t=1.085 s",
                              "late command for t=1.086 s", "no command for t=1.087 s"]):
        now[0] = 200.0 + k / 10
        log(text)  # the default key: the text without its digits
    assert got == ["late command for t=1.083 s", "no command for t=1.085 s"], got


def test_parameters_a_node_does_not_have_are_named_in_one_warning():
    """rclpy ignores an override (parameters file, -p, maglev launch --set) that the node does not declare, without
    a word: a renamed parameter (late_age, now late_periods) would look taken. parameters.declare names them in one
    warning with the close declared names. A real rclpy node with overrides."""
    import rclpy
    from rclpy.parameter import Parameter

    from maglev_msgs_py.parameters import Param, declare, unknown_overrides
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=0)
    try:
        node = rclpy.create_node("unknown_overrides", context=ctx, start_parameter_services=False,
                                 parameter_overrides=[Parameter("late_age", value=0.01),
                                                      Parameter("max_age", value=0.2)])
        warned = []

        class Logger:
            warning = warned.append
        node.get_logger = Logger
        params = [Param("max_age", 0.1, "s"), Param("late_periods", 1.0, "periods")]
        current = declare(node, params)
        assert current == {"max_age": 0.2, "late_periods": 1.0}
        assert warned == ["parameters this node does not have, ignored: late_age (did you mean max_age or "
                          "late_periods?)"], warned
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    assert unknown_overrides(["zz"], ["kp"]) == "parameters this node does not have, ignored: zz"


def test_one_node_logs_at_several_severities_through_throttled_and_the_rearm_service():
    """rclpy ties a call site to the severity of its first call and raises ValueError for another: a warning and
    an error of one node through one shared line killed that node, and so did the re-arm service's answer, logged
    as a warning when refused and as info when taken from one line (plate_sim died in the real-time soak once a
    refused re-arm was followed by a taken one, 2026-12-18). A real rclpy logger and the real plate_sim node."""
    import rclpy
    from std_srvs.srv import Trigger

    from maglev_msgs_py import node_tools
    from maglev_plant_sim.plate_node import PlateSimNode
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=0)
    try:
        node = rclpy.create_node("throttled_severities", context=ctx, start_parameter_services=False)
        for level in ("warning", "error", "info", "warning"):
            node_tools.Throttled(node.get_logger(), level)(f"a {level}")
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    rclpy.init(args=["--ros-args", "-p", "mode:=realtime", "-p", "autostart:=false"])
    try:
        plate = PlateSimNode()
        answers = []
        for taken in (False, True, False, True):
            plate.stepper.rearm = lambda taken=taken: (taken, "taken" if taken else "refused: re-arm once ...")
            answers.append(plate._rearm_srv(Trigger.Request(), Trigger.Response()).success)
        assert answers == [False, True, False, True]
        plate.destroy_node()
    finally:
        rclpy.shutdown()
