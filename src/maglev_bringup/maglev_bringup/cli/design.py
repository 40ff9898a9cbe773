"""`maglev design`: design an algebraic differentiator (Appendix A); the work is maglev_control.design_cli."""
from __future__ import annotations

from maglev_control import design_cli


def add_parser(sub) -> None:
    """Add `maglev design` to the subparsers `sub`."""
    d = sub.add_parser("design", help="design an algebraic differentiator (Appendix A)")
    design_cli.add_arguments(d)
    d.set_defaults(func=design_cli.run)
