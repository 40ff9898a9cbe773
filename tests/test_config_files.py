"""The shipped parameters files and ``--set`` (issue 22: the paper's set one flag away; `maglev sim --set`).

- maglev_paper.yaml (the paper's set) and maglev.yaml (the default) have the same sections and keys, so the two
  cannot drift; the paper's file holds the paper's values, and every value in which maglev.yaml differs is named in
  maglev.yaml's head comment.
- ``maglev sim --set NODE.PARAM=VALUE`` changes the run as a parameters file with that value does, and a bad key or
  value is one line ``maglev: error: ...`` (through ``cli.main`` in-process: the same handler as the command).
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from maglev_bringup import cli, config
from maglev_bringup.errors import ConfigError

DEFAULT = config.default_path()
PAPER = DEFAULT.with_name("maglev_paper.yaml")
#: the paper's values (Sec. 4.1, 4.2, Table 1, Remark 9); the file may hold more (what the paper does not give)
PAPER_VALUES = {
    "controller": {"kp": 5000.0, "kd": 195.0, "gamma_v": 1.0, "gamma_F": 1.0, "gamma_u": 1.6e-5, "gamma_i0": 40.0,
                   "reference_delay": False, "block_size": 1, "fs": 32000.0},
    "estimator": {"alpha": 4.0, "beta": 4.0, "N": 0, "wc": 840.0, "method": "midpoint",
                  "observer_poles": [-820.0, -840.0, -860.0], "block_size": 1},
    "sensor": {"notch_enabled": True, "notch_frequency": 942.0, "sensors": [1, 2, 3], "block_size": 1},
    "allocator": {"h_min": 0.0008, "h_max": 0.0055, "i_max": 8.0, "a": [0.0, 0.5, 0.5], "block_size": 1},
    "plate_sim": {"block_size": 1},
}
SHORT = {"name": "short", "description": "a short lift", "initial_mm": [5.5, 5.5, 5.5],
         "reference": {"all": [[0.0, 0.04, 5.0]]}, "duration": 0.05, "evaluation": [0.0, 0.05]}


def sections(path: Path) -> dict:
    """{section: set of its (flattened) parameter names} of a parameters file as written."""
    data = yaml.safe_load(path.read_text())
    return {name: set(config._flatten(body["ros__parameters"])) for name, body in data.items()}


def test_the_paper_file_and_the_default_file_have_the_same_keys():
    assert PAPER.is_file(), PAPER
    assert sections(PAPER) == sections(DEFAULT)
    paper, default = config.load(PAPER), config.load(DEFAULT)
    assert {n: set(p) for n, p in paper.items()} == {n: set(p) for n, p in default.items()}


def test_the_paper_file_holds_the_paper_values():
    paper = config.load(PAPER)
    for node, values in PAPER_VALUES.items():
        for key, value in values.items():
            assert paper[node][key] == value, f"{PAPER.name}: {node}.{key} = {paper[node][key]!r}, paper: {value!r}"


def test_every_value_that_differs_from_the_paper_is_named_in_the_head_comment_of_maglev_yaml():
    head = []
    for line in DEFAULT.read_text().splitlines():
        if not line.startswith("#"):
            break
        head.append(line)
    head = "\n".join(head)
    paper, default = config.load(PAPER), config.load(DEFAULT)
    differ = sorted({k for n in default for k in default[n] if default[n][k] != paper[n][k]})
    assert differ, "maglev.yaml is the paper's set: then say so and drop this test"
    for key in differ:
        assert key in head, f"maglev.yaml differs from the paper's set in {key!r} but its head comment does not say so"


def test_parse_and_apply_overrides():
    over = config.parse_overrides(["controller.kp=4000", "estimator.observer_poles=[-1, -2, -3]",
                                   "controller.law=mfc_v", "sensor.notch_enabled=false"])
    assert over == {"controller.kp": "4000", "estimator.observer_poles": "[-1, -2, -3]",
                    "controller.law": "mfc_v", "sensor.notch_enabled": "false"}
    base = config.load()
    cfg = config.apply_overrides(base, over)
    assert cfg["controller"]["kp"] == 4000 and cfg["controller"]["law"] == "mfc_v"
    assert cfg["estimator"]["observer_poles"] == [-1, -2, -3] and cfg["sensor"]["notch_enabled"] is False
    assert base["controller"]["kp"] == 5000.0, "the loaded configuration is not changed"
    assert config.load(cfg) == cfg and config.load(cfg) is not cfg


@pytest.mark.parametrize("item,names", [
    ("controller.kp", ["controller.kp", "NODE.PARAM=VALUE"]),
    ("kp=4000", ["kp=4000", "NODE.PARAM=VALUE"]),
    ("controller.kp=", ["controller.kp", "not a YAML scalar"]),
    ("controller.kp={a: 1}", ["controller.kp", "not a YAML scalar"]),
    ("controller.kp=[1, 2", ["controller.kp", "not a YAML scalar"]),
    ("nobody.kp=1", ["'nobody'", "controller"]),
    ("controller.kpp=1", ["controller.kpp", "'kpp'", "kd"]),
    ("controller.kp=fast", ["controller.kp", "a number", "a string"]),
    ("sensor.notch_enabled=1", ["notch_enabled", "a boolean"]),
])
def test_a_bad_set_is_one_line(item, names, capsys, monkeypatch, tmp_path):
    monkeypatch.delenv("MAGLEV_DEBUG", raising=False)
    for target in (["--experiment", "vertical"], ["table3"]):  # both refuse before they run anything
        rc = cli.main(["sim", *target, "--set", item])
        lines = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(lines) == 1, lines
        assert lines[0].startswith("maglev") and ": error: --set " in lines[0], lines[0]
        for n in names:
            assert n in lines[0], f"{n!r} not in: {lines[0]}"
    with pytest.raises(ConfigError):
        config.apply_overrides(config.load(), config.parse_overrides([item]))


@pytest.mark.parametrize("item,names", [
    ("controller.predict_horizon=0.5", ["predict_horizon = 0.5 is outside", "controller node refuses it"]),
    ("controller.law=foo", ["law must be one of", "mfc_v"]),
    ("controller.kp=-5", ["kp = -5.0 is outside"]),
])
def test_sim_refuses_a_set_the_node_refuses_with_its_reason(item, names, capsys, monkeypatch):
    """The node's own declared range and choices (its PARAMS' Param.check), before anything runs."""
    from maglev_control.nodes import controller_node
    monkeypatch.delenv("MAGLEV_DEBUG", raising=False)
    name, _, value = item.partition("=")
    spec = {p.name: p for p in controller_node.PARAMS}[name.split(".", 1)[1]]
    typed = yaml.safe_load(value)
    assert spec.check(float(typed) if isinstance(typed, int) else typed) is not None, "the node refuses it too"
    for target in (["--experiment", "vertical"], ["table3"]):
        rc = cli.main(["sim", *target, "--set", item])
        lines = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(lines) == 1, lines
        for n in names:
            assert n in lines[0], f"{n!r} not in: {lines[0]}"


def test_sim_set_changes_the_run_as_a_parameters_file_does(tmp_path, capsys):
    scenario = tmp_path / "short.yaml"
    scenario.write_text(yaml.safe_dump(SHORT))
    data = yaml.safe_load(DEFAULT.read_text())
    data["/maglev/controller"]["ros__parameters"]["kd"] = 150.0
    params = tmp_path / "kd150.yaml"
    params.write_text(yaml.safe_dump(data))

    def run(*extra):
        assert cli.main(["sim", "--experiment", str(scenario), "--law", "mbc", "--block", "32", "--json",
                         *extra]) == 0
        out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        return {k: v for k, v in out.items() if k != "wall_seconds"}

    plain, by_set, by_file = run(), run("--set", "controller.kd=150"), run("--params", str(params))
    assert by_set == by_file
    assert by_set != plain
    assert run("--params", str(params), "--set", "controller.kd=195") == plain
