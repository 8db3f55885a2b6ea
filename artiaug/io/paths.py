"""Resolving file references inside an object folder, refusing any that leave it."""

from __future__ import annotations

from pathlib import Path, PurePosixPath

from artiaug.errors import ExportError, MeshError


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


def keep_apart(output: Path, option: str, inputs: dict[str, Path | None], *, may_hold: bool = False,
               file: bool = False) -> None:
    """Refuse an ``output`` folder (a ``file``, where it is one; named by ``option``) that is one of
    ``inputs`` (option -> folder), lies inside one, or (unless ``may_hold``: a folder that is only added
    to, never replaced) holds one: writing into it would mix with what is read, replacing it would delete it.

    Raises :class:`ExportError` naming both folders and options; inputs that are None are skipped.
    """
    out = Path(output).resolve()
    for name, folder in inputs.items():
        if folder is None:
            continue
        src = Path(folder).resolve()
        if out == src:
            how = "is"
        elif out.is_relative_to(src):
            how = "lies inside"
        elif src.is_relative_to(out) and not may_hold:
            how = "holds"
        else:
            continue
        where = "outside it" if may_hold or file else "outside it and not above it"
        raise ExportError(f"{how} the {name} folder {src}" if how != "is" else f"is the {name} folder",
                          path=out, element=option, fix=f"choose a {option} {'file' if file else 'folder'} {where}")
