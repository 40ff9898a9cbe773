"""One experiment in-process, and Table 3: its 25 cells (five experiments by five laws) in worker processes.

:func:`simulate_run` is the one way to run a named experiment in-process: load the scenario and
the parameters file, simulate, evaluate (and keep the run's arrays for figures and reports).
``maglev sim`` runs one; :func:`run_table3` runs the cells of Table 3 with it.
"""
from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

from maglev_control.laws import LAWS

from .. import config as configuration
from ..results.metrics import RunMetrics, evaluate_log
from ..results.runs import differentiator_delay, run_from_log
from ..scenarios import TABLE3_EXPERIMENTS, Scenario, load
from .simulation import simulate


@dataclass
class SimRun:
    """One in-process run of a named experiment."""

    scenario: Scenario
    law: str
    metrics: RunMetrics
    run: dict | None = None  #: the run's arrays (results.runs), when kept


def simulate_run(experiment: str, law: str | None = None, config=None, fs: float | None = None,
                 block: int | None = None, seed: int | None = None, progress=None, keep_run: bool = False) -> SimRun:
    """Load the scenario `experiment` (a name or a YAML path) and the parameters file `config`, simulate, evaluate.

    law: None is the file's controller law. fs (Hz), block (M), seed override the file.
    progress(t, duration): called now and then. keep_run: also keep the run's arrays.
    """
    scenario = load(experiment)
    cfg = configuration.load(config)
    law = law or cfg["controller"].get("law", "mbc")
    log = simulate(scenario, law=law, cfg=cfg, fs=fs, block=block, seed=seed, progress=progress)
    run = run_from_log(log, scenario, law, differentiator_delay(cfg, fs)) if keep_run else None
    return SimRun(scenario, law, evaluate_log(log, scenario), run)


def _cell(args: tuple) -> tuple:
    """(experiment, law, metrics dict, run or None) of one cell; top-level so worker processes can run it."""
    experiment, law, fs, block, seed, config, keep_run = args
    r = simulate_run(experiment, law, config, fs, block, seed, keep_run=keep_run)
    return experiment, law, r.metrics.to_dict(), r.run


def table3_cells(fs=None, block=None, seed=None, config=None) -> list[tuple]:
    """The cells of Table 3: (experiment, law, fs, block, seed, config) for each experiment and law."""
    return [(e, law, fs, block, seed, config) for e in TABLE3_EXPERIMENTS for law in LAWS]


def run_table3(fs=None, block=None, seed=None, config=None, jobs=None, progress=None, runs=None) -> dict:
    """{experiment: {law: metrics dict}} of the cells of Table 3, `jobs` worker processes (default 2).

    progress(done, total) after each cell; a dict `runs` also receives {experiment: {law: run}} (for figures).
    """
    cells = [(*cell, runs is not None) for cell in table3_cells(fs, block, seed, config)]
    results: dict = {}
    with ProcessPoolExecutor(max_workers=jobs or min(2, os.cpu_count() or 1)) as pool:
        for i, (e, law, m, run) in enumerate(pool.map(_cell, cells)):
            results.setdefault(e, {})[law] = m
            if runs is not None:
                runs.setdefault(e, {})[law] = run
            if progress:
                progress(i + 1, len(cells))
    return results
