"""The exception family of artiaug.

Every error that bad input, a bad configuration or a failed write can cause is an
:class:`ArtiaugError`. Messages name the file, the element and what to do; the CLI
prints them as one line and exits non-zero.
"""

from __future__ import annotations

from pathlib import Path


class ArtiaugError(Exception):
    """Base of every error artiaug raises on purpose."""

    def __init__(self, message: str, *, path: Path | str | None = None, element: str | None = None,
                 fix: str | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self.element = element
        self.fix = fix
        parts = []
        if path is not None:
            parts.append(f"{path}")
        if element:
            parts.append(element)
        head = ": ".join(parts)
        text = f"{head}: {message}" if head else message
        if fix:
            text = f"{text} ({fix})"
        super().__init__(text)


class UrdfError(ArtiaugError):
    """A URDF that cannot be parsed or describes an invalid kinematic tree."""


class MeshError(ArtiaugError):
    """A mesh file that is missing, empty, non-finite, degenerate or outside its object folder."""


class DatasetError(ArtiaugError):
    """A dataset folder, object folder or category that cannot be used."""


class ExportError(ArtiaugError):
    """An asset that cannot be written."""


class ValidationError(ArtiaugError):
    """A simulator check that could not be run at all (a failed check is a report, not an error)."""
