"""Work-folder artefacts: JSON files written atomically (temporary file, then rename)."""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from artiaug.errors import ArtiaugError


def _plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {k: _plain(v) for k, v in dataclasses.asdict(obj).items()}
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def write_json(path: Path, payload: Any) -> Path:
    """Write ``payload`` (dataclasses, paths and arrays allowed) as indented JSON, atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(_plain(payload), fh, indent=2, sort_keys=False)
            fh.write("\n")
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise ArtiaugError(f"cannot write: {exc.strerror or exc}", path=path,
                           fix="check free space and permissions") from exc
    return path


def read_json(path: Path) -> Any:
    """Read a JSON artefact; a missing or broken one names the stage to rerun."""
    path = Path(path)
    if not path.is_file():
        raise ArtiaugError("artefact is missing", path=path, fix="run the stage that writes it first")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ArtiaugError(f"artefact is not valid JSON ({exc})", path=path,
                           fix="delete it and rerun the stage that writes it") from exc
