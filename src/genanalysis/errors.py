"""Errors that the command line reports as one line and a non-zero exit code."""

from __future__ import annotations

from pathlib import Path


class GenAnalysisError(Exception):
    """A problem the user can fix: bad input, a bad config, a missing stage output.

    ``str(err)`` is one line, ``"<path>: <problem>"`` when a path is given.
    """

    def __init__(self, problem: str, path: str | Path | None = None):
        self.problem = " ".join(str(problem).split())
        self.path = None if path is None else str(path)
        super().__init__(self.problem if self.path is None else f"{self.path}: {self.problem}")


class InputError(GenAnalysisError):
    """An input file or folder is missing, unreadable or malformed."""


class ConfigError(GenAnalysisError):
    """A config value is unknown, of the wrong type or out of range."""


class WorkspaceError(GenAnalysisError):
    """The workspace lacks what a stage needs, or holds something inconsistent."""


class TrainingError(GenAnalysisError):
    """Training cannot go on (e.g. a NaN loss); the last good checkpoint is kept."""
