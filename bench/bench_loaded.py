"""The suite under load: experiments through the graph beside N busy processes, every bag whole, every RMS the
unloaded run's (prints numbers; not a test).

    .venv/bin/python bench/bench_loaded.py [--busy N] [--jobs 2] [--domain-ids 91 92] [--full] [--out DIR]
                                           [--no-unloaded] [--no-shutdown] [--code TREE] [--no-container]
                                           [--only EXPERIMENT/LAW ...] [--smoke]

1. Unloaded: the runs (default: every law on `vertical`, and every other experiment of the suite with `mbc`, so
   every law and every experiment; --full: the whole suite, five laws times five experiments and switching),
   `maglev experiment NAME --law LAW --bag DIR --json` each, `--jobs` at a time on the given domain ids
   (graph.experiment.run_suite).
2. Loaded: the same runs beside N busy processes (default: the number of cores; a pure-Python loop each).
3. Shutdown under load: `maglev launch --bag DIR --no-container` (the recorder its own process), and after a few
   seconds of lockstep SIGTERM to the recorder alone: the seconds until it has ended, and whether its bag is
   closed and read by the independent mcap reader (same counts as rosbags).

Checks, each printed: every bag whole (results.completeness.check_blocks to the experiment's duration), every
RMS of the loaded run equal to the unloaded run's to 1e-9, and no process of ours left when each stage ends
(every process started here carries MAGLEV_SOAK_TAG in its environment; /proc says which are still there).
The wall time of each stage is printed against the unloaded one. --code TREE runs the experiments with the
packages of another source tree (a checkout of an older commit: what it lost in the same soak), while the bags
are checked with this one's. --no-container: a process per node (the recorder its own process, as a hand-started
one); --only: these runs alone. --smoke: `vertical` with `mbc` once, beside one busy process, on $BENCH_DOMAIN_ID
(that it runs; its bags in a temporary directory, removed at the end). The exit status is 1 when a loaded run
failed or left a bag that is not whole. The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

TAG = f"soak-{uuid.uuid4().hex[:12]}"
BUSY = "while True:\n    pass\n"


def ours() -> list[tuple[int, str]]:
    """(pid, command line) of every process still alive that carries this run's tag (ours, not the caller)."""
    out = []
    me = os.getpid()
    needle = f"MAGLEV_SOAK_TAG={TAG}".encode()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == me:
            continue
        try:
            if needle in (d / "environ").read_bytes().split(b"\0"):
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
                state = next((ln.split()[1] for ln in (d / "status").read_text().splitlines()
                              if ln.startswith("State:")), "?")
                if state != "Z":
                    out.append((int(d.name), cmd))
        except OSError:
            continue
    return out


def lingering(busy: list) -> list[tuple[int, str]]:
    """Our processes except the busy loops, once they had 15 s to go."""
    keep = {p.pid for p in busy}
    end = time.monotonic() + 15.0
    while True:
        left = [(pid, cmd) for pid, cmd in ours() if pid not in keep]
        if not left or time.monotonic() > end:
            return left
        time.sleep(0.5)


def cells(full: bool, only=None):
    """(experiments, laws) pairs for run_suite: every law and every experiment (or the whole suite, or `only`)."""
    from maglev_bringup.scenarios import SUITE
    from maglev_control.laws import LAWS
    if only:
        return [([e], [law]) for e, _, law in (x.partition("/") for x in only)]
    if full:
        return [(list(SUITE), list(LAWS))]
    others = [e for e in SUITE if e != "vertical"]
    return [(["vertical"], list(LAWS)), (others, ["mbc"])]


def run_stage(name: str, out: Path, full: bool, jobs: int, domains: list[int], container: bool = True,
              only=None) -> dict:
    """The runs into out/<name>; their bags, completeness, RMS and wall time."""
    from maglev_bringup.graph.experiment import run_suite
    def say(line: str) -> None:
        print(f"  [{name}] {line}", flush=True)
    t0 = time.monotonic()
    bags, failed = [], []
    for experiments, laws in cells(full, only):
        runs = run_suite(out / name, laws, experiments, jobs=jobs, domain_ids=domains, say=say, container=container)
        bags += runs.bags
        failed += [f"{e}/{law}: {why}" for e, law, why in runs.failed]
    wall = time.monotonic() - t0
    res = {"wall_s": wall, "finished": len(bags), "failed": failed}
    res.update(check_bags(bags))
    return res


