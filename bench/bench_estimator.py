"""Benchmarks 1-3 of issue #5: the estimators' FIR sums (prints numbers; not a test).

    .venv/bin/python bench/bench_estimator.py [--quick | --full | --smoke] [--only 1,2,3]

1. Streaming estimator (alpha = beta = 4, wc = 840 rad/s, f_s = 32 kHz, three channels, the
   sums of all five laws: y_hat, y'_hat, the y'' sum and the four input sums of (24b)):
   DifferentiatorBank.push + estimate against the floor of a direct FIR on the same ring buffer,
   i.e. storing the new rows (one slice assignment) and one product of the stacked weights
   (4, L+1) with the window (L+1, 15).  Per sample (M = 1) and per block (M = 32).  The whole
   EstimatorStage (with the MBC observer chain) is printed for reference.
2. Batch differentiation of a 1e6-sample gap signal: DiscreteDifferentiator.apply against
   np.convolve (what AlgDiff's estimateDer does, also timed itself when AlgDiff is installed)
   and scipy.signal.oaconvolve; each order alone and the three orders together; largest
   difference to np.convolve relative to the estimate's range.
3. Recursive evaluation (maglev_control.recursive_fir): the recursive DifferentiatorBank against
   the direct one over 1e7 samples (blocks of 32; the estimates do not depend on the block size)
   for the paper's design and the grid corner with the largest error; cost per estimate of both
   paths over the grid of Fig. 6 (alpha = beta = 2..8, wc = 540..1440 rad/s) for M = 1 and 32;
   the measured and the modelled crossover n_s; the cost of the automatically chosen path.

Timing: every number is the minimum over repeats, the compared variants interleaved (the
machine is shared).  --smoke: a few seconds (short signals, four points of the grid), every path run
once.  The bank is read through its public attributes only (``hist``, ``C``, ``L``, ``path``).  The
last line is one JSON object.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import sys
import time
import warnings

import numpy as np
import scipy.signal

from maglev_control.algdiff import AlgebraicDifferentiator, DiscreteDifferentiator
from maglev_control.estimation import DifferentiatorBank, EstimatorConfig, EstimatorStage

FS = 32000.0
TS = 1.0 / FS
GRID_ALPHA = range(2, 9)
GRID_WC = (540.0, 840.0, 1140.0, 1440.0)


def disc(alpha, wc) -> DiscreteDifferentiator:
    return DiscreteDifferentiator(AlgebraicDifferentiator.from_cutoff(alpha, alpha, 0, wc, ts=TS), TS)


def signals(n: int, seed: int = 0, t0: int = 0):
    """Gap-like y (n, 3) and input-like s (n, 4, 3): offsets, slow motion, noise (SI units)."""
    rng = np.random.default_rng(seed)
    t = (t0 + np.arange(n))[:, None] / FS
    ph = np.arange(3)[None, :]
    y = 2e-3 + 1e-4 * np.sin(2 * np.pi * 3 * t + ph) + 2e-5 * np.sin(2 * np.pi * 40 * t + ph) \
        + 1e-6 * rng.standard_normal((n, 3))
    scale = np.array([9.81, 6.0, 4e5, 0.5])[None, :, None]
    s = scale * (1.0 + 0.05 * np.sin(2 * np.pi * 5 * t[:, :, None] + ph[:, None, :] + np.arange(4)[None, :, None])
                 + 1e-3 * rng.standard_normal((n, 4, 3)))
    return y, s


def interleaved_min(fns: dict, repeats: int) -> dict:
    """Minimum wall time of each callable over `repeats` rounds, the callables interleaved."""
    best = {k: math.inf for k in fns}
    for _ in range(repeats):
        for k, f in fns.items():
            t0 = time.perf_counter()
            f()
            best[k] = min(best[k], time.perf_counter() - t0)
    return best


# -- 1 ------------------------------------------------------------------------------------------
def bank_runner(bank: DifferentiatorBank, y, s, M: int):
    n = y.shape[0] // M * M
    bank.reset(y[0], s[0])

    def run():
        push, est = bank.push, bank.estimate
        for k in range(0, n, M):
            push(y[k:k + M], s[k:k + M])
            est()
    return run, n // M


def floor_runner(bank: DifferentiatorBank, y, s, M: int, store: bool = True):
    """The direct FIR's floor on the bank's own ring buffer and stacked weights."""
    n = y.shape[0] // M * M
    rows = np.concatenate([y, s.reshape(len(s), -1)], axis=1)
    H, C, W = bank.hist, np.ascontiguousarray(bank.C), bank.L + 1
    out = np.empty((C.shape[0], H.shape[1]))
    cap = H.shape[0]

    def run():
        w = cap // 2
        dot = np.dot
        for k in range(0, n, M):
            if w + M > cap:
                w = cap // 2
            if store:
                H[w:w + M] = rows[k:k + M]
            w += M
            dot(C, H[w - W:w], out=out)
    return run, n // M


def stage_runner(M: int, y, s):
    st = EstimatorStage(fs=FS)
    n = y.shape[0] // M * M
    st.process_block(y[:M], s[0], 0.0)

    def run():
        for k in range(0, n, M):
            st.process_block(y[k:k + M], s[k], k / FS)
    return run, n // M


def bench1(quick: bool, smoke: bool = False) -> dict:
    D = EstimatorConfig().differentiator(FS)
    res = {"design": {"alpha": 4, "beta": 4, "wc": 840.0, "n_s": D.n_samples, "window": D.L + 1,
                      "columns": 15, "rows": 4}}
    for M in (1, 32):
        n = (200 if smoke else 2000) * (1 if M == 1 else 16)  # 2000 estimates (M = 1) or 1000 blocks per round
        y, s = signals(n)
        bank = DifferentiatorBank(D)
        fns, counts = {}, {}
        for name, (f, c) in {"bank": bank_runner(bank, y, s, M), "floor": floor_runner(bank, y, s, M),
                             "product_only": floor_runner(DifferentiatorBank(D), y, s, M, store=False),
                             "stage": stage_runner(M, y, s)}.items():
            fns[name], counts[name] = f, c
        t = interleaved_min(fns, 2 if smoke else 9 if quick else 25)
        per = {k: t[k] / counts[k] * 1e6 for k in t}  # us per estimate (= per block)
        res[f"M{M}"] = {"path": bank.path, "bank_us_per_block": per["bank"], "floor_us_per_block": per["floor"],
                        "product_only_us_per_block": per["product_only"],
                        "bank_us_per_sample": per["bank"] / M, "floor_us_per_sample": per["floor"] / M,
                        "stage_us_per_sample": per["stage"] / M,
                        "ratio_to_floor": per["bank"] / per["floor"],
                        "ratio_to_product_only": per["bank"] / per["product_only"]}
        r = res[f"M{M}"]
        print(f"[1] M={M:2d} ({bank.path} path): bank {r['bank_us_per_sample']:.3f} us/sample, floor (store + "
              f"product) {r['floor_us_per_sample']:.3f} us/sample -> {r['ratio_to_floor']:.2f} x floor "
              f"({r['ratio_to_product_only']:.2f} x the product alone); whole EstimatorStage "
              f"{r['stage_us_per_sample']:.2f} us/sample (sample period {1e6 / FS:.2f} us)")
    res["estimator_ratio_to_floor"] = res["M1"]["ratio_to_floor"]
    res["block_estimator_ratio_to_floor"] = res["M32"]["ratio_to_floor"]
    return res


# -- 2 ------------------------------------------------------------------------------------------
def bench2(quick: bool, smoke: bool = False) -> dict:
    D = EstimatorConfig().differentiator(FS)
    N = 10 ** 5 if smoke else 10 ** 6
    rng = np.random.default_rng(1)
    t = np.arange(N) / FS
    x = 2e-3 + 1e-4 * np.sin(2 * np.pi * 3 * t) + 2e-5 * np.sin(2 * np.pi * 40 * t) + 1e-6 * rng.standard_normal(N)
    ws = {n: D.weights(n) for n in (0, 1, 2)}
    algdiff = None
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            from AlgDiff import AlgebraicDifferentiator as AD
            algdiff = AD(alpha=4.0, beta=4.0, N=0, T=D.diff.T, ts=TS, display=False)
            for n in (0, 1, 2):
                algdiff.estimateDer(n, x[:10], conv="valid")
    except Exception:  # the oracle is optional
        algdiff = None
    fns = {}
    for n in (0, 1, 2):
        fns[f"convolve{n}"] = (lambda n=n: np.convolve(x, ws[n], mode="valid"))
        fns[f"oaconvolve{n}"] = (lambda n=n: scipy.signal.oaconvolve(x, ws[n], mode="valid"))
        fns[f"apply{n}"] = (lambda n=n: D.apply(x, n))
        if algdiff is not None:
            fns[f"algdiff{n}"] = (lambda n=n: algdiff.estimateDer(n, x, conv="valid"))
    fns["apply012"] = lambda: D.apply(x, (0, 1, 2))
    tm = interleaved_min(fns, 1 if smoke else 3 if quick else 7)
    out = D.apply(x, (0, 1, 2))
    errs, oa_errs = [], []
    for n in (0, 1, 2):
        ref = np.convolve(x, ws[n], mode="valid")
        scale = np.abs(ref).max()
        errs.append(float(np.abs(out[n, D.L - 1:] - ref).max() / scale))
        oa_errs.append(float(np.abs(scipy.signal.oaconvolve(x, ws[n], mode="valid") - ref).max() / scale))
    conv = sum(tm[f"convolve{n}"] for n in (0, 1, 2))
    oa = sum(tm[f"oaconvolve{n}"] for n in (0, 1, 2))
    single = sum(tm[f"apply{n}"] for n in (0, 1, 2))
    res = {"N": N, "window": D.L, "ms": {k: v * 1e3 for k, v in tm.items()},
           "max_rel_error_vs_convolve": max(errs), "oaconvolve_max_rel_error_vs_convolve": max(oa_errs),
           "batch_speedup_vs_convolve": conv / single, "batch_speedup_vs_oaconvolve": oa / single,
           "batch_speedup_vs_convolve_3orders": conv / tm["apply012"],
           "batch_speedup_vs_oaconvolve_3orders": oa / tm["apply012"]}
    if algdiff is not None:
        res["batch_speedup_vs_algdiff"] = sum(tm[f"algdiff{n}"] for n in (0, 1, 2)) / single
    for n in (0, 1, 2):
        line = (f"[2] n={n}: np.convolve {tm[f'convolve{n}'] * 1e3:.1f} ms, "
                f"oaconvolve {tm[f'oaconvolve{n}'] * 1e3:.1f} ms, "
                f"apply {tm[f'apply{n}'] * 1e3:.1f} ms")
        if algdiff is not None:
            line += f", AlgDiff estimateDer {tm[f'algdiff{n}'] * 1e3:.1f} ms"
        print(line + f"; |apply - np.convolve| <= {errs[n]:.1e} of the range (oaconvolve: {oa_errs[n]:.1e})")
    print(f"[2] orders 0, 1, 2 of {N:.0e} samples: apply {tm['apply012'] * 1e3:.1f} ms "
          f"against np.convolve {conv * 1e3:.1f} ms "
          f"({res['batch_speedup_vs_convolve_3orders']:.2f} x) and oaconvolve {oa * 1e3:.1f} ms "
          f"({res['batch_speedup_vs_oaconvolve_3orders']:.2f} x); one order at a time: "
          f"{res['batch_speedup_vs_convolve']:.2f} x np.convolve, "
          f"{res['batch_speedup_vs_oaconvolve']:.2f} x oaconvolve")
    return res


# -- 3 ------------------------------------------------------------------------------------------
def accuracy(alpha, wc, n_total: int, M: int = 32, chunk: int = 1 << 18) -> float:
    """Largest |recursive - direct| / max |direct| over every field and column, n_total samples."""
    D = disc(alpha, wc)
    banks = [DifferentiatorBank(D, path="direct"), DifferentiatorBank(D, path="recursive")]
    y0, s0 = signals(1)
    for b in banks:
        b.reset(y0[0], s0[0])
    diff_max = np.zeros(21)
    ref_max = np.zeros(21)
    done = 0
    seed = 0
    while done < n_total:
        n = min(chunk, n_total - done)
        y, s = signals(n, seed, done)
        seed += 1
        est = np.empty((2, n // M, 21))
        for i, b in enumerate(banks):
            push, get = b.push, b.estimate
            e = est[i]
            for j, k in enumerate(range(0, n - M + 1, M)):
                push(y[k:k + M], s[k:k + M])
                a, bb, c, d = get()
                e[j, :3], e[j, 3:6], e[j, 6:9], e[j, 9:] = a, bb, c, d.ravel()
        diff_max = np.maximum(diff_max, np.abs(est[1] - est[0]).max(axis=0))
        ref_max = np.maximum(ref_max, np.abs(est[0]).max(axis=0))
        done += n
    assert banks[1].path == "recursive"
    return float((diff_max / ref_max).max())


def grid_costs(quick: bool, smoke: bool = False) -> list:
    rows = []
    for alpha in ((3, 6) if smoke else GRID_ALPHA):
        for wc in ((840.0, 1440.0) if smoke else GRID_WC):
            D = disc(alpha, wc)
            row = {"alpha": alpha, "wc": wc, "n_s": D.n_samples}
            for M in (1, 32):
                n = (200 if smoke else 1000 if quick else 2000) * (1 if M == 1 else 16)
                y, s = signals(n + 64)
                fns, counts = {}, {}
                for path in ("direct", "recursive"):
                    f, c = bank_runner(DifferentiatorBank(D, path=path), y, s, M)
                    fns[path], counts[path] = f, c
                t = interleaved_min(fns, 1 if smoke else 3 if quick else 7)
                auto = DifferentiatorBank(D)
                auto.push(y[:M], s[:M])
                model = auto.modelled_costs(M)
                row[f"M{M}"] = {p: t[p] / counts[p] * 1e6 for p in t}
                row[f"M{M}"].update({"auto": auto.path, "model_direct": model["direct"],
                                     "model_recursive": model["recursive"]})
            rows.append(row)
            print(f"[3] alpha=beta={alpha} wc={wc:.0f} n_s={D.n_samples}: M=1 direct {row['M1']['direct']:.2f} "
                  f"recursive {row['M1']['recursive']:.2f} us/sample (auto: {row['M1']['auto']}); M=32 direct "
                  f"{row['M32']['direct']:.2f} recursive {row['M32']['recursive']:.2f} us/block "
                  f"(auto: {row['M32']['auto']})")
    return rows


def crossover(rows, M: int):
    """n_s where a robust straight line through the direct costs (Theil-Sen, scipy.stats) meets the
    median cost of the recursion (flat in n_s); None if that lies beyond 10 x the grid's longest window.
    Also the grid's own answer: the smallest n_s from which the recursion was faster at every longer window."""
    from scipy.stats import theilslopes
    ns = np.array([r["n_s"] for r in rows], dtype=float)
    direct = np.array([r[f"M{M}"]["direct"] for r in rows])
    rec = float(np.median([r[f"M{M}"]["recursive"] for r in rows]))
    slope, intercept = theilslopes(direct, ns)[:2]
    fitted = (rec - intercept) / slope if slope > 0 else math.inf
    fitted = int(round(fitted)) if 0 < fitted < 10 * ns.max() else None
    grid = None
    for r in sorted(rows, key=lambda r: -r["n_s"]):
        if r[f"M{M}"]["recursive"] < r[f"M{M}"]["direct"]:
            grid = r["n_s"]
        else:
            break
    return fitted, grid, {"slope_us_per_tap": float(slope), "intercept_us": float(intercept),
                          "recursive_median_us": rec}


