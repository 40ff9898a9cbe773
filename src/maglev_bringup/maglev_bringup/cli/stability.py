"""``maglev stability``: whether a loop is stable before running it (the linearised closed loop).

    maglev stability [--law L] [--block M] [--params F] [--set node.param=value ...] [--fault KIND] [--json]
    maglev stability --sweep NAME [--block M] [--compare DIR [--frequency]] [--figure PATH] [--json]

:func:`add_parser` adds the sub-command, :func:`run` turns its arguments into calls on
:mod:`maglev_bringup.analysis`. ``--set`` is read and checked as for ``maglev sim``
(:func:`maglev_bringup.cli.overrides.apply_sets`: as the node would check it). stdout holds the answer (with
``--json`` one JSON object, the last line); a user error is one line (``maglev: error: ...``, exit status 2).
"""
from __future__ import annotations

import json
import math
import sys

from .. import config as configuration
from ..errors import ConfigError
from .overrides import apply_sets


def add_parser(sub) -> None:
    """Add `maglev stability` to the subparsers `sub`."""
    p = sub.add_parser("stability", help="the linearised closed loop: verdict, dominant poles, margins",
                       description="Linearise the whole loop (plate with its bending mode and current lag, sensor "
                                   "and notch, estimators, law, allocation, block hold) about the hover at 2 mm, "
                                   "from the stages' own kernels, and print the verdict (spectral radius < 1), "
                                   "the dominant poles and the margins at the plant input.")
    p.add_argument("--law", help="the controller's law (default: the parameters file's)")
    p.add_argument("--block", type=int, metavar="M", help="samples per control step (default 1: 32 kHz control; "
                                                         "with --sweep the sweep's)")
    p.add_argument("--params", metavar="FILE", help="parameters file (default: the package's maglev.yaml)")
    p.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                   help="override one parameter (repeatable), e.g. --set controller.kp=4000")
    p.add_argument("--fault", metavar="KIND", help="current_multiplicative, current_additive or sensor_step")
    p.add_argument("--fault-channel", type=int, default=1, metavar="N", help="the fault's magnet or sensor, 1..4")
    p.add_argument("--fault-value", type=float, metavar="V", help="the fault's value (default: the kind's)")
    p.add_argument("--fault-as", choices=("point", "gain"), default="point",
                   help="point: the fault in the plate, linearised at the faulty loop's own equilibrium (default); "
                        "gain: current_multiplicative as the gain 1 + value on the healthy loop's input")
    p.add_argument("--gap", type=float, default=2.0, metavar="MM",
                   help="the hover's gap to linearise about, mm (default 2; the reference lifts to it in 2 s)")
    p.add_argument("--no-margins", action="store_true", help="only the verdict and the poles (faster)")
    p.add_argument("--sweep", metavar="NAME", help="predict every point of a shipped sweep (fig6, fig7, fig8, ...)")
    p.add_argument("--compare", metavar="DIR", help="with --sweep: compare with the verdicts in DIR/points.csv")
    p.add_argument("--frequency", action="store_true",
                   help="with --compare: simulate the points both call unstable again and compare the oscillation's "
                        "frequency with the predicted one (within 10 %%)")
    p.add_argument("--figure", metavar="PATH", help="with --sweep: draw each point's dominant pole (frequency, "
                                                    "damping, verdicts) over the sweep's grid into PATH (PNG)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line of stdout")
    p.set_defaults(func=run)


def finite(x):
    """A result made JSON-safe: inf as "inf", nan as null, in dicts and lists.

    Parameters
    ----------
    x : object

    Returns
    -------
    object
    """
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(x, dict):
        return {k: finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite(v) for v in x]
    return x


def run(args) -> int:
    """Run `maglev stability` with its parsed arguments; returns the exit status."""
    # the analysis (numba, scipy, python-control): imported when the command runs (start-up time)
    from ..analysis import linearise, predict, stability
    if (args.compare or args.figure) and not args.sweep:
        raise ConfigError("--compare and --figure need --sweep NAME")
    if args.frequency and not args.compare:
        raise ConfigError("--frequency needs --sweep NAME --compare DIR")
    if args.sweep:
        if args.law or args.set or args.fault:
            raise ConfigError("--sweep takes its points' parameters from the sweep: no --law, --set or --fault")
        result = predict.predict_sweep(args.sweep, block=args.block, params=args.params, compare=args.compare,
                                       progress=lambda text: print(text, file=sys.stderr, flush=True),
                                       frequency=args.frequency)
        if args.figure:
            from ..analysis import figures  # matplotlib: only when a figure is drawn (start-up time)
            result["figure"] = str(figures.draw(result, args.figure))
        if args.json:
            print(json.dumps(finite(result)))
        else:
            print(predict.text(result))
        return 0
    if not 0.5 <= args.gap <= 5.5:
        raise ConfigError(f"--gap {args.gap:g}: the hover's gap must be within 0.5..5.5 mm (the screws at 5.5 mm)")
    cfg = apply_sets(args.set, configuration.load(args.params), args.params)
    cfg = linearise.analysis_config(cfg, law=args.law, block=args.block if args.block is not None else 1)
    fault = stability.make_fault(args.fault, args.fault_channel, args.fault_value, as_gain=args.fault_as == "gain")
    with linearise.refusals():
        result = stability.analyse(cfg, fault, margins=not args.no_margins, base=configuration.load(args.params),
                                   gap=args.gap * 1e-3)
    if args.json:
        print(json.dumps(finite(result)))
    else:
        print(stability.text(result))
    return 0
