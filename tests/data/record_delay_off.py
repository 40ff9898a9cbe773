"""Record the trajectories the delay options are compared with when off (tests/data/delay_off.npz).

Recorded at commit aa0f938, before the prediction with the laws' own model (controller.predict_model) and the
gains for the graph's rate: the filtered error e_hat of a short multiplicative-fault hover (fault at 3.0 s, run
to 3.2 s) for each law at M = 32 with the settings maglev.yaml had then (OLD below), every 8th step, and for MBC and
MFC-F at M = 1 with the paper's file, every 256th step. tests/test_delay_compensation.py runs the same with the
options off and asks for the same numbers, bit for bit. Run from the repository root:
``.venv/bin/python tests/data/record_delay_off.py``.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from maglev_bringup import config as configuration
from maglev_bringup.offline.simulation import simulate
from maglev_bringup.scenarios import load

LAWS = ("mbc", "mfc_v", "mfc_F", "mfc_u", "mfc_i")
#: maglev.yaml's values at aa0f938 where they differ from today's (the options off)
OLD = {"controller": {"gamma_v": 1.0, "gamma_F": 1.0, "gamma_u": 1.6e-5, "gamma_i0": 25.0, "predict_horizon": 0.5e-3,
                      "predict_model": False},
       "estimator": {"observer_lowpass_wc": 840.0},
       "allocator": {"w_mbc": [1.0, 1.0, 1.0, 1.0]}}
# the laws' own k_p, k_d came later too: 0 (off, the shared ones)
OLD["controller"].update({name: 0.0 for name in ("kp_mbc", "kd_mbc", "kp_mfc_v", "kd_mfc_v", "kp_mfc_F", "kd_mfc_F",
                                                  "kp_mfc_u", "kd_mfc_u", "kp_mfc_i", "kd_mfc_i")})


def old_default() -> dict:
    """maglev.yaml with the values of aa0f938 (OLD; the allocation's weights and the laws' own gains, which came
    later: off)."""
    cfg = configuration.load()
    for node, values in OLD.items():
        cfg[node].update(values)
    return cfg


def record() -> dict:
    """The trajectories, by name (m32_<law>, m1_<law>)."""
    out = {}
    hover = replace(load("actuator_multiplicative"), duration=3.2)
    for law in LAWS:
        out[f"m32_{law}"] = simulate(hover, law=law, cfg=old_default(), block=32).arrays()["e_hat"][::8]
    paper = configuration.load(configuration.paper_path())
    for law in ("mbc", "mfc_F"):
        out[f"m1_{law}"] = simulate(replace(hover, duration=3.05), law=law, cfg=paper).arrays()["e_hat"][::256]
    return out


if __name__ == "__main__":
    np.savez_compressed(Path(__file__).with_name("delay_off.npz"), **record())
