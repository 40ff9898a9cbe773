"""The experiments behind docs/results.md's findings at the paper's rate (M = 1), one command.

    .venv/bin/python bench/findings_paper_rate.py [--jobs 2]

1. The plate's current gain at hover (the input gain of law (20)): by hand from (2), Table 2 and
   Fig. 3's lambda, and by a step of each channel's current on the truth model.
2. The cells of Table 3 that are not stable with the paper's gains at M = 1, rerun with one change each:
   gamma_i0 (the paper's 40 against this plate's physical value), and the notch's quality factor Q
   (the paper gives none; maglev.yaml has 2) or no notch.

Prints one line per run (RMS of e_hat per sensor in um, max |e_hat|, the verdict); the last line is one
JSON object with every run.
"""
from __future__ import annotations

import argparse
import json
import math
from concurrent.futures import ProcessPoolExecutor

from maglev_bringup import config as configuration
from maglev_bringup.results.metrics import evaluate_log
from maglev_bringup.scenarios import load
from maglev_bringup.offline.simulation import simulate
from maglev_common.model import MagnetModel, PlateModel
from maglev_plant_sim.plate import Plate
from maglev_plant_sim.truth import TruthParameters

MFC_I = [f"{e}/mfc_i" for e in ("vertical", "tilt", "actuator_additive", "actuator_multiplicative", "sensor_step")]
MULTIPLICATIVE = [f"actuator_multiplicative/{law}" for law in ("mbc", "mfc_v", "mfc_F", "mfc_u")]
RUNS = ([(c, "paper's gains", {}) for c in MFC_I + MULTIPLICATIVE]
        + [(c, f"gamma_i0 = {g:g}", {"controller": {"gamma_i0": g}}) for g in (23.0, 30.0) for c in MFC_I]
        + [(c, "no notch", {"sensor": {"notch_enabled": False}}) for c in MULTIPLICATIVE]
        + [(c, f"notch Q = {q:g}", {"sensor": {"notch_q": q}}) for q in (3.0, 5.0) for c in MULTIPLICATIVE])


def current_gain() -> dict:
    pm, mm = PlateModel(), MagnetModel()
    hand = pm.rho * 2 * math.sqrt(mm.lam * pm.m * pm.g / 4) / 2e-3  # rho * dF/di at 2 mm, m/(A s^2)
    steps = Plate(TruthParameters(bend_enabled=False, noise_std=0.0, quant=0.0)).current_gains(2e-3).tolist()
    return {"hand_at_2mm": hand, "truth_at_2mm": steps, "gamma_i0_hand": hand * 2.0,
            "paper_gamma_i_at_2mm": 40.0 * 1e-3 / 2e-3}


def run(case):
    cell, label, changes = case
    experiment, law = cell.split("/")
    cfg = {k: dict(v) for k, v in configuration.load().items()}
    for node, values in changes.items():
        cfg[node].update(values)
    scenario = load(experiment)
    m = evaluate_log(simulate(scenario, law=law, cfg=cfg, block=1), scenario)
    return {"cell": cell, "change": label, "rms_um": m.rms_um, "max_abs_um": m.max_abs_um, "stable": m.stable,
            "verdict": m.verdict, "saturation_ms": m.saturation_ms}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    gain = current_gain()
    print(f"[gain] gamma_i at 2 mm: by hand {gain['hand_at_2mm']:.2f} m/(A s^2) "
          f"(gamma_i0 = {gain['gamma_i0_hand']:.1f} with y in mm); truth step test "
          f"{', '.join(f'{g:.2f}' for g in gain['truth_at_2mm'])}; the paper's "
          f"gamma_i0 = 40 gives {gain['paper_gamma_i_at_2mm']:.1f}")
    rows = []
    with ProcessPoolExecutor(args.jobs) as pool:
        for r in pool.map(run, RUNS):
            rows.append(r)
            print(f"[M=1] {r['cell']:32s} {r['change']:15s} RMS {'/'.join(f'{x:.1f}' for x in r['rms_um']):>20s} um, "
                  f"max {max(r['max_abs_um']):7.1f} um, saturated {r['saturation_ms']:5.0f} ms: {r['verdict']}")
    print(json.dumps({"current_gain": gain, "runs": rows}))


if __name__ == "__main__":
    main()
