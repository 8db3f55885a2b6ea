"""Work-folder artefacts: their names, and JSON files written atomically (temporary file, then rename).

Every artefact a stage writes, in the work folder (``work/<Category>``) or in an output folder,
is named here once; so are the digest by which a stage tells that it is current and the one rule
by which it resumes (:func:`current`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import tempfile
import zipfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from artiaug.errors import ArtiaugError

T = TypeVar("T")

INGEST_FILE = "ingest.json"
"""The ingested objects, their kinematic groups and part matches (``ingest``)."""
DECOMPOSE_FILE = "decompose.json"
"""The decomposition's record: pieces per link, transfers, settings fingerprint (``decompose``)."""
PIECES_DIR = "pieces"
"""One ``<object>.npz`` of convex pieces per object (``decompose``)."""
CORRESPONDENCE_DIR = "correspondence"
"""Per reference, its pieces' counterparts in every other object (``decompose``)."""
MODEL_FILE = "bases.pt"
"""The fine-tuned basis network (``train``)."""
TRAIN_FILE = "train.json"
"""The fine-tuning record (``train``)."""
SYNC_DIR = "sync"
"""One ``<reference>.npz`` of maps, codes and code model per reference (``sync``)."""
SYNC_FILE = "sync.json"
"""The synchronization's record (``sync``)."""
REFERENCE_DIR = "references"
"""Each reference shot exported with its pieces, the baseline its samples are validated against."""
REPORT_FILE = "report.json"
"""In an output folder: the summary and every sample's record (``sample``, ``augment``)."""
SETTINGS_FILE = "settings.json"
"""In an output folder: the resolved settings of the run."""
REJECTED_DIR = "rejected"
"""In an output folder: the samples that failed, each with its ``validate.json``."""
SHEET_DIR = "contact_sheets"
"""In an output folder: one contact sheet per reference."""
ANIMATION_DIR = "animations"
"""In an output folder: the sweep animations (``<reference or sample>.gif``)."""
CARD_FILE = "README.md"
"""In an output folder: the dataset card (:mod:`artiaug.card`)."""
EVALUATION_FILE = "evaluation.json"
"""In an evaluation's output folder: every method's scores per seed, and their means."""
TUNE_DIR = "tune"
"""In a work folder: one work folder per fold of ``artiaug tune`` (``without-<shot>``)."""
TUNE_FILE = "tune.json"
"""In a tune's output folder: every candidate's score per fold, and the one chosen."""
INDEX_FILE = "index.jsonl"
"""In a dataset's output folder: one line per accepted asset of every category (:mod:`artiaug.stages.dataset`)."""


def digest(*parts: object) -> str:
    """SHA-256 (hex) of ``parts`` written as sorted JSON (anything JSON cannot hold as its ``str``):
    the fingerprint by which a stage tells that its inputs and settings have not changed."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


def file_digest(path: Path) -> str:
    """SHA-256 (hex) of the bytes of the file at ``path``."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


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


_UMASK = os.umask(0o022)
os.umask(_UMASK)


def atomic_file(path: Path, write: Callable[[Path], None]) -> Path:
    """``write(tmp)`` a temporary file beside ``path``, then rename it into place with the mode a
    plain ``open`` would have given it (the user's umask, not the temporary file's 0600); however
    the write ends (an error, an interrupt) the temporary file goes."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
    except OSError as exc:
        raise ArtiaugError(f"cannot write: {exc.strerror or exc}", path=path,
                           fix="check that the folder above it is a writable folder") from exc
    tmp = Path(name)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except OSError as exc:
        raise ArtiaugError(f"cannot write: {exc.strerror or exc}", path=path,
                           fix="check free space and permissions") from exc
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_json(path: Path, payload: Any) -> Path:
    """Write ``payload`` (dataclasses, paths and arrays allowed) as indented JSON, atomically."""
    text = json.dumps(_plain(payload), indent=2, sort_keys=False) + "\n"
    return atomic_file(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


WRITERS = {INGEST_FILE: "ingest", DECOMPOSE_FILE: "decompose", TRAIN_FILE: "train", SYNC_FILE: "sync",
           REPORT_FILE: "sample", SETTINGS_FILE: "augment", EVALUATION_FILE: "evaluate"}
"""The command that writes each JSON artefact, named when one is missing or broken."""


def read_json(path: Path) -> Any:
    """Read a JSON artefact; a missing or broken one names the stage to rerun."""
    path = Path(path)
    stage = f"'artiaug {WRITERS[path.name]}'" if path.name in WRITERS else "the stage that writes it"
    if not path.is_file():
        raise ArtiaugError("artefact is missing", path=path, fix=f"run {stage} first")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise ArtiaugError(f"artefact is not valid JSON ({exc})", path=path,
                           fix=f"delete it and rerun {stage}") from exc


def read_record(path: Path, parse: Callable[[Any], T]) -> T:
    """A JSON artefact read into its typed record by ``parse`` (a ``from_json``); a missing, broken, or
    outdated one (written with other fields: ``parse`` raises KeyError or TypeError) names the stage to rerun."""
    path = Path(path)
    data = read_json(path)
    try:
        return parse(data)
    except (KeyError, TypeError) as exc:
        raise ArtiaugError(f"record has other fields ({exc})", path=path,
                           fix=f"run 'artiaug {WRITERS.get(path.name, 'the stage that writes it')}' again") from exc


def intact(artefact: Path) -> bool:
    """Whether ``artefact`` is there and, an ``.npz``, a whole archive (a truncated one, left by a full disk
    or a killed copy, has lost the directory at its end)."""
    artefact = Path(artefact)
    return artefact.exists() and (artefact.suffix != ".npz" or zipfile.is_zipfile(artefact))


def current(record: Path, fingerprint: str, artefacts: Iterable[Path] = ()) -> dict | None:
    """The one resume rule of every stage: the stage's record file (``record``, JSON) as last written
    if it holds ``fingerprint`` (the :func:`digest` of the stage's inputs and settings) and every one
    of its ``artefacts`` is :func:`intact`; None (the stage must run) otherwise, a broken record included."""
    record = Path(record)
    if not record.is_file():
        return None
    try:
        previous = read_json(record)
    except ArtiaugError:
        return None
    if not isinstance(previous, dict) or previous.get("fingerprint") != fingerprint:
        return None
    return previous if all(intact(a) for a in artefacts) else None
