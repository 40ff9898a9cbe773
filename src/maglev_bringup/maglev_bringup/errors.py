"""The errors of maglev_bringup: what a user can cause or meet, each a message of one line.

Every layer raises these; only the command line (:mod:`maglev_bringup.cli`) turns them into
the line ``maglev: error: <message>`` and the exit status 2. The message names what is wrong
(the file, the key, the node) and, where there is one, what to do.
"""
from __future__ import annotations


class MaglevError(Exception):
    """Base of the errors below: a problem the user can fix, told in one line."""


class ConfigError(MaglevError, ValueError):
    """A parameters file, or a launcher setting, that cannot be used."""


class ScenarioError(MaglevError, ValueError):
    """A scenario (name or YAML file) that cannot be used; the message names the file and the key."""


class BagError(MaglevError, ValueError):
    """A bag that cannot be written or read."""


class GraphError(MaglevError, RuntimeError):
    """The ROS 2 graph cannot be reached, did not answer, or refused a request."""


class ExperimentError(GraphError):
    """An experiment through the graph that could not be completed."""


class SweepError(MaglevError, ValueError):
    """A sweep that cannot be run as asked (bad spec file, unknown parameter or law, a table of another sweep).

    A point that fails (an invalid value, a numerical error) is not a SweepError: it gets its row in the
    sweep's table with the reason, and the sweep goes on.
    """


class FigureMissing(Exception):
    """A figure that cannot be drawn from the runs at hand (not a user error: the figure is skipped).

    The message says which run is missing; the report lists it.
    """
