"""Errors that carry the file (and line) they are about, so the CLI can print them in one line."""

from __future__ import annotations

from pathlib import Path


class JacquardError(Exception):
    """Base class of errors a user can act on; the CLI prints these without a traceback."""


class DataError(JacquardError):
    """Bad input data: a missing, truncated or malformed file."""

    def __init__(self, path: str | Path, message: str, line: int | None = None) -> None:
        self.path = str(path)
        self.line = line
        self.reason = message
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")


class UnknownSceneError(DataError):
    """A scene the dataset does not have (no ``grasps.txt`` under that name)."""


class SceneRebuildError(DataError):
    """A scene the dataset has but whose simulation cannot be rebuilt: no or a damaged scene record,
    a missing or damaged object-store entry, or (version-1 scenes) an original source that is gone
    or changed."""
