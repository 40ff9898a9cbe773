"""Figures (Figs. 11-15, currents) and the report of `maglev analyze --out` / `maglev sim table3 --out`.

The runs are the shipped scenarios shortened (lift-off in 0.4 s, fault 0.2 s
later, 0.6 s after it), simulated in-process once per module: about 15 s on
two cores, the whole file well under a minute.
"""
from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import re
import shutil
import subprocess
import tempfile

import numpy as np
import pytest

from maglev_bringup import cli
from maglev_bringup import config as configuration
from maglev_bringup.errors import FigureMissing
from maglev_bringup.offline import table3
from maglev_bringup.results import figures
from maglev_bringup.results import runs as analysis
from maglev_bringup.results.report import write_report
from maglev_bringup.results.tables import PAPER_TABLE3
from maglev_bringup.scenarios import load
from maglev_bringup.offline.simulation import simulate
from maglev_control.laws import LAWS
from maglev_msgs_py import contract

PAPER = configuration.load(configuration.paper_path())  # the paper's set: its gains and M = 1

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
ALL_FIGURES = [name for name, _, _ in figures.FIGURES]


def short(name: str, lift: float = 0.4, hold: float = 0.2, after: float = 0.6):
    """The shipped scenario with a lift-off of `lift` s; a fault `hold` s after it, the run ending `after` s later."""
    s = load(name)
    shift = 2.0 - lift
    segs = tuple(tuple((0.0, lift, x) if t0 == 0 else (t0 - shift, d, x) for (t0, d, x) in ch) for ch in s.segments)
    if s.faults:
        tf = lift + hold
        return dataclasses.replace(s, segments=segs, faults=tuple(dataclasses.replace(f, t=tf) for f in s.faults),
                                   duration=tf + after, evaluation=(tf, tf + after))
    return dataclasses.replace(s, segments=segs, duration=s.duration - shift,
                               evaluation=(s.evaluation[0] - shift, s.evaluation[1] - shift))


CELLS = [("vertical", "mfc_v"), ("tilt", "mfc_F"), *[("actuator_additive", law) for law in LAWS],
         ("sensor_step", "mbc"), ("sensor_step", "mfc_v")]


@pytest.fixture(scope="module")
def runs():
    out = []
    for experiment, law in CELLS:
        scenario = short(experiment)
        out.append(analysis.run_from_log(simulate(scenario, law=law, cfg=PAPER), scenario, law))
    switching = load("switching")  # the live switching run, whole (6 s)
    out.append(analysis.run_from_log(simulate(switching, law="mbc", cfg=PAPER), switching, "mbc"))
    return out


def assert_png(path, min_w=600, min_h=300):
    import matplotlib.image as mpimg
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, path
    img = mpimg.imread(path)
    assert img.shape[0] >= min_h and img.shape[1] >= min_w, (path, img.shape)
    assert float(np.std(img[..., :3])) > 0.01, f"{path} is blank"


def test_run_dicts_hold_what_the_figures_need(runs):
    for run in runs:
        for key in ("t", "y", "y_hat", "y_r", "e_hat", "f_hat", "currents", "saturated", "law"):
            assert key in run, key
        assert run["y"].shape == run["y_r"].shape == (run["t"].size, 3)
        assert run["info"]["experiment"] in figures.EXPERIMENTS and run["info"]["law"] in LAWS
    assert runs[0]["delay"] == pytest.approx(analysis.differentiator_delay(), rel=1e-12)
    assert 1e-3 < runs[0]["delay"] < 20e-3  # T/2 of the (alpha = beta = 4, wc = 840 rad/s) differentiator, s


def test_group_runs_takes_a_list_a_law_map_or_the_nested_map(runs):
    g = figures.group_runs(runs)
    assert list(g) == ["vertical", "tilt", "actuator_additive", "sensor_step", "switching"]
    assert list(g["actuator_additive"]) == list(LAWS)
    assert figures.group_runs(g) == g
    assert figures.group_runs({"mbc": g["sensor_step"]["mbc"]}) == {"sensor_step": {"mbc": g["sensor_step"]["mbc"]}}


