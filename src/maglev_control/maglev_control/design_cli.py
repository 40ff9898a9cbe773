"""``maglev design``: design and analyse an algebraic differentiator (Appendix A, Sec. 4.1).

Usage::

    maglev design --alpha A --beta B --N N (--wc W | --T T) --fs F
                  [--theta THETA] [--method midpoint|trapezoidal|simpson]
                  [--json] [--plot FILE.png]

Defaults are the paper's design (Sec. 4.1): alpha = beta = 4, N = 0,
wc = 840 rad/s (used when neither --wc nor --T is given), fs = 32 kHz,
mid-point rule.  Units: wc in rad/s, T in s, fs in Hz.  The window is floored to
a whole number of samples and the actual cutoff is reported.

Without ``--json`` a readable summary is printed; with ``--json`` exactly one
JSON object, the dict of :func:`maglev_control.algdiff.design` (keys ``T``,
``n_samples``, ``wc``, ``delay``, ``delay_discrete``, ``J`` and ``weights``
among others; J in dB, weights newest sample first).  ``--plot`` writes the
amplitude spectra of the continuous and discrete estimators of the derivative
orders 0..2, like the paper's Fig. 5 (log-log, Nyquist frequency marked).

Bad arguments print one error line and exit with code 2.  For a one-line
message also from argparse itself, build the parser (or the subcommand
parsers, ``add_subparsers(parser_class=OneLineErrorParser)``) with
:class:`OneLineErrorParser`.
"""
from __future__ import annotations

import argparse
import json
import math
import sys

from maglev_control.algdiff import (DESIGN_ORDERS, METHOD_SHIFT, AlgebraicDifferentiator,
                                    DiscreteDifferentiator, design)

PROG = "maglev design"
#: The paper's design (Sec. 4.1, Table 1 caption, fs of Sec. 4).
DEFAULTS = {"alpha": 4.0, "beta": 4.0, "N": 0, "wc": 840.0, "fs": 32000.0, "method": "midpoint"}


