"""Errors of the sweep subpackage."""
from __future__ import annotations


class SweepError(ValueError):
    """A sweep that cannot be run as asked (bad spec file, unknown parameter or law, a table of another sweep).

    A user error: ``maglev`` prints its one-line message as ``maglev: error: ...`` and exits with status 2
    (it is a ValueError, which ``maglev_bringup.cli.main`` handles so). A point that fails (an invalid value, a
    numerical error) is *not* a SweepError: it gets its row in the table with the reason.
    """
