"""Exceptions raised by flatrack.

Every error a user can cause by input (a scenario file, a model file, an
expression) derives from :class:`FlatrackError`, so that the command line can
turn it into one clear line and a non-zero exit status without a traceback.
"""

from __future__ import annotations


class FlatrackError(Exception):
    """Base class of all errors caused by user input."""


class ExpressionError(FlatrackError, ValueError):
    """A math expression given as text could not be parsed or is not allowed."""


class ScenarioError(FlatrackError, ValueError):
    """A scenario (or model) file is unreadable, malformed or out of range.

    Parameters
    ----------
    source : str
        The file path (or ``"<dict>"`` for in-memory scenarios).
    key : str
        Dotted key path that is wrong, e.g. ``"controller.kp"``; empty for the
        whole file.
    message : str
        What is wrong, in a few words.
    """

    def __init__(self, source: str, key: str, message: str):
        self.source = str(source)
        self.key = key
        self.message = message
        where = f"{self.source}: {key}: " if key else f"{self.source}: "
        super().__init__(where + message)