def test_delay_compensation_puts_the_measurement_on_the_reference(runs):
    """y runs ahead of y_r by delta (the law tracks y_hat = y delayed); y(t - delta) lies on y_r."""
    run = figures.group_runs(runs)["vertical"]["mfc_v"]
    w = figures._window(run, *run["info"]["evaluation"])
    e = run["y"] - run["y_r"]
    e_bar = figures.delay_compensated(run) - run["y_r"]
    e_wrong = figures.delay_compensated(run, -run["delay"]) - run["y_r"]  # the other direction
    rms = lambda x: np.sqrt(np.mean(x[w] ** 2, axis=0))  # noqa: E731
    assert np.all(rms(e) > 10e-6)  # the lead: tens of um on the 0.5 s transitions
    assert np.all(rms(e_bar) < rms(e) / 5)
    assert np.all(rms(e_wrong) > 1.5 * rms(e))
    assert np.all(rms(e_bar) < 3 * rms(run["e_hat"]) + 1e-6)  # like e_hat, up to noise


def test_axes_are_in_mm_um_and_seconds(runs):
    g = figures.group_runs(runs)
    fig, caption = figures.fig11_tracking(g)
    top = fig.axes[0]
    assert "mm" in top.get_ylabel() and "s" in fig.axes[-1].get_xlabel()
    y_mm = np.concatenate([line.get_ydata() for line in top.lines])
    assert 1.9 < y_mm.min() and y_mm.max() < 5.1  # 2 -> 5 mm, in mm
    errs = [ax for ax in fig.axes if "µm" in ax.get_ylabel()]
    assert len(errs) == 3
    e_um = np.concatenate([line.get_ydata() for line in errs[0].lines])
    assert 10 < np.abs(e_um).max() < 500  # tens of um, in um
    assert "δ = " in caption and "y_k(t − δ)" in caption
    fig, _ = figures.currents_saturation(g)
    i = np.concatenate([line.get_ydata() for ax in fig.axes for line in ax.lines if line.get_label().startswith("$i")])
    assert 0 <= i.min() and 1.0 < i.max() <= 8.0 + 1e-9  # A
    fig, _ = figures.fig14_disturbance(g)
    f = np.concatenate([line.get_ydata() for line in fig.axes[0].lines
                        if line.get_label() in figures.LAW_LABELS.values()])
    assert 2 < np.nanmedian(f) < 20  # m/s^2, about g minus what the magnets' model already covers
    labels = [line.get_label() for line in fig.axes[0].lines[:5]]
    assert [label.split(" (not")[0] for label in labels] == [figures.LAW_LABELS[law] for law in LAWS]


def test_an_unstable_law_is_named_and_does_not_flatten_the_others(runs):
    g = figures.group_runs(runs)
    row = g["actuator_additive"]
    unstable = [law for law, run in row.items() if not analysis.metrics_of(run).stable]
    assert "mfc_i" in unstable and "mbc" not in unstable  # mfc_i loses the plate (as in `maglev sim table3`)
    fig, caption = figures.fig13_faults(g)
    ax = fig.axes[0]
    lo, hi = ax.get_ylim()
    shown = {law: row[law]["e_hat"][row[law]["t"] >= row[law]["info"]["fault_time"] - 0.05, 0] * 1e6 for law in row}
    assert np.abs(shown["mfc_i"]).max() > max(abs(lo), abs(hi))  # off scale
    stable = np.concatenate([e for law, e in shown.items() if law not in unstable])
    assert lo <= stable.min() and stable.max() <= hi and hi - lo < 1.3 * np.ptp(stable)  # in view, filling it
    assert "MFC i (21) (not stable)" in [line.get_label() for line in ax.lines]
    assert "Not stable" in caption and "actuator_additive/mfc_i" in caption


