"""Resolving file references inside an object folder, refusing any that leave it."""

from __future__ import annotations

from pathlib import Path, PurePosixPath

from artiaug.errors import MeshError


def resolve_inside(reference: str, base: Path, root: Path, *, referrer: Path, element: str) -> Path:
    """Resolve ``reference`` (relative to folder ``base``) and require it to stay under ``root``.

    Absolute paths, ``package://`` and ``file://`` URLs, and ``..`` escapes raise
    :class:`MeshError` naming ``referrer`` (the file that holds the reference) and ``element``.
    """
    if "://" in reference:
        raise MeshError(f"URL '{reference}' is not supported", path=referrer, element=element,
                        fix="use a path relative to the object folder, e.g. textured_objs/part.obj")
    if PurePosixPath(reference).is_absolute() or Path(reference).is_absolute():
        raise MeshError(f"absolute path '{reference}' is not allowed", path=referrer, element=element,
                        fix="use a path relative to the object folder")
    resolved = (base / reference).resolve()
    root = root.resolve()
    if not resolved.is_relative_to(root):
        raise MeshError(f"path '{reference}' leaves the object folder {root}", path=referrer,
                        element=element, fix="keep every referenced file inside the object folder")
    return resolved