def modelled_crossover(M: int, alpha: int = 4) -> int | None:
    """Smallest n_s (degree of alpha = beta) at which the bank's model chooses the recursion."""
    lo = None
    for wc in np.geomspace(3000.0, 150.0, 80):
        D = disc(alpha, wc)
        b = DifferentiatorBank(D)
        b.push(np.zeros((M, 3)), np.zeros((M, 4, 3)))
        if b.path == "recursive":
            lo = D.n_samples if lo is None else min(lo, D.n_samples)
            break
    return lo


def bench3(quick: bool, full: bool, smoke: bool = False) -> dict:
    n_acc = 10 ** 5 if smoke else 10 ** 6 if quick else 10 ** 7
    res = {"accuracy_samples": n_acc, "accuracy": {}}
    for alpha, wc in ((4, 840.0), (8, 1440.0)):
        t0 = time.perf_counter()
        e = accuracy(alpha, wc, n_acc)
        res["accuracy"][f"alpha{alpha}_wc{wc:.0f}"] = e
        print(f"[3] recursive vs direct bank, alpha=beta={alpha}, wc={wc:.0f} rad/s, {n_acc:.0e} samples in blocks of "
              f"32: largest difference {e:.1e} of the estimate's range ({time.perf_counter() - t0:.0f} s)")
    if full:
        t0 = time.perf_counter()
        e = accuracy(4, 840.0, 10 ** 6, M=1)
        res["accuracy"]["alpha4_wc840_M1_1e6"] = e
        print(f"[3] the same per sample (M = 1), 1e6 samples: {e:.1e} ({time.perf_counter() - t0:.0f} s)")
    res["recursive_max_rel_error"] = max(res["accuracy"].values())
    rows = grid_costs(quick, smoke)
    res["grid"] = rows
    for M in (1, 32):
        measured, grid_x, fit = crossover(rows, M)
        res[f"crossover_ns_M{M}"] = measured
        res[f"grid_crossover_ns_M{M}"] = grid_x
        res[f"crossover_fit_M{M}"] = fit
        res[f"modelled_crossover_ns_M{M}_alpha4"] = modelled_crossover(M)
        direct = [r[f"M{M}"]["direct"] for r in rows]
        chosen = [r[f"M{M}"][r[f"M{M}"]["auto"]] for r in rows]
        best = [min(r[f"M{M}"]["direct"], r[f"M{M}"]["recursive"]) for r in rows]
        res[f"grid_M{M}"] = {"direct_min": min(direct), "direct_max": max(direct), "auto_min": min(chosen),
                             "auto_max": max(chosen), "best_min": min(best), "best_max": max(best),
                             "recursive_min": min(r[f"M{M}"]["recursive"] for r in rows),
                             "recursive_max": max(r[f"M{M}"]["recursive"] for r in rows)}
        g = res[f"grid_M{M}"]
        unit = "us/sample" if M == 1 else "us/block"
        print(f"[3] M={M}: measured crossover n_s = {measured} (direct {fit['intercept_us']:.2f} + "
              f"{fit['slope_us_per_tap'] * 1e3:.2f} ns/tap against the recursion's median "
              f"{fit['recursive_median_us']:.2f} us; "
              f"on the grid itself: {grid_x}; the bank's model, alpha=4: {res[f'modelled_crossover_ns_M{M}_alpha4']}); "
              f"over the Fig. 6 grid (n_s {min(r['n_s'] for r in rows)}..{max(r['n_s'] for r in rows)}) the direct "
              f"path costs {g['direct_min']:.2f}..{g['direct_max']:.2f} {unit}, the recursion "
              f"{g['recursive_min']:.2f}..{g['recursive_max']:.2f}, the automatic choice {g['auto_min']:.2f}.."
              f"{g['auto_max']:.2f}")
    # the whole EstimatorStage per sample at the grid's corners, automatic path
    corners = {}
    fns, paths = {}, {}
    y, s = signals(200 if smoke else 2000)
    for alpha, wc in ((2, 1440.0), (4, 840.0), (8, 540.0)):
        for path in ("auto", "direct"):
            st = EstimatorStage(EstimatorConfig(alpha=alpha, beta=alpha, wc=wc), fs=FS)
            if path == "direct":
                st.bank = DifferentiatorBank(st.config.differentiator(FS), path="direct")
            st.process_block(y[:1], s[0], 0.0)
            paths[(alpha, wc, path)] = st.bank.path

            def run(st=st):
                for k in range(y.shape[0]):
                    st.process_block(y[k:k + 1], s[k], k / FS)
            fns[(alpha, wc, path)] = run
    t = interleaved_min(fns, 1 if smoke else 5 if quick else 9)
    for (alpha, wc, path), v in t.items():
        corners.setdefault(f"alpha{alpha}_wc{wc:.0f}", {"n_s": disc(alpha, wc).n_samples})[path] = v / y.shape[0] * 1e6
        corners[f"alpha{alpha}_wc{wc:.0f}"][f"{path}_path"] = paths[(alpha, wc, path)]
    res["stage_corners_M1"] = corners
    print("[3] whole EstimatorStage per sample (M = 1) at the grid's corners: " + "; ".join(
        f"{k} (n_s {v['n_s']}): {v['auto']:.1f} us on the {v['auto_path']} path, {v['direct']:.1f} us direct"
        for k, v in corners.items()))
    res["recursive_crossover_ns"] = res["crossover_ns_M1"]
    return res


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer samples (1e6 for the accuracy run)")
    ap.add_argument("--full", action="store_true", help="also the per-sample accuracy run")
    ap.add_argument("--only", default="1,2,3", help="comma-separated benchmarks to run")
    ap.add_argument("--smoke", action="store_true", help="a few seconds: every path once, the numbers rough")
    args = ap.parse_args()
    only = {int(k) for k in args.only.split(",")}
    out = {}
    if 1 in only:
        r = bench1(args.quick, args.smoke)
        out.update({"estimator_ratio_to_floor": r["estimator_ratio_to_floor"],
                    "block_estimator_ratio_to_floor": r["block_estimator_ratio_to_floor"], "bench1": r})
    if 2 in only:
        r = bench2(args.quick, args.smoke)
        out.update({"batch_speedup_vs_convolve": r["batch_speedup_vs_convolve"],
                    "batch_max_rel_error": r["max_rel_error_vs_convolve"], "bench2": r})
    if 3 in only:
        r = bench3(args.quick, args.full, args.smoke)
        out.update({"recursive_crossover_ns": r["recursive_crossover_ns"],
                    "recursive_max_rel_error": r["recursive_max_rel_error"], "bench3": r})
    sys.stdout.flush()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
