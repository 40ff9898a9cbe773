"""``maglev tune``: a law's k_p, k_d, input gain and filter cutoff chosen from the linearised loop, no simulation.

    maglev tune --law L [--block M] [--params F] [--set node.param=value ...] [--cutoffs F,F]
                [--gain-margin G] [--damping Z] [--objective delay|speed] [--json]

:func:`add_parser` adds the sub-command, :func:`run` turns its arguments into a call on
:func:`maglev_bringup.analysis.tune.tune` (the criterion and the search are described there and printed). stdout
holds the answer (with ``--json`` one JSON object, the last line: ``gains``, ``margins``, ``paper_margins``,
...); the search's progress goes to stderr; a user error is one line (``maglev: error: ...``, exit status 2).
"""
from __future__ import annotations

import json
import sys

from .. import config as configuration
from ..errors import ConfigError
from .overrides import apply_sets
from .stability import finite


def add_parser(sub) -> None:
    """Add `maglev tune` to the subparsers `sub`."""
    p = sub.add_parser("tune", help="choose a law's gains and filter cutoff from the linearised loop",
                       description="Choose k_p, k_d, the law's input gain and its filter's cutoff (the "
                                   "differentiator's omega_c; the MBC: the observer's low-pass) from the linearised "
                                   "loop, without simulation, by a stated criterion (stable; gain margins >= 2 at "
                                   "every magnet; least loop damping >= 0.3; then the largest delay margin; "
                                   "--gain-margin and --damping set the two bounds, --objective what it maximises), "
                                   "and print the choice and its margins beside the paper's.")
    p.add_argument("--law", required=True, help="the law to tune (mbc, mfc_v, mfc_F, mfc_u, mfc_i)")
    p.add_argument("--block", type=int, metavar="M", help="samples per control step (default 1: 32 kHz control)")
    p.add_argument("--params", metavar="FILE", help="parameters file (default: the package's maglev.yaml); its "
                                                    "values are the search's centre")
    p.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                   help="override one parameter (repeatable), e.g. --set controller.predict_horizon=0.0005")
    p.add_argument("--cutoffs", metavar="F,F,...", help="the filter cutoffs tried, as factors on the parameters "
                                                        "file's (default 0.71,1,1.41)")
    p.add_argument("--gain-margin", type=float, metavar="G",
                   help="the criterion's gain margin at every magnet, both ways, > 1 (default 2; +40 %% on a "
                        "magnet's current raises the loop gain in its direction by about 1.72)")
    p.add_argument("--damping", type=float, metavar="Z",
                   help="the criterion's least damping of a loop mode, in [0, 1) (default 0.3)")
    p.add_argument("--objective", choices=("delay", "speed"),
                   help="what the criterion maximises among the loops within its bounds: the delay margin "
                        "(default) or the speed of the designed error dynamics, k_p (then the delay margin)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line of stdout")
    p.set_defaults(func=run)


def run(args) -> int:
    """Run `maglev tune` with its parsed arguments; returns the exit status."""
    # the analysis (numba, scipy, python-control): imported when the command runs (start-up time)
    from ..analysis import linearise, tune
    tune.tuned(args.law)  # an unknown law, a bound out of range: one line before anything is built
    criterion = tune.Criterion(**{k: v for k, v in (("gain_margin", args.gain_margin), ("damping", args.damping),
                                                    ("objective", args.objective)) if v is not None})
    try:
        cutoffs = [float(x) for x in args.cutoffs.split(",")] if args.cutoffs else None
    except ValueError:
        raise ConfigError(f"--cutoffs {args.cutoffs!r}: factors separated by commas, e.g. 1,1.41") from None
    if cutoffs is not None and not all(0 < x < 100 for x in cutoffs):
        raise ConfigError(f"--cutoffs {args.cutoffs!r}: each factor must be in (0, 100)")
    cfg = apply_sets(args.set, configuration.load(args.params), args.params)
    cfg = linearise.analysis_config(cfg, law=args.law, block=args.block if args.block is not None else 1)
    with linearise.refusals():
        result = tune.tune(cfg, args.law, base=configuration.load(args.params),
                           progress=lambda text: print(text, file=sys.stderr, flush=True), cutoffs=cutoffs,
                           criterion=criterion)
    if args.json:
        print(json.dumps(finite(result)))
    else:
        print(tune.text(result))
    return 0
