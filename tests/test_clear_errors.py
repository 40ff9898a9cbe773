"""Errors a user can cause give one clear line, not a traceback (issue #6; scenario validation, issue #4).

Through the real CLI (`.venv/bin/maglev` in a subprocess): a YAML syntax
error (scenario and parameters file), scenario files with an unknown key, a
wrong type, a missing field; an unknown law (option and parameters file); a
missing bag, a directory that is not a bag, bags without the topics `maglev
analyze` needs, a bag whose run description is broken. Each exits with status
2 and prints exactly one line on stderr, `<prog>: error: ...`, naming the file,
the key or the allowed values. The full matrix of bad scenario files goes
through `cli.main` in-process (the same handler, without a process start per
case), and a bug still shows its traceback.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from maglev_bringup import cli
from maglev_bringup.cli import sim as sim_command
from maglev_control.laws import LAWS
from maglev_msgs_py import contract

MAGLEV = str(Path(sys.executable).with_name("maglev"))
GOOD = {"name": "mine", "description": "a user scenario", "initial_mm": [5.5, 5.5, 5.5],
        "reference": {"all": [[0.0, 0.04, 5.0]]}, "duration": 0.05, "evaluation": [0.0, 0.05]}


def maglev(*args, timeout=300):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.pop("MAGLEV_DEBUG", None)
    return subprocess.run([MAGLEV, *map(str, args)], capture_output=True, text=True, timeout=timeout, env=env)


def one_line(stderr: str, rc: int, *names: str) -> str:
    """stderr is one line 'maglev...: error: ...' naming every one of `names`; the exit status is 2."""
    assert "Traceback" not in stderr, stderr
    lines = stderr.strip("\n").splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got {len(lines)}:\n{stderr}"
    line = lines[0]
    assert line.startswith("maglev") and ": error: " in line, line
    for n in names:
        assert n in line, f"{n!r} not named in: {line}"
    assert rc == 2, f"exit status {rc}: {line}"
    return line


def write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text))
    return path


def scenario_file(tmp_path: Path, filename: str = "s.yaml", /, **changes) -> Path:
    """GOOD with `changes` (a value DROP leaves the key out) as a YAML file."""
    import yaml
    data = {**GOOD, **changes}
    data = {k: v for k, v in data.items() if v is not DROP}
    p = tmp_path / filename
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


DROP = object()


# ---------------------------------------------------------------- bad YAML, through the CLI


def test_a_scenario_file_with_a_yaml_syntax_error(tmp_path):
    bad = write(tmp_path / "broken.yaml", """\
        name: broken
        reference:
          all: [[0.0, 2.0, 2.0]
        duration: 3
        """)
    out = maglev("sim", "--experiment", bad)
    line = one_line(out.stderr, out.returncode, str(bad), "not valid YAML")
    assert f"{bad}:4:" in line  # the line (and column) where the parser gave up
    assert out.stdout == ""


def test_a_parameters_file_with_a_yaml_syntax_error(tmp_path):
    bad = write(tmp_path / "params.yaml", """\
        /maglev/controller:
          ros__parameters:
            kp: [5000
        """)
    out = maglev("sim", "--experiment", "lift_off", "--params", bad)
    one_line(out.stderr, out.returncode, str(bad), "not valid YAML")


def test_a_missing_scenario_file_and_an_unknown_scenario_name(tmp_path):
    out = maglev("sim", "--experiment", tmp_path / "nope.yaml")
    one_line(out.stderr, out.returncode, str(tmp_path / "nope.yaml"), "not found")
    out = maglev("sim", "--experiment", "hover")
    one_line(out.stderr, out.returncode, "'hover'", "lift_off", "vertical", "sensor_step")


@pytest.mark.parametrize("change,names", [
    ({"colour": "red"}, ["unknown key colour", "allowed: name"]),
    ({"duration": "3 s"}, ["duration", "'3 s'"]),
    ({"duration": DROP}, ["missing key 'duration'"]),
], ids=["unknown-key", "wrong-type", "missing-field"])
def test_a_scenario_file_with_an_unknown_key_a_wrong_type_or_a_missing_field(tmp_path, change, names):
    path = scenario_file(tmp_path, **change)
    out = maglev("sim", "--experiment", path)
    one_line(out.stderr, out.returncode, str(path), *names)


def test_a_valid_scenario_file_runs_by_path(tmp_path):
    path = scenario_file(tmp_path, "mine.yaml")
    out = maglev("sim", "--experiment", path, "--json")
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["experiment"] == str(path) and res["sim_seconds"] == pytest.approx(0.05)


# ---------------------------------------------------------------- unknown law, through the CLI


def test_an_unknown_law_names_the_allowed_laws(tmp_path):
    out = maglev("sim", "--law", "pid", "--experiment", "lift_off")
    one_line(out.stderr, out.returncode, "--law", "'pid'", *LAWS)
    out = maglev("experiment", "lift_off", "--law", "pid")
    one_line(out.stderr, out.returncode, "'pid'", *LAWS)


def test_an_unknown_law_in_a_parameters_file(tmp_path):
    from maglev_bringup.config import default_path
    params = tmp_path / "params.yaml"
    params.write_text(default_path().read_text().replace("law: mbc ", "law: pid "))
    assert "law: pid" in params.read_text()
    out = maglev("sim", "--experiment", "lift_off", "--params", params)
    one_line(out.stderr, out.returncode, "'pid'", *LAWS)


# ---------------------------------------------------------------- bags, through the CLI


def write_bag(path: Path, messages) -> Path:
    """A rosbag2 MCAP bag of `messages`: [(topic, type name, rosbags message)]."""
    from maglev_bringup.results.bag import BagWriter, KNOWN_TOPICS, profile_qos, typestore
    store = typestore()
    w = BagWriter(path)
    for i, (topic, msgtype, msg) in enumerate(messages):
        kind = KNOWN_TOPICS.get(topic, (None, "latched"))[1]
        w.connect(topic, msgtype, [profile_qos(kind)])
        w.write(topic, 1_000_000 * (i + 1), bytes(store.serialize_cdr(msg, msgtype)))
    w.close()
    return path


def _joint_state(names, positions):
    import numpy as np
    from maglev_bringup.results.bag import typestore
    s = typestore()
    JointState, Header = s.types["sensor_msgs/msg/JointState"], s.types["std_msgs/msg/Header"]
    Time = s.types["builtin_interfaces/msg/Time"]
    return JointState(header=Header(stamp=Time(sec=0, nanosec=31250 * 32), frame_id=""), name=list(names),
                      position=np.array(positions, dtype=float), velocity=np.array([], dtype=float),
                      effort=np.array([], dtype=float))


def _string(text):
    from maglev_bringup.results.bag import typestore
    return typestore().types["std_msgs/msg/String"](data=text)


def _diagnostics():
    from maglev_bringup.results.bag import typestore
    s = typestore()
    Header, Time = s.types["std_msgs/msg/Header"], s.types["builtin_interfaces/msg/Time"]
    Status = s.types["diagnostic_msgs/msg/DiagnosticStatus"]
    return s.types["diagnostic_msgs/msg/DiagnosticArray"](
        header=Header(stamp=Time(sec=1, nanosec=0), frame_id=""),
        status=[Status(level=0, name="maglev/sensor", message="ok", hardware_id="maglev", values=[])])


def test_a_missing_bag(tmp_path):
    out = maglev("analyze", tmp_path / "no_such_bag")
    one_line(out.stderr, out.returncode, str(tmp_path / "no_such_bag"), "does not exist")


def test_a_directory_or_a_file_that_is_not_a_bag(tmp_path):
    (tmp_path / "empty").mkdir()
    out = maglev("analyze", tmp_path / "empty")
    one_line(out.stderr, out.returncode, str(tmp_path / "empty"), "metadata.yaml")
    f = write(tmp_path / "file.txt", "not a bag\n")
    out = maglev("analyze", f)
    one_line(out.stderr, out.returncode, str(f), "not a bag directory")


@pytest.mark.parametrize("content", ["raw", "diagnostics"])
def test_a_bag_without_the_needed_topics(tmp_path, content):
    from maglev_bringup.results.bag import KNOWN_TOPICS
    if content == "raw":
        msgs = [(contract.RAW, KNOWN_TOPICS[contract.RAW][0], _joint_state(contract.RAW_NAMES, [2e-3] * 4))]
    else:
        msgs = [(contract.DIAGNOSTICS, KNOWN_TOPICS[contract.DIAGNOSTICS][0], _diagnostics())]
    bag = write_bag(tmp_path / f"only_{content}", msgs)
    out = maglev("analyze", bag)
    line = one_line(out.stderr, out.returncode, str(bag), contract.EXPERIMENT, contract.COMMAND, contract.CURRENTS)
    assert msgs[0][0] in line  # what the bag has instead


@pytest.mark.parametrize("info,names", [
    ("{not json", ["unexpected message content"]),
    (json.dumps({"experiment": "lift_off", "law": "mbc"}), ["lacks duration, evaluation, fault_time"]),
], ids=["not-json", "incomplete"])
def test_a_bag_with_a_broken_run_description(tmp_path, info, names):
    from maglev_bringup.results.bag import KNOWN_TOPICS
    from maglev_msgs_py import convert
    cmd = convert.flat_names(contract.command_spec("v"))
    cur = convert.flat_names(contract.CURRENTS_SPEC)
    bag = write_bag(tmp_path / "broken", [
        (contract.EXPERIMENT, "std_msgs/msg/String", _string(info)),
        (contract.COMMAND, KNOWN_TOPICS[contract.COMMAND][0], _joint_state(cmd, [0.0] * len(cmd))),
        (contract.CURRENTS, KNOWN_TOPICS[contract.CURRENTS][0], _joint_state(cur, [0.0] * len(cur)))])
    out = maglev("analyze", bag)
    one_line(out.stderr, out.returncode, str(bag), *names)


# ---------------------------------------------------------------- scenario validation (issue #4), in-process

BAD_SCENARIOS = [
    # (id, YAML text or changes of GOOD, words the line must hold)
    ("empty-file", "", ["empty"]),
    ("not-a-mapping", "- name: x\n", ["must be a mapping"]),
    ("unknown-key", {"durration": 3.0}, ["unknown key durration", "allowed:"]),
    ("two-unknown-keys", {"colour": 1, "size": 2}, ["unknown keys colour, size"]),
    ("missing-name", {"name": DROP}, ["missing key 'name'"]),
    ("missing-reference", {"reference": DROP}, ["missing key 'reference'"]),
    ("name-not-a-string", {"name": [1, 2]}, ["name must be a non-empty string"]),
    ("description-not-a-string", {"description": {"a": 1}}, ["description must be a string"]),
    ("duration-string", {"duration": "long"}, ["duration", "expected a finite number"]),
    ("duration-exponent-string", "name: x\nreference: {all: []}\nduration: 1e-3\n", ["duration", "write 1.0e-3"]),
    ("duration-bool", {"duration": True}, ["duration", "expected a finite number"]),
    ("duration-negative", {"duration": -1.0}, ["duration", "must be positive"]),
    ("duration-nan", "name: x\nreference: {all: []}\nduration: .nan\n", ["duration", "finite"]),
    ("initial-length", {"initial_mm": [5.5, 5.5]}, ["initial_mm", "list of 3"]),
    ("initial-range", {"initial_mm": [5.5, 5.5, 9.0]}, ["initial_mm[2]", "outside 0.8..5.5 mm"]),
    ("reference-not-a-mapping", {"reference": [[0.0, 1.0, 2.0]]}, ["reference must map"]),
    ("reference-channel", {"reference": {"y4": []}}, ["reference", "unknown key y4"]),
    ("segment-shape", {"reference": {"all": [[0.0, 1.0]]}}, ["reference.all[0]", "list of 3"]),
    ("segment-type", {"reference": {"y2": [[0.0, "fast", 2.0]]}}, ["reference.y2[0] duration", "'fast'"]),
    ("segment-target", {"reference": {"all": [[0.0, 0.04, 0.5]]}}, ["reference.all[0] target", "0.8..5.5 mm"]),
    ("segment-start", {"reference": {"all": [[-1.0, 0.04, 2.0]]}}, ["reference.all[0] t_start", "outside"]),
    ("segment-zero-duration", {"reference": {"all": [[0.0, 0.0, 2.0]]}}, ["reference.all[0] duration", "positive"]),
    ("segments-overlap", {"reference": {"all": [[0.0, 0.03, 2.0], [0.01, 0.01, 3.0]]}}, ["overlap"]),
    ("faults-not-a-list", {"faults": {"kind": "sensor_step"}}, ["faults", "list"]),
    ("fault-not-a-mapping", {"faults": [3]}, ["faults[0]", "mapping"]),
    ("fault-kind", {"faults": [{"kind": "heat", "channel": 1, "t": 0.01}]}, ["faults[0]", "'heat'", "sensor_step"]),
    ("fault-missing-t", {"faults": [{"kind": "sensor_step", "channel": 1}]}, ["faults[0]", "missing key 't'"]),
    ("fault-typo", {"faults": [{"kind": "sensor_step", "channel": 1, "t": 0.01, "vlaue": 1e-4}]},
     ["faults[0]", "unknown key vlaue"]),
    ("fault-channel", {"faults": [{"kind": "sensor_step", "channel": 5, "t": 0.01}]}, ["faults[0]", "channel", "5"]),
    ("fault-channel-bool", {"faults": [{"kind": "sensor_step", "channel": True, "t": 0.01}]}, ["channel", "True"]),
    ("fault-channel-float", {"faults": [{"kind": "sensor_step", "channel": 1.5, "t": 0.01}]}, ["channel", "1.5"]),
    ("fault-value-range", {"faults": [{"kind": "current_additive", "channel": 1, "value": 9.0, "t": 0.01}]},
     ["faults[0]: value", "outside -8..8"]),
    ("fault-after-the-end", {"faults": [{"kind": "sensor_step", "channel": 1, "value": 1e-4, "t": 3.0}]},
     ["faults[0]: t", "outside 0..0.05 s"]),
    ("fault-end-before-start", {"faults": [{"kind": "sensor_step", "channel": 1, "t": 0.02, "t_end": 0.01}]},
     ["faults[0]", "t_end", "after"]),
    ("evaluation-shape", {"evaluation": [0.0]}, ["evaluation", "list of 2"]),
    ("evaluation-outside", {"evaluation": [0.0, 1.0]}, ["evaluation window", "inside"]),
    ("evaluation-reversed", {"evaluation": [0.04, 0.01]}, ["evaluation window"]),
]


@pytest.mark.parametrize("text,names", [c[1:] for c in BAD_SCENARIOS], ids=[c[0] for c in BAD_SCENARIOS])
def test_scenario_validation_names_the_file_the_key_and_the_problem(tmp_path, capsys, monkeypatch, text, names):
    monkeypatch.delenv("MAGLEV_DEBUG", raising=False)
    path = write(tmp_path / "bad.yaml", text) if isinstance(text, str) else scenario_file(tmp_path, "bad.yaml", **text)
    rc = cli.main(["sim", "--experiment", str(path)])
    err = capsys.readouterr().err
    one_line(err, rc, str(path), *names)


def test_the_shipped_scenarios_pass_their_validation():
    from maglev_bringup.scenarios import available, load
    assert {"lift_off", "vertical", "tilt", "actuator_additive", "actuator_multiplicative", "sensor_step"} <= \
        set(available())
    for name in available():
        s = load(name)
        assert s.name == name and s.duration > 0


# ---------------------------------------------------------------- what is not a user error


def test_a_bug_keeps_its_traceback_and_maglev_debug_shows_one_for_user_errors(tmp_path, monkeypatch, capsys):
    def bug(args):
        raise RuntimeError("a bug")
    monkeypatch.setattr(sim_command, "run", bug)
    with pytest.raises(RuntimeError, match="a bug"):
        cli.main(["sim"])
    monkeypatch.undo()
    path = scenario_file(tmp_path, duration=DROP)
    monkeypatch.setenv("MAGLEV_DEBUG", "1")
    from maglev_bringup.errors import ScenarioError
    with pytest.raises(ScenarioError, match="missing key 'duration'"):
        cli.main(["sim", "--experiment", str(path)])
    monkeypatch.delenv("MAGLEV_DEBUG")
    assert cli.main(["sim", "--experiment", str(path)]) == 2
    one_line(capsys.readouterr().err, 2, "missing key 'duration'")