def test_report_holds_the_table_and_every_figure(runs, tmp_path):
    out = tmp_path / "report"
    path = write_report(runs, out)
    assert path == out / "report.html"
    md, page = (out / "report.md").read_text(), path.read_text()
    for name in ALL_FIGURES:
        assert_png(out / name)
        assert f"]({name})" in md, name
        assert f'src="{name}"' in page, name
    table = analysis.metrics_of(figures.group_runs(runs)["actuator_additive"]["mfc_v"]).rms_um
    assert "RMS of e_hat in um: simulated (paper)" in md
    assert f"{table[0]:9.1f} ( 20.1)" in md  # simulated (stable) beside the paper's value
    cell = re.search(r'<td class="cell ([\w-]+)" data-experiment="actuator_additive" data-law="mfc_v" '
                     r'title="([^"]*)">(.*?)</td>', page)
    assert cell and cell.group(1) == "verdict-stable" and cell.group(2) == "stable"
    assert f'<span class="k">y1</span> {table[0]:.1f} <span class="paper">(20.1)</span>' in cell.group(3)
    assert re.search(r'<td class="cell not-run" data-experiment="vertical" data-law="mbc" '
                     r'title="not among the runs">', page)
    for text in (md, page):
        assert "Multiplicative fault" not in text.split("Runs")[0]  # not run: no row
        assert "Not among the runs: actuator_multiplicative" in text  # Fig. 13 names it
        assert "Missing figures" not in text
        assert "Fig. 13 of the paper" in text  # the caption says what the paper's figure shows
    assert "nan" in md.split("```text")[1]  # vertical with mbc was not run: a nan cell, and the legend says so
    assert "not among the runs" in md.split("```text")[1]
    assert page.count('<tr data-experiment=') == len(runs)  # a row per run in the runs table
    assert '<a href="#fig13_faults">' in page and 'id="fig13_faults"' in page
    assert "<script src" not in page and "http" not in page.split("<script>")[1]  # nothing from the network
    assert "</html>" in page