def check_bags(bags) -> dict:
    """{"runs": {bag name: {"whole", "missing", "rms_um"}}, "whole": how many are whole}."""
    from maglev_bringup.results.completeness import check_blocks
    from maglev_bringup.results.runs import load_run, metrics_of
    from maglev_msgs_py import contract
    res: dict = {"runs": {}}
    for b in bags:
        key = Path(b).name
        entry: dict = {}
        try:
            run = load_run(b, allow_gaps=True)
            check = check_blocks(b, until_ns=round(float(run["info"]["duration"]) * contract.NS_PER_S))
            entry = {"whole": check.whole, "missing": check.lines()[:5],
                     "rms_um": [float(x) for x in metrics_of(run).rms_um]}
        except Exception as exc:  # noqa: BLE001 - a bag that cannot be read is a result too
            entry = {"whole": False, "missing": [f"unreadable: {exc}"], "rms_um": None}
        res["runs"][key] = entry
    res["whole"] = sum(1 for e in res["runs"].values() if e["whole"])
    return res


def shutdown_under_load(out: Path, domain: int, seconds: float = 4.0) -> dict:
    """SIGTERM to a recorder of the run (its own process) while the lockstep graph steps: seconds until it ended;
    its bag closed and the same through rosbags and the independent mcap reader."""
    import warnings
    from collections import Counter

    from maglev_bringup.results import bag as bagmod
    bag = out / "shutdown_bag"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    proc = subprocess.Popen([sys.executable, "-m", "maglev_bringup.cli", "launch", "--mode", "lockstep",
                             "--no-container", "--bag", str(bag)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    pid, lines, res = None, [], {}
    t_end = time.monotonic() + 120
    try:
        for line in proc.stdout:
            lines.append(line.rstrip())
            if "[launch] started" in line and "recorder (pid " in line:
                pid = int(line.split("recorder (pid ")[1].split(")")[0])
            if pid is not None and "[plate_sim]" in line and "stepping (lockstep)" in line:
                break
            if time.monotonic() > t_end:
                break
        if pid is None:
            return {"error": "no recorder pid in the launcher's output", "output": lines[-20:]}
        time.sleep(seconds)  # full speed lockstep beside the busy processes
        t0 = time.monotonic()
        os.kill(pid, signal.SIGTERM)
        while Path(f"/proc/{pid}").exists() and time.monotonic() - t0 < 60:
            try:
                state = next(ln.split()[1] for ln in Path(f"/proc/{pid}/status").read_text().splitlines()
                             if ln.startswith("State:"))
            except (OSError, StopIteration):
                break
            if state == "Z":
                break
            time.sleep(0.01)
        res["sigterm_to_exit_s"] = time.monotonic() - t0
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    try:
        theirs_counts = None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            from mcap_ros2.reader import read_ros2_messages
            files = sorted(bag.glob("*.mcap"))
            theirs_counts = Counter(m.channel.topic for m in read_ros2_messages(str(files[0])))
        ours_counts = Counter(topic for topic, _, _ in bagmod.read_bag(bag))
        res.update({"closed": (bag / "metadata.yaml").exists(), "messages": sum(ours_counts.values()),
                    "mcap_reader_agrees": theirs_counts == ours_counts})
    except Exception as exc:  # noqa: BLE001 - unreadable is the finding
        res.update({"closed": (bag / "metadata.yaml").exists(), "error": f"{type(exc).__name__}: {exc}"})
    return res


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--busy", type=int, default=os.cpu_count() or 1, help="busy processes beside the runs")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--domain-ids", type=int, nargs="+", default=[91, 92])
    ap.add_argument("--full", action="store_true", help="the whole suite (default: every law and every experiment)")
    ap.add_argument("--out", default=None, help="directory of the bags (default: a new one under /tmp; with --smoke "
                                                "a temporary one, removed at the end)")
    ap.add_argument("--no-unloaded", action="store_true", help="skip the unloaded reference")
    ap.add_argument("--no-shutdown", action="store_true", help="skip the SIGTERM-under-load measurement")
    ap.add_argument("--code", metavar="TREE", help="run the experiments with the packages of this source tree")
    ap.add_argument("--container", action=argparse.BooleanOptionalAction, default=True,
                    help="each graph in one process (default) or a process per node")
    ap.add_argument("--only", nargs="+", metavar="EXPERIMENT/LAW", help="only these runs")
    ap.add_argument("--smoke", action="store_true", help="vertical/mbc once beside one busy process")
    args = ap.parse_args()
    if args.smoke:
        args.only, args.busy, args.jobs, args.no_unloaded, args.no_shutdown = ["vertical/mbc"], 1, 1, True, True
        args.domain_ids = [int(os.environ.get("BENCH_DOMAIN_ID", args.domain_ids[0]))]
    from maglev_bringup.results import completeness, runs  # noqa: F401 - this tree's checks, before --code
    if args.code:  # the children (experiments, graphs) import the other tree's packages first
        pkgs = [str(Path(args.code, "src", p).resolve()) for p in ("maglev_msgs_py", "maglev_control",
                                                                    "maglev_plant_sim", "maglev_bringup")]
        os.environ["PYTHONPATH"] = os.pathsep.join(pkgs + [os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    os.environ["MAGLEV_SOAK_TAG"] = TAG
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    scratch = tempfile.TemporaryDirectory(prefix="maglev_soak_smoke_") if args.smoke and not args.out else None
    out = Path(scratch.name if scratch else args.out or f"/tmp/maglev_soak_{time.strftime('%Y%m%d_%H%M%S')}")
    out.mkdir(parents=True, exist_ok=scratch is not None)
    print(f"bench_loaded: {'the whole suite' if args.full else 'every law and every experiment'}, {args.jobs} at a "
          f"time on domains {args.domain_ids}, {args.busy} busy processes when loaded, bags in {out}", flush=True)
    report: dict = {"code": args.code or "this tree", "busy": args.busy, "cpu_count": os.cpu_count(),
                    "jobs": args.jobs, "out": str(out), "loadavg_start": os.getloadavg()}
    if not args.no_unloaded:
        report["unloaded"] = run_stage("unloaded", out, args.full, args.jobs, args.domain_ids, args.container,
                                       args.only)
        report["unloaded"]["lingering"] = lingering([])
    busy = [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(args.busy)]
    try:
        time.sleep(1.0)
        report["loadavg_loaded_start"] = os.getloadavg()
        report["loaded"] = run_stage("loaded", out, args.full, args.jobs, args.domain_ids, args.container, args.only)
        report["loaded"]["lingering"] = lingering(busy)
        if not args.no_shutdown:
            report["shutdown"] = shutdown_under_load(out, args.domain_ids[0])
            report["shutdown"]["lingering"] = lingering(busy)
        report["loadavg_loaded_end"] = os.getloadavg()
    finally:
        for p in busy:
            p.terminate()
        for p in busy:
            p.wait(10)
    report["lingering_at_end"] = lingering([])

    # the verdicts
    loaded = report["loaded"]
    n = len(loaded["runs"])
    print(f"loaded: {loaded['finished']} runs finished, {loaded['whole']} of {n} bags whole, "
          f"{len(loaded['failed'])} failed, {loaded['wall_s']:.0f} s wall")
    for key, e in sorted(loaded["runs"].items()):
        if not e["whole"]:
            print(f"  {key}: INCOMPLETE: {'; '.join(e['missing'])}")
    for line in loaded["failed"]:
        print(f"  {line}")
    if "unloaded" in report:
        ref = report["unloaded"]
        print(f"unloaded: {ref['finished']} runs finished, {ref['whole']} of {len(ref['runs'])} bags whole, "
              f"{ref['wall_s']:.0f} s wall; loaded / unloaded wall time {loaded['wall_s'] / ref['wall_s']:.2f}")
        diffs = {}
        for key, e in loaded["runs"].items():
            r = ref["runs"].get(key)
            if r and r["rms_um"] is not None and e["rms_um"] is not None:
                diffs[key] = max(abs(a - b) * 1e-6 for a, b in zip(e["rms_um"], r["rms_um"]))
        worst = max(diffs.values(), default=None)
        report["rms_max_abs_diff_m"] = worst
        same = sum(1 for d in diffs.values() if d <= 1e-9)
        print(f"RMS equal to the unloaded run's to 1e-9 m: {same} of {len(diffs)} (largest difference "
              f"{worst if worst is not None else '-'} m)")
    if "shutdown" in report:
        s = report["shutdown"]
        print(f"shutdown under load: recorder ended {s.get('sigterm_to_exit_s', float('nan')):.2f} s after SIGTERM; "
              f"bag closed {s.get('closed')}, mcap reader agrees {s.get('mcap_reader_agrees')}"
              + (f" ({s['error']})" if "error" in s else ""))
    left = {k: report[k]["lingering"] for k in ("unloaded", "loaded", "shutdown") if k in report}
    print("lingering processes: " + ", ".join(f"{k} {len(v)}" for k, v in left.items())
          + f", at the end {len(report['lingering_at_end'])}")
    print(json.dumps(report, default=str))
    return 1 if loaded["failed"] or loaded["whole"] < n else 0


if __name__ == "__main__":
    sys.exit(main())
