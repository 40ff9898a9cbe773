"""A plate at the magnets: how long until it hovers again, with the controller's Regain and without it.

    .venv/bin/python bench/bench_regain.py [--block 64] [--late 0.02,0.1,0.2] [--seeds 6] [--seconds 20] [--smoke]

The in-process loop (``ClosedLoop.step``: the five stages in the graph's order, from maglev.yaml) lifts off
with the default lift-off, hovers, and is then put against the magnets (gaps 0, 0.3, 0, 0.4 mm: the tilt
that the real-time recovery soak's unrecovered cycles ended in). From there a fraction p of the steps gets
the command before (the real-time plate's late answers, as bench_late_blocks.py). For each p and seed it
prints the seconds until the plate was within 0.1 mm of 2 mm for 1 s (or "not within" the window), with
``regain_error`` 0 (the law alone) and at its default (liftoff.Regain: no current until the plate rests on its
screws, then a lift-off), and the drops taken. Exact: any machine gives the same. The last line is one JSON
object.
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from maglev_bringup import config as configuration
from maglev_bringup.offline.simulation import ClosedLoop
from maglev_control.liftoff import Regain

NODES = ("plate_sim", "sensor", "estimator", "controller", "allocator")
AT_THE_MAGNETS = np.array([0.0, 0.3, 0.0, 0.4]) * 1e-3
HOVER, BAND, HOLD = 2.0e-3, 0.1e-3, 1.0


def hover_again(M: int, regain_error: float, late: float, seed: int, seconds: float) -> tuple[float | None, int]:
    """(seconds until hovering again or None, drops) from the magnets with a fraction `late` of late steps."""
    cfg = configuration.load()
    for n in NODES:
        cfg[n]["block_size"] = M
    cfg["controller"]["regain_error"] = regain_error
    loop = ClosedLoop(cfg)
    s = loop.stages
    for _ in range(int(3.5 * s.fs / M)):  # the default lift-off (2 s), then hover
        loop.step()
    s.plate.set_state(AT_THE_MAGNETS, None, s.plate.currents)
    rng, held, since = np.random.default_rng(seed), (loop.currents, loop.applied), None
    for k in range(int(seconds * s.fs / M)):
        if rng.random() < late:  # the answer came late: the plate steps on the currents before it
            loop.currents, loop.applied = held
        held = (loop.currents, loop.applied)
        loop.step()
        t = (k + 1) * M / s.fs
        if np.all(np.abs(s.plate.gaps - HOVER) < BAND):
            since = t if since is None else since
            if t - since >= HOLD:
                return since, s.controller.regain.count
        else:
            since = None
    return None, s.controller.regain.count


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--block", type=int, default=64)
    ap.add_argument("--late", default="0.02,0.1,0.2", help="fractions p of late steps")
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--smoke", action="store_true", help="a few seconds: p = 0.1, one seed, a 2 s window")
    args = ap.parse_args()
    if args.smoke:
        args.late, args.seeds, args.seconds = "0.1", 1, 2.0
    table = {}
    for p in (float(x) for x in args.late.split(",")):
        for name, err in (("law alone", 0.0), ("regain", Regain().error)):
            got = [hover_again(args.block, err, p, seed, args.seconds) for seed in range(args.seeds)]
            times = [t for t, _ in got]
            table[f"p={p:g} {name}"] = times
            shown = ", ".join("not within" if t is None else f"{t:.2f}" for t in times)
            print(f"[regain] M = {args.block}, {100 * p:4.1f} % late, {name:9s}: hovering again after {shown} s "
                  f"(drops {sum(d for _, d in got)}; {args.seeds} seeds, {args.seconds:g} s window)", flush=True)
    print(json.dumps({"bench": "regain", "block": args.block, "seconds": args.seconds, "hover_again_s": table}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