def test_missing_experiments_are_named_and_their_figures_skipped(runs, tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    (out / "fig11_tracking.png").write_bytes(b"an earlier report's figure")
    only = [r for r in runs if r["info"]["experiment"] == "sensor_step"]
    write_report(only, out, embed=True)
    md = (out / "report.md").read_text()
    missing = md.split("## Missing figures")[1]
    assert "'vertical'" in missing and "'tilt'" in missing and "actuator_additive" in missing
    assert "fig11_tracking.png" in missing and "fig12_tilt.png" in missing and "fig14_disturbance.png" in missing
    assert not (out / "fig11_tracking.png").exists()  # the earlier report's figure is gone
    for name in ("fig13_faults.png", "fig15_sensor_fault.png", "currents_saturation.png"):
        assert_png(out / name)
        assert f"]({name})" in md
    page = (out / "report.html").read_text()
    assert page.count('src="data:image/png;base64,') == 3 and 'src="fig' not in page
    assert "Sensor fault y_1" in md and "Vertical movement" not in md
    lift_off = {**only[0], "info": {**only[0]["info"], "experiment": "lift_off"}}  # not a row of Table 3
    page = write_report([lift_off], tmp_path / "e").read_text()
    assert "No experiment of Table 3 among the runs" in page
    assert page.count("<li>") == len(ALL_FIGURES) - 1  # only the currents figure can be drawn
    with pytest.raises(FigureMissing, match="'vertical'"):
        figures.fig11_tracking({})


def _write_bag(path, run, with_estimates=True):
    """A bag as the recorder writes it from a run dict: experiment, commands, currents (and estimates).

    Messages are serialised by rosbags (the reader's typestore), named as convert.values_to_msg names them.
    """
    from maglev_bringup.results import bag
    from maglev_msgs_py import convert
    store = bag.typestore()
    T, Header = store.types["builtin_interfaces/msg/Time"], store.types["std_msgs/msg/Header"]
    JointState, String = store.types["sensor_msgs/msg/JointState"], store.types["std_msgs/msg/String"]

    def joint_state(ns: int, spec: dict, values: dict) -> bytes:
        data = np.concatenate([np.asarray(values[key], dtype=float).reshape(-1) for key in spec])
        msg = JointState(header=Header(stamp=T(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=""),
                         name=list(convert.flat_names(spec)), position=data, velocity=np.zeros(0), effort=np.zeros(0))
        return store.serialize_cdr(msg, "sensor_msgs/msg/JointState")

    w = bag.BagWriter(path)
    w.connect(contract.EXPERIMENT, "std_msgs/msg/String", [bag.profile_qos("latched")])
    topics = [contract.COMMAND, contract.CURRENTS] + ([contract.ESTIMATES] if with_estimates else [])
    for topic in topics:
        w.connect(topic, "sensor_msgs/msg/JointState", [bag.profile_qos("data")])
    w.write(contract.EXPERIMENT, 0, store.serialize_cdr(String(data=json.dumps(run["info"])), "std_msgs/msg/String"))
    for k, t in enumerate(run["t"]):
        ns = int(round(t * 1e9))
        cmd = {"v": np.zeros(3), "h": np.zeros(4), "y_r": run["y_r"][k], "y_hat": run["y_hat"][k],
               "e_hat": run["e_hat"][k], "f_hat": run["f_hat"][k], "law": LAWS.index(run["law"][k]), "fallback": 0}
        w.write(contract.COMMAND, ns, joint_state(ns, contract.command_spec("v"), cmd))
        cur = {key: np.zeros(n) for key, n in contract.CURRENTS_SPEC.items()}
        cur.update(i=run["currents"][k], saturated=run["saturated"][k].astype(float))
        w.write(contract.CURRENTS, ns, joint_state(ns, contract.CURRENTS_SPEC, cur))
        if with_estimates:
            est = {key: np.zeros(n) for key, n in contract.ESTIMATES_SPEC.items()}
            est.update(y=run["y"][k], delay=run["delay"], valid=1.0)
            w.write(contract.ESTIMATES, ns, joint_state(ns, contract.ESTIMATES_SPEC, est))
    w.close()


def _maglev(*argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main(list(argv))
    return rc, out.getvalue(), err.getvalue()


def test_analyze_out_writes_the_report_of_the_bags(runs, tmp_path):
    g = figures.group_runs(runs)
    v, s = g["vertical"]["mfc_v"], g["sensor_step"]["mbc"]
    _write_bag(tmp_path / "vertical", v)
    _write_bag(tmp_path / "old", s, with_estimates=False)  # a bag without the estimator's topic
    loaded = analysis.load_run(tmp_path / "vertical")
    for key in ("y", "y_r", "y_hat", "e_hat", "f_hat", "currents"):
        np.testing.assert_array_equal(loaded[key], v[key], err_msg=key)
    assert loaded["delay"] == v["delay"] and loaded["law"] == list(v["law"])
    old = analysis.load_run(tmp_path / "old")
    assert "y" not in old and "delay" not in old and "currents" in old
    assert analysis.metrics_of(old).rms_um == analysis.metrics_of(s).rms_um

    rc, stdout, _ = _maglev("analyze", str(tmp_path / "vertical"), str(tmp_path / "old"), "--out", str(tmp_path / "o"))
    assert rc == 0
    last = stdout.strip().splitlines()[-1]
    assert last == f"report: {tmp_path / 'o' / 'report.html'}"
    md = (tmp_path / "o" / "report.md").read_text()
    assert "](fig11_tracking.png)" in md and "](fig15_sensor_fault.png)" in md
    assert "fig12_tilt.png`): needs a run of 'tilt'" in md
    assert_png(tmp_path / "o" / "fig11_tracking.png")

    rc, stdout, stderr = _maglev("analyze", str(tmp_path / "old"), "--json", "--out", str(tmp_path / "j"))
    assert rc == 0 and json.loads(stdout)["experiment"] == "sensor_step"  # stdout: the JSON object alone
    assert re.search(r"^report: .*report\.html$", stderr, re.M)


def test_sim_table3_out_writes_the_report_of_its_runs(tmp_path, monkeypatch):
    """The table3 path (process pool returning the runs), on two short cells instead of the 25 full ones."""
    import yaml
    paths = []
    for law in ("mbc", "mfc_v"):
        s = short("sensor_step")
        data = {"name": "sensor_step", "initial_mm": [5.5] * 3, "reference": {"all": [[0.0, 0.4, 2.0]]},
                "faults": [{"kind": "sensor_step", "channel": 1, "value": 0.0002, "t": s.faults[0].t}],
                "duration": s.duration, "evaluation": list(s.evaluation)}
        p = tmp_path / f"sensor_step_{law}.yaml"
        p.write_text(yaml.safe_dump(data))
        paths.append((str(p), law))
    monkeypatch.setattr(table3, "table3_cells", lambda fs=None, block=None, seed=None, config=None:
                        [(p, law, fs, block, seed, config) for p, law in paths])
    rc, stdout, stderr = _maglev("sim", "table3", "--json", "--out", str(tmp_path / "t"), "--jobs", "2")
    assert rc == 0
    assert set(json.loads(stdout)["experiments"]) == {p for p, _ in paths}  # stdout: the JSON object alone
    assert stderr.strip().splitlines()[-1] == f"report: {tmp_path / 't' / 'report.html'}"
    md = (tmp_path / "t" / "report.md").read_text()
    assert "](fig15_sensor_fault.png)" in md and "](fig13_faults.png)" in md
    assert "sensor_step (mbc, mfc_v)" in md
    assert_png(tmp_path / "t" / "fig15_sensor_fault.png")


def _chromium(*args, timeout: float = 120.0) -> subprocess.CompletedProcess:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        why = "chromium is not installed (scripts/test.sh installs Debian's package with apt-get as root)"
        if os.environ.get("CI"):
            pytest.fail(why + "; CI must run the browser test")
        pytest.skip(why)
    with tempfile.TemporaryDirectory() as profile:
        return subprocess.run([exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                               f"--user-data-dir={profile}", *args], capture_output=True, text=True,
                              timeout=timeout, check=True)


@pytest.mark.graph
def test_report_page_in_a_real_browser(runs, tmp_path):
    """Headless Chromium renders the page: a screenshot that shows the coloured table, and the DOM after its script."""
    import matplotlib.image as mpimg
    path = write_report(runs, tmp_path / "page")
    url = path.resolve().as_uri()
    shot = tmp_path / "page" / "screenshot.png"
    _chromium(f"--screenshot={shot}", "--window-size=1400,1100", url)
    assert shot.read_bytes()[:8] == PNG_SIGNATURE
    img = mpimg.imread(shot)[..., :3]
    assert img.shape[:2] == (1100, 1400) and float(np.std(img)) > 0.05, "the screenshot is blank"
    green = np.all(np.abs(img - np.array([0xe3, 0xf4, 0xe1]) / 255) < 0.02, axis=-1)
    assert green.sum() > 2000, "no stable (green) cells of Table 3 in the screenshot"
    dom = _chromium("--dump-dom", url).stdout
    table = figures.group_runs(runs)
    metrics = analysis.metrics_of
    for e in (e for e in table if e in PAPER_TABLE3):
        for law in LAWS:
            cells = re.findall(rf'<td class="cell ([\w-]+)" data-experiment="{e}" data-law="{law}"', dom)
            want = "not-run" if law not in table[e] else \
                "verdict-stable" if metrics(table[e][law]).stable else "verdict-unstable"
            assert cells == [want], (e, law, cells)
    assert re.search(r'<table id="runs" class="sortable" data-ready="1">', dom), "the sorting script did not run"
    assert dom.count("<tr data-experiment=") == len(runs)
