"""How many late blocks the closed loop tolerates at a block size M: the real-time failure, in-process and exact.

    .venv/bin/python bench/bench_late_blocks.py [--blocks 32,64,96] [--late 0,0.001,0.005,0.02,0.05]
                                               [--law mbc] [--seeds 3] [--seconds 6] [--smoke]

In real time the plate steps a block every M / f_s with the newest currents it has; when the graph's answer
to the last block comes late, it steps on the currents before them (maglev_plant_sim.stepper). Here the
in-process loop (``ClosedLoop.step``: the five stages in the graph's order, from maglev.yaml) does the same on
purpose: before each step, with probability p (a seeded draw), the plate and the estimator get the previous
step's command instead of the newest. The default lift-off reaches 2 mm after ``liftoff_time``; the worst
|gap - 2 mm| over the rest of the run is printed per M, p and seed. The real-time benches measure p on this
machine (plate_sim's ``miss_ratio``; bench_realtime_hold.py); this one says which p a rate survives, with no
machine in it. The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from maglev_bringup import config as configuration
from maglev_bringup.offline.simulation import ClosedLoop
from maglev_control.liftoff import LiftOff

NODES = ("plate_sim", "sensor", "estimator", "controller", "allocator")
HOVER = 2.0e-3


def worst_error(M: int, p: float, seed: int, seconds: float, law: str) -> float:
    """Worst |gap - 2 mm| (m) after the lift-off, with a fraction p of the steps on the command before."""
    cfg = configuration.load()
    for n in NODES:
        cfg[n]["block_size"] = M
    cfg["controller"]["law"] = law
    loop = ClosedLoop(cfg)
    settle = LiftOff.from_params(cfg["controller"]).duration + 1.0  # the lift-off, and a second to settle
    rng = np.random.default_rng(seed)
    held = (loop.currents, loop.applied)
    worst = 0.0
    for _ in range(int(seconds * loop.stages.fs / M)):
        if rng.random() < p:  # the answer came late: the plate steps on the currents before it
            loop.currents, loop.applied = held
        held = (loop.currents, loop.applied)
        rec = loop.step()
        if rec["t"] > settle:
            worst = max(worst, float(np.max(np.abs(rec["gaps"] - HOVER))))
    return worst


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", default="32,64,96")
    ap.add_argument("--late", default="0,0.001,0.005,0.02,0.05", help="fractions p of late blocks")
    ap.add_argument("--law", default="mbc")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--smoke", action="store_true", help="a few seconds: M = 64, p = 0 and 0.05, one seed, 3.5 s")
    args = ap.parse_args()
    if args.smoke:
        args.blocks, args.late, args.seeds, args.seconds = "64", "0,0.05", 1, 3.5
    table = {}
    for M in (int(b) for b in args.blocks.split(",")):
        for p in (float(x) for x in args.late.split(",")):
            w = [worst_error(M, p, s, args.seconds, args.law) for s in range(args.seeds)]
            table[f"M={M} p={p:g}"] = [round(x * 1e3, 3) for x in w]
            print(f"[late blocks] {args.law} M = {M:3d} ({32000.0 / M:6.1f} Hz), {100 * p:5.1f} % late: worst "
                  f"|gap - 2 mm| after the lift-off {', '.join(f'{x * 1e3:.3f}' for x in w)} mm "
                  f"({args.seeds} seeds)", flush=True)
    print(json.dumps({"bench": "late_blocks", "law": args.law, "seconds": args.seconds, "worst_mm": table}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
