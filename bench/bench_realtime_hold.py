"""Real time: which control rates hold the plate at 2 mm with under 0.1 % late blocks, in a container and per process.

    .venv/bin/python bench/bench_realtime_hold.py [--blocks 32,48,64,80,96] [--seconds 20]
                                                  [--compositions container,processes] [--rt-priority N]
                                                  [--laws all|mbc,mfc_v,...] [--smoke]

For each composition and block size M (rate f_s / M): ``maglev launch --mode realtime [--container]
--set <node>.block_size=M [--rt-priority N]`` (ROS domain $BENCH_DOMAIN_ID, default 178), wait up to 40 s
(--hover-wait) for the default lift-off to reach 2 mm, then watch for --seconds: the plate's late blocks (deadline
misses: a tick at which the previous block had not been answered, from plate_sim's /diagnostics), whether every
plate state stayed within 0.1 mm of 2 mm, and the controller's keep_up state. A rate *holds* when the plate
hovered all the window with under 0.1 % late blocks. --laws: each cell once per law: the plate lifts off under
the configured law and, once it hovers, the law is switched through the controller's parameter service (`maglev
param set controller law L`, as a user would) and given 2 s before the window; a Markdown table of the cells
follows. Also prints the launcher's calibration line. --smoke: one rate (M = 96) in a container, 8 s to lift
off, a 2 s window. The exit status is 1 when a graph did not come up (no calibration line: its "error" is in the
JSON). The last line is one JSON object with the highest rate that holds per composition (and law).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_recovery import BAND, HOVER, Launch, Watch, wait  # noqa: E402

from maglev_control.laws import LAWS  # noqa: E402

NODES = ("plate_sim", "sensor", "estimator", "controller", "allocator")


#: Wall seconds a switched law is given before the window.
SETTLE_S = 2.0


def switch_law(law: str, env: dict) -> str | None:
    """Set the controller's law through its parameter service; None, or the refusal's text (or why it got none)."""
    try:
        res = subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "param", "set", "controller", "law", law],
                             env=env, capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:
        return "`maglev param set` got no answer within 60 s (a real-time graph that leaves no core to others?)"
    return None if res.returncode == 0 else (res.stderr or res.stdout).strip()


def run_one(M: int, container: bool, seconds: float, dom: int, env: dict, rt_priority: int = 0,
            hover_wait: float = 40.0, law: str | None = None) -> dict:
    argv = [sys.executable, "-m", "maglev_bringup.cli", "launch", "--mode", "realtime"]
    argv += ["--container"] if container else []
    argv += ["--rt-priority", str(rt_priority)] if rt_priority else []
    for n in NODES:
        argv += ["--set", f"{n}.block_size={M}"]
    launch = Launch(argv, env)
    watch = Watch(dom)
    out = {"M": M, "rate_hz": round(32000.0 / M, 1), "composition": "container" if container else "processes",
           **({"law": law} if law else {})}
    try:
        cal = wait(lambda: any("this machine sustains" in ln for ln in launch.since(0)), 60.0)
        out["calibration"] = next((ln for ln in launch.since(0) if "this machine sustains" in ln), "")
        if cal is None:
            out.update(holds=False, error="the launcher printed no calibration line within 60 s")
            return out
        hovered = wait(watch.hovering, hover_wait)
        plate = lambda: watch.diag.get("maglev/plate_sim", (0, "", {}))[2]  # noqa: E731
        if hovered is None:
            out.update(holds=False, why="never hovered at 2 mm", keep_up=watch.diag.get(
                "maglev/controller", (0, "", {}))[2].get("keep_up"), driver=watch.driver)
            return out
        if law:
            refused = switch_law(law, env)
            if refused:
                out.update(holds=False, error=f"law {law} refused: {refused}")
                return out
            time.sleep(SETTLE_S)
        time.sleep(1.5)
        p0 = dict(plate())
        t_end = time.monotonic() + seconds
        worst, n_states = 0.0, 0
        while time.monotonic() < t_end:
            tr = watch.truth()
            if tr is not None:
                worst = max(worst, float(np.max(np.abs(tr[2] - HOVER))))
                n_states += 1
            time.sleep(0.01)
        time.sleep(1.2)  # the next diagnostics
        p1 = dict(plate())
        steps = int(p1.get("steps", 0)) - int(p0.get("steps", 0))
        misses = int(p1.get("deadline_misses", 0)) - int(p0.get("deadline_misses", 0))
        late = misses / max(1, steps)
        keep = watch.diag.get("maglev/controller", (0, "", {}))[2].get("keep_up")
        out.update(steps=steps, late_blocks=misses, late_pct=round(100 * late, 3),
                   worst_gap_error_mm=round(worst * 1e3, 3), keep_up=keep, driver=watch.driver,
                   sim_per_wall=p1.get("sim_per_wall"),
                   holds=bool(worst < BAND and late < 1e-3 and keep == "flying"))
        return out
    finally:
        watch.close()
        launch.stop()


def table(cells: list[dict]) -> str:
    """The per-law cells as a Markdown table: late blocks (worst gap error) per composition and law, by M."""
    blocks = sorted({c["M"] for c in cells})
    rows = ["| composition, law | " + " | ".join(f"M = {M}, {32000 / M:.0f} Hz" for M in blocks) + " |",
            "|---" * (len(blocks) + 1) + "|"]
    for key in dict.fromkeys((c["composition"], c.get("law")) for c in cells):
        got = {c["M"]: c for c in cells if (c["composition"], c.get("law")) == key}

        def cell(c):
            if c is None:
                return "-"
            if "late_pct" not in c:
                return c.get("why") or c.get("error", "?")
            text = f"{c['late_pct']:g} % ({c['worst_gap_error_mm']:g} mm)"
            return f"**{text}: held**" if c.get("holds") else text
        rows.append(f"| {key[0]}, {key[1]} | " + " | ".join(cell(got.get(M)) for M in blocks) + " |")
    return "\n".join(rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", default="32,48,64,80,96")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--compositions", default="container,processes")
    ap.add_argument("--rt-priority", type=int, default=0, help="the nodes' SCHED_FIFO priority (maglev launch "
                    "--rt-priority; 0: the normal scheduler)")
    ap.add_argument("--hover-wait", type=float, default=40.0, help="wall s to wait for the lift-off to reach 2 mm")
    ap.add_argument("--laws", default="", help="comma-separated laws (all: every law of the law table), each "
                    "switched to once the plate hovers; default: the configured law only")
    ap.add_argument("--smoke", action="store_true", help="a few seconds: M = 96 in a container, 8 s to lift off, "
                    "2 s window")
    args = ap.parse_args()
    if args.smoke:
        args.blocks, args.seconds, args.compositions, args.hover_wait = "96", 2.0, "container", 8.0
    dom = int(os.environ.get("BENCH_DOMAIN_ID", "178"))
    env = dict(os.environ, ROS_DOMAIN_ID=str(dom), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    os.environ.update(ROS_DOMAIN_ID=str(dom), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    laws = list(LAWS) if args.laws == "all" else [w.strip() for w in args.laws.split(",") if w.strip()] or [None]
    unknown = [w for w in laws if w is not None and w not in LAWS]
    if unknown:
        ap.error(f"unknown law(s) {', '.join(unknown)}; the laws: {', '.join(LAWS)}")
    best, errors, cells = {}, [], []
    for comp in [c.strip() for c in args.compositions.split(",") if c.strip()]:
        for law in laws:
            key = f"{comp} {law}" if law else comp
            best[key] = None
            for M in [int(b) for b in args.blocks.split(",")]:
                r = run_one(M, comp == "container", args.seconds, dom, env, args.rt_priority, args.hover_wait, law)
                print(json.dumps(r), flush=True)
                cells.append(r)
                if "error" in r:
                    errors.append(f"{key} M={M}: {r['error']}")
                if r.get("holds") and (best[key] is None or r["rate_hz"] > best[key]["rate_hz"]):
                    best[key] = {"M": M, "rate_hz": r["rate_hz"], "late_pct": r["late_pct"]}
    if laws != [None]:
        print(table(cells), flush=True)
    print(json.dumps({"bench": "realtime_hold", "seconds": args.seconds, "rt_priority": args.rt_priority,
                      "highest_holding": best, **({"error": "; ".join(errors)} if errors else {}),
                      "load_average": round(os.getloadavg()[0], 2)}), flush=True)
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
