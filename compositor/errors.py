"""Errors users can act on.

A :class:`RainifyError` is a user error: the CLI prints its message as one line on
stderr and exits with status 2, without a traceback. Anything else is a bug and keeps
its traceback.
"""

from __future__ import annotations

import os


class RainifyError(Exception):
    """A problem with the user's input or settings, reported as one line."""

    exit_code = 2


class InputError(RainifyError):
    """A problem with one input file; the message names the file.

    Parameters
    ----------
    path : str or os.PathLike
        The file (or pattern) that is wrong.
    problem : str
        What is wrong with it, and where it helps, the fix.
    """

    def __init__(self, path: str | os.PathLike, problem: str):
        self.path = os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class SettingsError(RainifyError):
    """A setting (flag, job-file key, API argument) that is out of range or inconsistent."""


class RainifyWarning(UserWarning):
    """Something the user should know that does not stop the render (e.g. holes in the depth)."""
