"""Files of the decompose stage: the content-addressed piece cache and the work-folder artefacts.

Layout under the work folder::

    pieces/<object_id>.npz             convex pieces per link and surface samples per link
    correspondence/<ref>/<other>.npz   for each piece of <ref>, sample indices into <other>'s samples

Every array is in the object frame at rest, float64 metres. Files are written
to a temporary name and renamed into place.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from artiaug.errors import ArtiaugError
from artiaug.io.workfolder import CORRESPONDENCE_DIR, PIECES_DIR, atomic_file
from artiaug.simready import Hull


def cache_dir() -> Path:
    """``$ARTIAUG_CACHE``, else ``$XDG_CACHE_HOME/artiaug``, else ``~/.cache/artiaug``."""
    if os.environ.get("ARTIAUG_CACHE"):
        return Path(os.environ["ARTIAUG_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "artiaug"


def save_npz(path: Path, **arrays: np.ndarray) -> None:
    """Write ``arrays`` to ``path`` (.npz), atomically."""

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            try:
                np.savez(fh, **arrays)
            except ValueError as exc:
                # an interrupt inside an array's write leaves its zip entry open, and closing the zip
                # then raises this ValueError in the interrupt's place: the interrupt is what happened
                if isinstance(exc.__context__, BaseException) and not isinstance(exc.__context__, Exception):
                    raise exc.__context__ from None
                raise

    atomic_file(path, write)


def load_npz(path: Path, stage: str = "decompose") -> dict[str, np.ndarray]:
    """The arrays of an .npz artefact; a missing or broken one names the ``stage`` that writes it."""
    if not path.is_file():
        raise ArtiaugError("artefact is missing", path=path, fix=f"run 'artiaug {stage}' first")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:  # truncated, or not an .npz at all
        raise ArtiaugError(f"artefact is unreadable ({exc})", path=path,
                           fix=f"delete it and rerun 'artiaug {stage}'") from exc


def _pack(hulls: list[Hull]) -> dict[str, np.ndarray]:
    sizes_v = [len(h.vertices) for h in hulls]
    sizes_f = [len(h.faces) for h in hulls]
    return {"vertices": np.concatenate([h.vertices for h in hulls]) if hulls else np.zeros((0, 3)),
            "faces": np.concatenate([h.faces for h in hulls]).astype(np.int64) if hulls
            else np.zeros((0, 3), dtype=np.int64),
            "vertex_offsets": np.concatenate([[0], np.cumsum(sizes_v)]).astype(np.int64),
            "face_offsets": np.concatenate([[0], np.cumsum(sizes_f)]).astype(np.int64)}


def _unpack(data: dict[str, np.ndarray]) -> list[Hull]:
    vo, fo = data["vertex_offsets"], data["face_offsets"]
    return [Hull(data["vertices"][vo[i]:vo[i + 1]].astype(np.float64), data["faces"][fo[i]:fo[i + 1]].astype(np.int64))
            for i in range(len(vo) - 1)]


def read_cached(key: str, root: Path | None = None) -> list[Hull] | None:
    """Pieces cached under ``key``, or ``None`` when absent or unreadable."""
    path = (root or cache_dir()) / "pieces" / f"{key}.npz"
    if not path.is_file():
        return None
    try:
        return _unpack(load_npz(path))
    except (ArtiaugError, KeyError, IndexError):  # unreadable, or written without the arrays: a miss
        return None


def write_cached(key: str, pieces: list[Hull], root: Path | None = None) -> None:
    """Store ``pieces`` under ``key``."""
    save_npz((root or cache_dir()) / "pieces" / f"{key}.npz", **_pack(pieces))


@dataclass
class ObjectPieces:
    """The decompose artefact of one object.

    Attributes:
        object_id: the object.
        links: link names, in the object's order.
        pieces: every convex piece, link by link, object frame at rest, metres.
        piece_link: (M,) int64 index into ``links`` of each piece.
        samples: (S, 3) float64 surface points of every link, object frame at rest, metres.
        sample_link: (S,) int64 index into ``links`` of each sample.
        sample_labels: (S,) str part name of each sample (``""`` where the visual is unnamed).
    """

    object_id: str
    links: list[str]
    pieces: list[Hull]
    piece_link: np.ndarray
    samples: np.ndarray
    sample_link: np.ndarray
    sample_labels: np.ndarray

    def link_pieces(self, link: str) -> list[Hull]:
        """The pieces of one link."""
        i = self.links.index(link)
        return [h for h, k in zip(self.pieces, self.piece_link, strict=True) if k == i]


def write_object_pieces(work: Path, item: ObjectPieces) -> Path:
    """Write ``pieces/<object_id>.npz`` under ``work``."""
    path = Path(work) / PIECES_DIR / f"{item.object_id}.npz"
    save_npz(path, links=np.array(item.links, dtype=str), piece_link=item.piece_link, **_pack(item.pieces),
             samples=item.samples, sample_link=item.sample_link, sample_labels=item.sample_labels.astype(str))
    return path


def read_object_pieces(work: Path, object_id: str) -> ObjectPieces:
    """Read ``pieces/<object_id>.npz`` under ``work``."""
    data = load_npz(Path(work) / PIECES_DIR / f"{object_id}.npz")
    return ObjectPieces(object_id, [str(n) for n in data["links"]], _unpack(data), data["piece_link"],
                        data["samples"], data["sample_link"], data["sample_labels"])


@dataclass
class PairCorrespondence:
    """Pieces of ``reference`` carried onto ``other``.

    Attributes:
        pieces: (M,) int64 indices into the reference's :attr:`ObjectPieces.pieces`.
        indices: per piece, (n_m,) int64 indices into ``other``'s :attr:`ObjectPieces.samples`, never empty.
        primary: (M,) int64 samples for which the piece was the best one, before the top-up
            that keeps every counterpart non-empty.
        transforms: (M, 4, 4) map from ``other``'s object frame at rest to the handedness
            in which its part best matches the reference's (an axis reflection about
            the centre of the part's box; the identity for most pairs), after the motion that
            poses the other's part as the reference's is at rest.
        poses: (M,) the value of the joint above each piece's counterpart part in ``other`` at
            which it was taken (radians or metres; 0 for the stored pose and the root part).
    """

    reference: str
    other: str
    pieces: np.ndarray
    indices: list[np.ndarray]
    primary: np.ndarray
    transforms: np.ndarray
    poses: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def matched(self, min_points: int) -> np.ndarray:
        """(M,) bool: the pieces with a counterpart of their own kind, at least ``min_points`` of the other
        object's samples nearest to them; the others' counterparts were topped up with samples of other
        pieces (the other object has nothing of theirs: a button it lacks, a knob it models inside its
        casing), so they are no shape to fit."""
        return self.primary >= min_points

    def counterpart(self, samples: np.ndarray, m: int) -> np.ndarray:
        """(n_m, 3) the counterpart of piece ``m`` among ``other``'s ``samples``, in the reference's handedness."""
        t = self.transforms[m]
        return samples[self.indices[m]] @ t[:3, :3].T + t[:3, 3]


def write_correspondence(work: Path, item: PairCorrespondence) -> Path:
    """Write ``correspondence/<reference>/<other>.npz`` under ``work``."""
    sizes = [len(i) for i in item.indices]
    path = Path(work) / CORRESPONDENCE_DIR / item.reference / f"{item.other}.npz"
    save_npz(path, pieces=item.pieces,
             indices=np.concatenate(item.indices) if item.indices else np.zeros(0, dtype=np.int64),
             offsets=np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64), primary=item.primary,
             transforms=item.transforms, poses=item.poses)
    return path


def read_correspondence(work: Path, reference: str, other: str) -> PairCorrespondence:
    """Read ``correspondence/<reference>/<other>.npz`` under ``work``."""
    path = Path(work) / CORRESPONDENCE_DIR / reference / f"{other}.npz"
    data = load_npz(path)
    if "poses" not in data:
        raise ArtiaugError("correspondence written by an older artiaug (no part poses)", path=path,
                           fix="rerun 'artiaug decompose' on this work folder")
    off = data["offsets"]
    return PairCorrespondence(reference, other, data["pieces"],
                              [data["indices"][off[i]:off[i + 1]] for i in range(len(off) - 1)], data["primary"],
                              data["transforms"], data["poses"])