class OneLineErrorParser(argparse.ArgumentParser):
    """ArgumentParser whose errors are a single ``prog: error: ...`` line (exit code 2)."""

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``maglev design`` options to ``parser``."""
    parser.add_argument("--alpha", type=float, default=DEFAULTS["alpha"],
                        help="weight exponent alpha > -1 (default %(default)s)")
    parser.add_argument("--beta", type=float, default=DEFAULTS["beta"],
                        help="weight exponent beta > -1 (default %(default)s)")
    parser.add_argument("--N", type=int, default=DEFAULTS["N"],
                        help="truncation order N >= 0 (default %(default)s)")
    window = parser.add_mutually_exclusive_group()
    window.add_argument("--wc", type=float, default=None,
                        help=f"cutoff frequency in rad/s (default {DEFAULTS['wc']:g} if --T "
                             "is not given)")
    window.add_argument("--T", type=float, default=None, help="window length in s")
    parser.add_argument("--fs", type=float, default=DEFAULTS["fs"],
                        help="sampling frequency in Hz (default %(default)s)")
    parser.add_argument("--theta", type=float, default=None,
                        help="delay parameter in [-1, 1] (default: 0 for N = 0, largest root "
                             "of P_{N+1}^{(alpha,beta)} otherwise)")
    parser.add_argument("--method", choices=sorted(METHOD_SHIFT), default=DEFAULTS["method"],
                        help="quadrature rule (default %(default)s)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--plot", metavar="FILE.png", default=None,
                        help="write amplitude spectra (continuous and discrete) to FILE.png")


def _error(message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    """Run ``maglev design`` with parsed ``args``; returns the exit code (0 ok, 2 bad args)."""
    wc = getattr(args, "wc", None)
    T = getattr(args, "T", None)
    if wc is not None and T is not None:
        return _error("give either --wc or --T, not both")
    if wc is None and T is None:
        wc = DEFAULTS["wc"]
    try:
        result = design(args.alpha, args.beta, args.N, args.fs, wc=wc, T=T,
                        theta=args.theta, method=args.method)
    except ValueError as exc:
        return _error(str(exc))
    if args.plot:
        try:
            plot_spectra(result, args.plot)
        except (OSError, ValueError) as exc:
            return _error(f"cannot write plot {args.plot!r}: {exc}")
    if args.json:
        print(json.dumps(result, allow_nan=False))
    else:
        print(format_table(result))
    return 0


def _fmt_db(value) -> str:
    return "n/a" if value is None else f"{value:.1f}"


def format_table(result: dict) -> str:
    """Readable summary of a :func:`design` result."""
    r = result
    req = (f"requested wc = {r['wc_requested']:g} rad/s" if r["wc_requested"] is not None
           else f"requested T = {r['T_requested']:g} s")
    lines = [
        f"Algebraic differentiator g^({r['alpha']:g},{r['beta']:g})_(N={r['N']}, theta={r['theta']:.6g})"
        "  [Appendix A]",
        f"  sampling        fs = {r['fs']:g} Hz, ts = {r['ts'] * 1e6:.6g} us",
        f"  window          T = {r['T'] * 1e3:.6g} ms = {r['n_samples']} samples ({req})",
        f"  cutoff          wc = {r['wc']:.6g} rad/s (actual, after flooring T)",
        f"  stop band       mu = {r['mu']:g} ({-20 * r['mu']:g} dB/decade)",
        f"  delay           {r['delay'] * 1e3:.6g} ms continuous, "
        f"{r['delay_discrete'] * 1e3:.6g} ms discrete ({r['method']})",
        f"  taps            L = {r['L']} ({r['method']})",
        "  discretisation error 20 log10(J_n) in dB, Omega = pi/ts:",
    ]
    methods = list(r["J_by_method"])
    lines.append("     n " + "".join(f"{(m + '*' if m == r['method'] else m):>14}" for m in methods))
    for n in DESIGN_ORDERS:
        key = str(n)
        lines.append(f"     {n} " + "".join(f"{_fmt_db(r['J_by_method'][m][key]):>14}"
                                            for m in methods))
    lines.append("  (* selected method; --json prints the weights)")
    lines.extend(f"  note: {note}" for note in r["notes"])
    return "\n".join(lines)


def plot_spectra(result: dict, path: str) -> None:
    """Amplitude spectra |(j w)^n G(j w)| and of the discrete weights (Fig. 5 style)."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    diff = AlgebraicDifferentiator(result["alpha"], result["beta"], result["N"], result["T"],
                                   result["theta"])
    disc = DiscreteDifferentiator(diff, result["ts"], result["method"])
    orders = [n for n in DESIGN_ORDERS if disc.allows(n)]
    w_nyq = math.pi / result["ts"]
    wc = result["wc"]
    omega = np.logspace(math.log10(wc) - 2.0, math.log10(w_nyq), 1500)
    fig = Figure(figsize=(4.2 * len(orders), 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(orders), squeeze=False)[0]
    for ax, n in zip(axes, orders):
        ax.loglog(omega, np.abs(diff.spectrum(omega, n)), label="continuous")
        ax.loglog(omega, np.abs(disc.spectrum(omega, n)), "--", label=f"discrete ({disc.method})")
        ax.axvline(w_nyq, color="k", lw=0.8, ls=":")
        ax.axvline(wc, color="0.5", lw=0.8, ls="-.")
        ax.annotate(r"$\omega_N$", (w_nyq, 0.98), xycoords=("data", "axes fraction"),
                    ha="right", va="top")
        ax.annotate(r"$\omega_c$", (wc, 0.98), xycoords=("data", "axes fraction"),
                    ha="right", va="top")
        J = result["J"][str(n)]
        ax.set_title(f"n = {n}: 20 log10 J = {_fmt_db(J)} dB", fontsize=9)
        ax.set_xlabel(r"$\omega$ in rad/s")
        ax.set_ylabel(rf"$|\omega^{n} G(\omega)|$" if n else r"$|G(\omega)|$")
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=8, loc="lower left")
    fig.suptitle(f"alpha={result['alpha']:g}, beta={result['beta']:g}, N={result['N']}, "
                 f"wc={wc:.1f} rad/s, fs={result['fs']:g} Hz", fontsize=10)
    fig.savefig(path, dpi=120)


def main(argv=None) -> int:
    """Standalone entry point: ``python -m maglev_control.design_cli ...``."""
    parser = OneLineErrorParser(prog=PROG, description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
