"""Errors and warnings raised by pcshape.

Errors are raised where bad data enters (readers, argument checks) and say what
was received and what is wrong; the command line prints them as one line.
"""
from __future__ import annotations

import os


class InputError(ValueError):
    """Bad input: an unreadable or malformed file, or an unusable point array.

    The message names the file (when there is one) and the problem, in the form
    ``"FILE: what is wrong"``.

    Parameters
    ----------
    message : str
        What is wrong (kept as ``reason``).
    path : str or path-like, optional
        The file it is wrong with (kept as ``path``; prefixed to the message).
    """

    def __init__(self, message: str, path: str | os.PathLike | None = None):
        self.path = None if path is None else os.fspath(path)
        self.reason = message
        super().__init__(message if self.path is None else f"{self.path}: {message}")


class MemoryBudgetError(MemoryError):
    """A request would allocate more than the configured memory budget.

    Raised up front, before the allocation, with the size, the budget and a way out.
    """


class MissingDependency(ImportError):
    """An optional dependency a requested method needs is not installed (the message says
    which ``pip install`` brings it)."""


class PcshapeWarning(UserWarning):
    """Usable input that needed cleaning (e.g. NaN points dropped), or a clamped parameter."""
