"""`maglev sweep` (issue 11): specs, one point's run and row, the table with resume, a real LocalCluster.

Fast tests: a tiny grid (4 points of 0.5 s at M = 32, two of them an impossible design) runs serially and on
a real LocalCluster of two worker processes, and the two tables are the same. The separate
`dask scheduler` / `dask worker` processes and Ctrl-C are in test_sweep_cluster.py.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from maglev_bringup import cli, config, scenarios
from maglev_bringup.errors import SweepError
from maglev_bringup.offline import simulation
from maglev_bringup.results import metrics
from maglev_bringup.sweep import claims, figures, realisability, spec as specs
from maglev_bringup.sweep.points import SafetyRoutine, make_points, run_point
from maglev_bringup.sweep.table import RESULT_COLUMNS, Table, read

FIXTURES = Path(__file__).parent / "fixtures"
TINY = FIXTURES / "sweep_tiny.yaml"


def run_cli(capsys, *argv):
    """(exit status, stdout, stderr) of `maglev *argv` in this process."""
    code = cli.main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def without_wall(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


# ---------------------------------------------------------------- specs


def test_shipped_specs_have_the_papers_grids():
    fig4 = specs.load("fig4")
    points = make_points(fig4, block=32)
    assert len(points) == 70 and len({p.config_hash for p in points}) == 70
    alphas = sorted({p.cfg["estimator"]["alpha"] for p in points})
    wcs = sorted({p.cfg["estimator"]["wc"] for p in points})
    assert alphas == [2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
    assert wcs == [540.0 + 100.0 * i for i in range(10)]
    assert all(p.cfg["estimator"]["beta"] == p.cfg["estimator"]["alpha"] for p in points)
    assert all(p.law == "mfc_v" and p.cfg["controller"]["kp"] == 5000.0 and p.cfg["controller"]["kd"] == 195.0
               for p in points)
    assert all(p.cfg[n]["block_size"] == 32 for p in points for n in p.cfg)  # --block reaches every stage
    assert fig4.columns() == ["estimator.alpha", "estimator.wc", "estimator.beta"]
    # fig6 is the same grid: the same points, so one table serves both
    assert [p.config_hash for p in make_points(specs.load("fig6"), block=32)] == [p.config_hash for p in points]
    assert {p.block for p in make_points(fig4)} == {1}  # the paper's rate by default
    fig7 = make_points(specs.load("fig7"))
    assert any(p.values == {"controller.kp": 5000.0, "controller.kd": 195.0} for p in fig7)
    fig8 = specs.load("fig8")
    assert fig8.columns()[-1] == "controller.law"
    by_law = {}
    for p in make_points(fig8):
        by_law.setdefault(p.law, []).append(p)
    assert sorted(by_law) == ["mfc_F", "mfc_i", "mfc_u", "mfc_v"]
    assert 0.5 in [p.cfg["controller"]["gamma_v"] for p in by_law["mfc_v"]]
    assert 0.84 in [p.cfg["controller"]["gamma_F"] for p in by_law["mfc_F"]]
    assert {1.4e-5, 1.6e-5} <= {p.cfg["controller"]["gamma_u"] for p in by_law["mfc_u"]}
    assert 40.0 in [p.cfg["controller"]["gamma_i0"] for p in by_law["mfc_i"]]


def test_ranges_and_ties():
    assert specs.values("x", {"from": 540, "to": 1440, "step": 100}) == list(range(540, 1441, 100))
    assert specs.values("x", {"from": 0.4, "to": 1.6, "step": 0.1})[2] == 0.6  # no 0.6000000000000001
    assert len(specs.values("x", {"from": 0.4, "to": 1.6, "step": 0.1})) == 13
    assert specs.values("x", {"from": 1, "to": 100, "num": 3, "scale": "log"}) == [1.0, 10.0, 100.0]
    assert specs.values("x", {"from": 0, "to": 1, "num": 5}) == [0.0, 0.25, 0.5, 0.75, 1.0]
    s = specs.parse({"name": "t", "grid": {"estimator.alpha": [3, 4]}, "same": {"estimator.beta": "estimator.alpha"},
                     "set": {"controller.kp": 4000}, "block": 8})
    pts = make_points(s)
    assert [(p.cfg["estimator"]["alpha"], p.cfg["estimator"]["beta"]) for p in pts] == [(3.0, 3.0), (4.0, 4.0)]
    assert all(isinstance(p.cfg["controller"]["kp"], float) for p in pts)  # as a node converts an integer
    assert {p.block for p in pts} == {8}


@pytest.mark.parametrize("data, message", [
    ({"name": "t"}, "needs exactly one of grid"),
    ({"name": "t", "grid": {"alpha": [1]}}, "parameter names are node.name"),
    ({"name": "t", "grid": {"estimator.alpha": {"from": 1, "to": 2}}}, "exactly one of step or num"),
    ({"name": "t", "grid": {"estimator.alpha": []}}, "empty"),
    ({"name": "t", "grid": {"estimator.alpha": [1]}, "colour": 1}, "unknown key colour"),
    ({"name": "t", "grid": {"estimator.alpha": [1]}, "block": 0}, "block must be"),
    ({"name": "t", "grid": {"estimator.alpha": [1]}, "same": {"estimator.beta": "estimator.wc"}}, "not a swept"),
])
def test_bad_specs_are_refused_with_the_reason(data, message):
    with pytest.raises(SweepError, match=message):
        specs.parse(data, "bad.yaml")


@pytest.mark.parametrize("grid, message", [
    ({"estimator.alpah": [4]}, "unknown parameter 'estimator.alpah'; did you mean estimator.alpha"),
    ({"launcher.mode": ["lockstep"]}, "unknown node 'launcher'"),
    ({"controller.law": ["pid"]}, "unknown law 'pid'"),
])
def test_unknown_names_and_laws_are_user_errors(tmp_path, capsys, grid, message):
    f = tmp_path / "s.yaml"
    f.write_text(json.dumps({"name": "t", "grid": grid, "scenario": str(FIXTURES / "sweep_short.yaml")}))
    code, out, err = run_cli(capsys, "sweep", "--spec", str(f), "--out", str(tmp_path / "o"), "--serial")
    assert code == 2 and out == ""
    assert err.startswith("maglev: error: ") and message in err and len(err.strip().splitlines()) == 1
    code, _, err = run_cli(capsys, "sweep", "fig9")
    assert code == 2 and "unknown sweep 'fig9'" in err


# ---------------------------------------------------------------- the abort rule


class _Log:
    def __init__(self):
        self.t, self.e_hat, self.law = [], [], []


def _feed(routine, log, t, e, law="mfc_v"):
    log.t.append(t)
    log.e_hat.append(np.full(3, e))
    log.law.append(law)
    return routine(t, log)


def test_safety_routine_reasons():
    rule = specs.Stabilised(at=1.0, window=0.5, max_error=100e-6)
    r, log = SafetyRoutine("mfc_v", rule), _Log()
    assert _feed(r, log, 0.6, 150e-6) == ""
    assert "not stabilised after the lift-off" in _feed(r, log, 1.02, 1e-6)  # 0.6 s was in the window
    r, log = SafetyRoutine("mfc_v", rule), _Log()
    assert _feed(r, log, 0.4, 500e-6) == ""  # before the window: the lift-off may err
    assert _feed(r, log, 1.0, 10e-6) == ""
    assert "plate lost" in _feed(r, log, 1.5, 2e-3)
    r, log = SafetyRoutine("mfc_v", rule), _Log()
    assert "the fallback mbc took over" in _feed(r, log, 0.1, 0.0, law="mbc")
    r, log = SafetyRoutine("mfc_v", rule), _Log()
    assert "landed" in _feed(r, log, 0.1, 0.0, law="land")
    r, log = SafetyRoutine("mfc_v", rule), _Log()
    assert "non-finite" in _feed(r, log, 0.1, math.nan)
    r, log = SafetyRoutine("mbc", rule, switches=((0.2, "mfc_v"),)), _Log()  # a scenario's own switch is no handover
    assert _feed(r, log, 0.1, 0.0, law="mbc") == "" and _feed(r, log, 0.3, 0.0, law="mfc_v") == ""
    assert "the fallback mbc" not in _feed(r, log, 0.4, 0.0, law="land")


def test_a_parameter_the_scenario_sets_cannot_be_swept():
    with pytest.raises(SweepError, match="sets controller.gamma_i0 itself"):
        make_points(specs.parse({"name": "t", "scenario": "switching", "grid": {"controller.gamma_i0": [20, 30]}}))


# ---------------------------------------------------------------- the modelled hardware (Fig. 6)


def test_unrealisable_model():
    paper = realisability.assess(4, 4, 840)
    assert paper.n_s == 261 and paper.direct_share == pytest.approx(0.497)  # the paper's one figure
    assert realisability.direct_limit() == 527  # 262 / 0.497 samples of window
    corner = realisability.assess(8, 8, 540)  # the paper's example of an unrealisable design
    assert corner.n_s == 754 and not corner.direct_ok
    grid = [realisability.assess(a, a, wc) for a in range(2, 9) for wc in range(540, 1441, 100)]
    assert sum(not x.direct_ok for x in grid) == 6
    assert all(x.recursive_ok and x.recursive_share < 0.25 for x in grid)  # every point realisable


# ---------------------------------------------------------------- runs, tables, resume


@pytest.fixture(scope="module")
def serial_table(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    code = cli.main(["sweep", "--spec", str(TINY), "--out", str(out), "--serial", "--json"])
    assert code == 0
    return out


def test_tiny_grid_serial_rows(serial_table):
    rows = read(serial_table / "points.csv")
    with (serial_table / "points.csv").open() as f:
        header = next(csv.reader(f))
    assert header == ["estimator.alpha", "estimator.wc", "estimator.beta", *RESULT_COLUMNS]
    assert [(r["estimator.alpha"], r["estimator.wc"]) for r in rows] == \
        [("4.0", "840.0"), ("4.0", "-5.0"), ("5.0", "840.0"), ("5.0", "-5.0")]  # the spec's order
    ok = [r for r in rows if r["estimator.wc"] == "840.0"]
    bad = [r for r in rows if r["estimator.wc"] == "-5.0"]
    assert all(r["stable"] == "true" and r["reason"] == "" for r in ok)
    assert [r["n_samples"] for r in ok] == ["261", "317"]
    assert all(0 < float(r["rms_um_1"]) < 50 and 0 < float(r["max_current_A"]) <= 8 for r in ok)
    for r in bad:  # the failing point has its row and its reason; the others completed
        assert r["stable"] == "false" and r["reason"] == "invalid: wc must be > 0, got -5.0"
        assert r["rms_um_1"] == "" and r["n_samples"] == ""
    assert len({r["config_hash"] for r in rows}) == 4
    report = (serial_table / "report.md").read_text()
    assert "invalid parameter | 2" in report
    assert (serial_table / "sweep.yaml").read_text() == TINY.read_text()


def test_local_cluster_gives_the_serial_table(serial_table, tmp_path, capsys):
    code, out, err = run_cli(capsys, "sweep", "--spec", str(TINY), "--out", str(tmp_path), "--workers", "2",
                             "--json")
    assert code == 0, err
    answer = json.loads(out.strip().splitlines()[-1])
    assert answer["sweep"] == "tiny" and answer["points"] == 4 and answer["stable"] == 2
    assert answer["table"] == str(tmp_path / "points.csv") and answer["failed"] == 0
    assert set(answer) >= {"sweep", "points", "stable", "table", "figures", "seconds"}
    assert "LocalCluster (2 worker processes)" in err
    assert without_wall(read(tmp_path / "points.csv")) == without_wall(read(serial_table / "points.csv"))


def test_resume_runs_only_the_missing_points(serial_table, tmp_path, capsys):
    table = tmp_path / "points.csv"
    lines = (serial_table / "points.csv").read_text().splitlines(keepends=True)
    kept = lines[:3]  # header and the first two points
    table.write_text("".join(kept) + lines[3][:25])  # and a torn line, as a kill in mid-write leaves it
    code, out, err = run_cli(capsys, "sweep", "--spec", str(TINY), "--out", str(tmp_path), "--serial", "--json")
    assert code == 0, err
    assert "2 already in" in err and "2 to run" in err
    rows = read(table)
    assert without_wall(rows) == without_wall(read(serial_table / "points.csv"))
    old = {r["config_hash"]: r["wall_s"] for r in read(serial_table / "points.csv")}
    assert [r["wall_s"] for r in rows[:2]] == [old[r["config_hash"]] for r in rows[:2]]  # not run again
    code, out, err = run_cli(capsys, "sweep", "--spec", str(TINY), "--out", str(tmp_path), "--serial", "--json")
    assert code == 0 and "0 to run" in err and json.loads(out.splitlines()[-1])["points"] == 4
    assert read(table) == rows


def test_a_point_is_the_simulators_run_with_its_parameters():
    point = make_points(specs.load(str(TINY)))[2]  # alpha = beta = 5, omega_c = 840 rad/s
    row = run_point(point)
    cfg = config.load()
    cfg["estimator"].update(alpha=5.0, beta=5.0, wc=840.0)
    sc = scenarios.load(str(FIXTURES / "sweep_short.yaml"))
    log = simulation.simulate(sc, law="mfc_v", cfg=cfg, block=32)
    m = metrics.evaluate_log(log, sc)
    assert [row["rms_um_1"], row["rms_um_2"], row["rms_um_3"]] == m.rms_um  # bit for bit
    assert row["stable"] == m.stable and row["max_abs_um"] == max(m.max_abs_um)
    assert row["max_current_A"] == float(np.max(log.arrays()["currents"]))


def test_a_table_of_another_sweep_is_refused(serial_table, tmp_path, capsys):
    (tmp_path / "points.csv").write_text("controller.kp,stable\n5000,true\n")
    code, out, err = run_cli(capsys, "sweep", "--spec", str(TINY), "--out", str(tmp_path), "--serial")
    assert code == 2 and "holds another sweep" in err


def test_a_ctrl_c_as_soon_as_a_row_is_on_disk_keeps_it_through_the_rewrite(tmp_path):
    """The sweep's Ctrl-C test sent SIGINT once points.csv showed its first row; the KeyboardInterrupt came right
    after the flush, before the row was kept in memory, and close(order) rewrote the file without it."""
    cols = ["controller.kp"]
    with Table(tmp_path, cols) as t:
        def interrupted():
            raise KeyboardInterrupt
        t._file.flush = interrupted  # the signal, delivered at the first bytecode after the line is on disk
        with pytest.raises(KeyboardInterrupt):
            t.append({"controller.kp": 5000.0, "stable": True, "config_hash": "abc"})
        del t._file.flush  # the file's own again (close flushes)
        t.close(["abc"])
    assert [r["config_hash"] for r in read(tmp_path / "points.csv")] == ["abc"]


def test_table_cells():
    t = Table("/nonexistent", ["controller.kp"])
    assert t.columns == ["controller.kp", *RESULT_COLUMNS]
    from maglev_bringup.sweep.table import format_row
    cells = format_row({"controller.kp": 5000.0, "stable": True, "reason": "", "rms_um_1": 1.234567891,
                        "max_current_A": math.nan, "wall_s": 1.23456, "n_samples": 261}, t.columns)
    assert cells["controller.kp"] == "5000.0" and cells["stable"] == "true" and cells["rms_um_1"] == "1.23457"
    assert cells["max_current_A"] == "" and cells["wall_s"] == "1.235" and cells["n_samples"] == "261"


# ---------------------------------------------------------------- figures and claims on a made-up table


def _grid_rows():
    rows = []
    for a in range(2, 9):
        for wc in range(540, 1441, 100):
            score = 1.0 + abs(a - 4) + abs(wc - 840) / 300 + (20.0 if a <= 3 else 0.0)
            ok = not (a == 8 and wc == 540)
            rows.append({"estimator.alpha": f"{float(a)}", "estimator.wc": f"{float(wc)}",
                         "estimator.beta": f"{float(a)}", "stable": "true" if ok else "false",
                         "reason": "" if ok else "plate lost: |e_hat| = 1.6 mm > 1.5 mm at t = 2.7 s",
                         **{f"rms_um_{k}": f"{score * (1 + 0.1 * k):.6g}" if ok else "" for k in (1, 2, 3)},
                         "max_current_A": "5.1", "config_hash": f"{a}{wc}"})
    return rows


def test_figures_and_claims_from_a_table(tmp_path):
    rows = _grid_rows()[:-3]  # a partial table draws too
    results = figures.write_figures(rows, ["fig4", "fig6", "fig7"], tmp_path)
    assert [r.name for r in results] == ["fig4_rms.png", "fig6_stability.png", "fig7_kp_kd.png"]
    assert results[0].path.stat().st_size > 10_000 and results[1].path.stat().st_size > 10_000
    assert results[2].path is None and "controller.kp" in results[2].missing
    assert "6 unrealisable" in results[1].caption and "0 unrealisable" in results[1].caption
    verdicts = {c.key: v for c, v in claims.evaluate(_grid_rows())}
    assert verdicts["alpha_low"].status == claims.AGREES
    assert verdicts["best_design"].status == claims.AGREES and "rank 1 of" in verdicts["best_design"].detail
    assert verdicts["unrealisable"].status == claims.AGREES
    assert verdicts["kp_kd"].status == claims.NOT_IN_SWEEP


def test_fig8_claims_from_a_table(tmp_path):
    rows = []
    for law, col, values, best, unstable in (
            ("mfc_v", "controller.gamma_v", [0.5, 0.6, 0.8, 1.0], 0.6, 0.5),
            ("mfc_F", "controller.gamma_F", [0.84, 1.0, 1.2], 1.2, None),
            ("mfc_u", "controller.gamma_u", [1.4e-5, 1.6e-5], 1.4e-5, None),
            ("mfc_i", "controller.gamma_i0", [20.0, 40.0, 60.0], 20.0, None)):
        for v in values:
            ok = v != unstable
            s = 1.0 if v == best else 2.0
            rows.append({"controller.law": law, col: repr(v), "stable": "true" if ok else "false", "reason": "",
                         **{f"rms_um_{k}": f"{s}" if ok else "" for k in (1, 2, 3)}, "config_hash": f"{law}{v}"})
    for r in rows:  # a table has every column in every row
        for col in ("controller.gamma_v", "controller.gamma_F", "controller.gamma_u", "controller.gamma_i0"):
            r.setdefault(col, "1.0")
    (result,) = figures.write_figures(rows, ["fig8"], tmp_path)
    assert result.path is not None and result.path.stat().st_size > 10_000
    v = {c.key: v for c, v in claims.evaluate(rows)}
    assert v["gamma_v"].status == claims.AGREES
    assert v["gamma_F"].status == claims.PARTLY  # 1.0 stable, but 0.84 is stable here too
    assert v["gamma_u"].status == claims.AGREES
    assert v["gamma_i0"].status == claims.DISAGREES and "lowest at 20" in v["gamma_i0"].detail
