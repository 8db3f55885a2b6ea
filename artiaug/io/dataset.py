"""PartNet-Mobility folders: ``dataset/<id>/`` with ``mobility.urdf``, ``meta.json``, ``semantics.txt``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from artiaug.asset import Asset
from artiaug.errors import ArtiaugError, DatasetError
from artiaug.io.urdf import read_urdf

URDF_NAME = "mobility.urdf"


def read_meta(folder: Path) -> dict:
    """``meta.json`` of an object folder as a dict ({} if absent)."""
    path = folder / "meta.json"
    if not path.is_file():
        return {}
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"invalid JSON: {exc}", path=path, fix="repair or remove meta.json") from exc
    except RecursionError as exc:
        raise DatasetError("meta.json is nested too deeply to read", path=path,
                           fix="repair or remove meta.json") from exc
    except OSError as exc:
        raise DatasetError(f"cannot read meta.json: {exc.strerror or exc}", path=path,
                           fix="check its permissions") from exc
    if not isinstance(meta, dict):
        raise DatasetError("meta.json is not a JSON object", path=path, fix="repair or remove meta.json")
    category = meta.get("model_cat")
    if category is not None and not isinstance(category, str):
        raise DatasetError(f"model_cat is {json.dumps(category)[:40]}, not a category name", path=path,
                           element="model_cat", fix='write the category as a string, e.g. "Scissors"')
    return meta


def category_of(meta: dict) -> str:
    """The category a :func:`read_meta` record names (``model_cat``); "" where it names none (no
    meta.json, no ``model_cat``, null or empty)."""
    return meta.get("model_cat") or ""


def read_semantics(folder: Path) -> dict[str, tuple[str, str]]:
    """``semantics.txt`` lines ``link_0 hinge leg`` -> {link name: (motion, label)} ({} if absent)."""
    path = folder / "semantics.txt"
    if not path.is_file():
        return {}
    labels = {}
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        parts = line.split()
        if len(parts) >= 3:
            labels[parts[0]] = (parts[1], " ".join(parts[2:]))
    return labels


def load_object(folder: Path) -> Asset:
    """Read one PartNet-Mobility object folder into an :class:`Asset`."""
    folder = Path(folder).resolve()
    if not folder.is_dir():
        raise DatasetError("is not a folder", path=folder, fix="give a PartNet-Mobility object folder")
    urdf = folder / URDF_NAME
    if not urdf.is_file():
        raise DatasetError(f"no {URDF_NAME} in the object folder", path=folder,
                           fix="give a PartNet-Mobility object folder (dataset/<id>/)")
    meta = read_meta(folder)
    asset = read_urdf(urdf, folder)
    if not any(link.visuals for link in asset.links.values()):
        raise DatasetError("no link has any geometry: there is nothing to simulate", path=urdf,
                           element="<visual>", fix="give the links their visual meshes")
    for name, (motion, label) in read_semantics(folder).items():
        if name in asset.links:
            asset.links[name].motion = motion
            asset.links[name].label = label
    asset.object_id = folder.name
    asset.category = category_of(meta)
    asset.meta = meta
    return asset


@dataclass(frozen=True)
class Skip:
    """An object folder that was not taken, and why."""

    folder: Path
    reason: str


def find_objects(data: Path, category: str | None) -> tuple[list[Path], list[Skip]]:
    """Object folders under ``data`` (a ``dataset/`` folder or one object folder).

    With ``category``, only folders whose ``meta.json`` ``model_cat`` matches
    (case-insensitive) are returned; the others are skipped silently unless
    ``data`` is a single object, whose mismatch is an error.
    """
    data = Path(data).resolve()
    if not data.is_dir():
        raise DatasetError("does not exist or is not a folder", path=data,
                           fix="give a PartNet-Mobility dataset/ folder or one object folder")
    if (data / URDF_NAME).is_file():
        folders = [data]
    else:
        folders = sorted((p for p in data.iterdir() if p.is_dir()), key=_id_order)
    found: list[Path] = []
    skipped: list[Skip] = []
    for folder in folders:
        if not (folder / URDF_NAME).is_file():
            continue
        try:
            meta = read_meta(folder)
        except ArtiaugError as exc:
            skipped.append(Skip(folder, str(exc)))
            continue
        cat = category_of(meta)
        if category and cat.lower() != category.lower():
            if folders == [data]:
                raise DatasetError(f"object is a '{cat or 'unknown'}', not a '{category}'", path=data / "meta.json",
                                   element="model_cat", fix=f"pass --category {cat} or another object" if cat else
                                   'write its category in meta.json, e.g. {"model_cat": "Scissors"}')
            if not cat:  # of no category: perhaps of this one, so the user is told why it was not taken
                skipped.append(Skip(folder, "meta.json names no category (model_cat), so it is not taken as a "
                                            f"'{category}'"))
            continue
        found.append(folder)
    return found, skipped


def _id_order(path: Path) -> tuple[int, str]:
    return (int(path.name), "") if path.name.isdigit() else (1 << 62, path.name)
