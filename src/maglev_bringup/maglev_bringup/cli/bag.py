"""`maglev bag info|check BAG`, `maglev bag recover BAG [--out DIR]`: a bag's topics and whether it is whole, or a
bag rebuilt after a hard kill."""
from __future__ import annotations

from ..results.bag import bag_info, recover_bag
from ..results.completeness import check_blocks


def add_parser(sub) -> None:
    """Add `maglev bag` to the subparsers `sub`."""
    b = sub.add_parser("bag", help="a bag's topics and counts, or a bag rebuilt after its recorder was killed hard")
    b.add_argument("action", choices=("info", "check", "recover"), help="info: topics, types and message counts, "
                   "and whether every block of the run is there; check: only that (exit status 1 when blocks are "
                   "missing, each topic and time span named); recover: rebuild a bag whose recorder was killed "
                   "hard (no metadata.yaml)")
    b.add_argument("bag", help="rosbag2 directory")
    b.add_argument("--out", help="recover: the output bag (default: BAG_recovered)")
    b.set_defaults(func=run)


def run(args) -> int:
    """`maglev bag`."""
    if args.action in ("info", "check"):
        if args.action == "info":
            for topic, (msgtype, count) in sorted(bag_info(args.bag).items()):
                print(f"{topic:40s} {msgtype:40s} {count:8d}")
        check = check_blocks(args.bag)
        print(f"{args.bag}: {check.summary()}")
        for line in check.lines()[1:] if not check.whole else []:
            print(f"  {line}")
        return 0 if check.whole or args.action == "info" else 1
    else:
        out, n = recover_bag(args.bag, args.out)
        print(f"recovered {n} messages into {out}")
    return 0
