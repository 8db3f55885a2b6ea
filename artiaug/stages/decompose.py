"""The decompose stage: convex pieces per link (cached), and correspondence between the objects of each group."""

from __future__ import annotations

import os
import time
from collections import Counter
from concurrent.futures import as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from artiaug.asset import Asset, Joint
from artiaug.decompose.convex import (
    DecomposeConfig,
    LinkMesh,
    cache_key,
    decompose_mesh,
    link_mesh,
    sample_outer_surface,
    sample_surface,
)
from artiaug.decompose.correspond import (
    Box,
    best_mirror,
    best_pose,
    majority,
    own_piece,
    part_label,
    refine_affine,
    transfer,
)
from artiaug.ingest import Group, parts
from artiaug.io.dataset import load_object
from artiaug.io.pieces import (
    ObjectPieces,
    PairCorrespondence,
    read_cached,
    write_cached,
    write_correspondence,
    write_object_pieces,
)
from artiaug.io.workfolder import (
    CORRESPONDENCE_DIR,
    DECOMPOSE_FILE,
    PIECES_DIR,
    current,
    digest,
    intact,
    read_record,
    write_json,
)
from artiaug.simready import Hull
from artiaug.stages import Progress, seeded_rng
from artiaug.stages.engine import Pool
from artiaug.stages.ingest import read_ingest
from artiaug.transforms import apply, invert


@dataclass
class LinkPieces:
    """The convex pieces of one link (object frame at rest), their cache key, how they were obtained,
    and the link's welded mesh they were cut from."""

    object_id: str
    link: str
    faces: int
    pieces: list[Hull]
    seconds: float
    cached: bool
    key: str
    mesh: LinkMesh = field(repr=False)


def _run_coacd(mesh: LinkMesh, config: DecomposeConfig, diagonal: float) -> tuple[list[Hull], float]:
    start = time.perf_counter()
    pieces = decompose_mesh(mesh, config, diagonal)
    return pieces, time.perf_counter() - start


def link_pieces(assets: list[Asset], config: DecomposeConfig, jobs: int | None = None,
                progress: Progress | None = None, only: set[str] | None = None) -> list[LinkPieces]:
    """Convex pieces of every link with geometry (of the links in ``only``), from the cache where it has them.

    Cache misses run CoACD in ``jobs`` worker processes (default: one per CPU),
    largest meshes first; each result is cached as soon as it arrives. An interrupt (Ctrl-C,
    SIGTERM) kills the workers at once instead of waiting for the queued links: what finished is
    in the cache, and a rerun resumes from it.
    """
    done: list[LinkPieces] = []
    todo: list[tuple[Asset, str, float, str, LinkMesh]] = []
    for asset in assets:
        diagonal = asset.bbox_diagonal()
        for name in asset.links:
            if only is not None and name not in only:
                continue
            mesh = link_mesh(asset, name)
            if not len(mesh.faces):
                continue
            key = cache_key(mesh, config, diagonal)
            cached = read_cached(key)
            if cached is not None:
                done.append(LinkPieces(asset.object_id, name, len(mesh.faces), cached, 0.0, True, key, mesh))
                if progress:
                    progress(f"{asset.object_id}/{name}")
            else:
                todo.append((asset, name, diagonal, key, mesh))
    todo.sort(key=lambda t: -len(t[4].faces))
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo)))

    def finish(item: tuple[Asset, str, float, str, LinkMesh], pieces: list[Hull], seconds: float) -> None:
        asset, name, _, key, mesh = item
        write_cached(key, pieces)
        done.append(LinkPieces(asset.object_id, name, len(mesh.faces), pieces, seconds, False, key, mesh))
        if progress:
            progress(f"{asset.object_id}/{name}")

    if jobs == 1:
        for item in todo:
            finish(item, *_run_coacd(item[4], config, item[2]))
    elif todo:
        pool = Pool(jobs)
        try:
            futures = {pool.submit(_run_coacd, item[4], config, item[2]): item for item in todo}
            for future in as_completed(futures):
                finish(futures[future], *future.result())
        except BaseException:  # an interrupt or a failed link: stop now, not after the queued links
            pool.close(abort=True)
            raise
        pool.close()
    order = {(a.object_id, name): (i, k) for i, a in enumerate(assets) for k, name in enumerate(a.links)}
    return sorted(done, key=lambda lp: order[(lp.object_id, lp.link)])


def pieces_in_link_frames(asset: Asset, pieces: dict[str, list[Hull]]) -> dict[str, list[Hull]]:
    """Pieces moved from the object frame at rest into each link's own frame."""
    frames = asset.link_transforms()
    return {name: [Hull(apply(invert(frames[name]), h.vertices), h.faces) for h in pieces.get(name, [])]
            for name in asset.links}


@dataclass
class TransferRecord:
    """One ordered pair of a group: the reference's pieces carried onto ``other``.

    ``flagged`` are the pieces whose counterpart was empty or tiny before the top-up;
    ``labels_agree``/``labels_compared`` count pieces whose majority part name
    matches their counterpart's, and ``disagree`` lists the compared pieces whose
    names differ: (position in the pair's list of pieces, like ``flagged``; the
    piece's part name; its counterpart's). ``posed`` gives the joints of ``other`` set away from
    their stored pose (0) so its parts match the reference's at rest (radians or metres).
    """

    reference: str
    other: str
    pieces: int
    flagged: list[int]
    empty: list[int]
    labels_agree: int
    labels_compared: int
    disagree: list[tuple[int, str, str]]
    posed: dict[str, float] = field(default_factory=dict)


@dataclass
class DecomposeSummary:
    """What ``decompose`` made; written as ``decompose.json``."""

    category: str
    config: DecomposeConfig
    links: list[LinkPieces]
    transfers: list[TransferRecord]
    seconds_pieces: float
    seconds_transfer: float

    def agreement(self) -> float | None:
        """Share of compared pieces whose majority part name matches their counterpart's."""
        compared = sum(t.labels_compared for t in self.transfers)
        return sum(t.labels_agree for t in self.transfers) / compared if compared else None

    def disagreements(self) -> Counter[tuple[str, str]]:
        """How often each (piece's part name, counterpart's part name) disagreement occurs."""
        return Counter((mine, theirs) for t in self.transfers for _, mine, theirs in t.disagree)


@dataclass
class LinkRecord:
    """One link's decomposition as ``decompose.json`` records it: faces of its mesh, pieces, seconds,
    and whether the pieces came from the cache."""

    object_id: str
    link: str
    faces: int
    pieces: int
    seconds: float
    cached: bool


@dataclass
class DecomposeRecord:
    """``decompose.json``: the category, the settings (``config``, as :class:`DecomposeConfig` fields)
    and their :func:`_fingerprint`, seconds spent on pieces and on transfers, the part-name agreement
    of the transfers (None where none was compared), every link and every transfer."""

    category: str
    config: dict
    fingerprint: str
    seconds_pieces: float
    seconds_transfer: float
    label_agreement: float | None
    links: list[LinkRecord]
    transfers: list[TransferRecord]

    @classmethod
    def from_json(cls, data: dict) -> DecomposeRecord:
        """The record as :func:`~artiaug.io.workfolder.read_json` gives it back; raises KeyError or
        TypeError where it was written with other fields."""
        return cls(**{**data, "links": [LinkRecord(**lp) for lp in data["links"]],
                      "transfers": [TransferRecord(**{**t, "disagree": [tuple(d) for d in t["disagree"]]})
                                    for t in data["transfers"]]})


def read_decompose(work: Path) -> DecomposeRecord:
    """The ``decompose.json`` of a work folder; a missing or outdated one names the command that writes it."""
    return read_record(Path(work) / DECOMPOSE_FILE, DecomposeRecord.from_json)


def _object_pieces(asset: Asset, found: list[LinkPieces], config: DecomposeConfig) -> ObjectPieces:
    """The decompose artefact of one object: its pieces and seeded surface samples per link."""
    links = [name for name in asset.links if asset.links[name].visuals]
    mine = {lp.link: lp for lp in found if lp.object_id == asset.object_id}  # links with faces
    pieces, piece_link, samples, sample_link, labels = [], [], [], [], []
    for i, name in enumerate(links):
        if name not in mine:
            continue
        mesh = mine[name].mesh
        for hull in mine[name].pieces:
            pieces.append(hull)
            piece_link.append(i)
        rng = seeded_rng(config.seed, f"{asset.object_id}/{name}")
        draw = sample_outer_surface if config.outer_only else sample_surface
        points, face = draw(mesh.vertices, mesh.faces, config.samples, rng)
        names = np.array([part_label(n) or "" for n in mesh.visual_names], dtype=str)
        samples.append(points)
        sample_link.append(np.full(len(points), i, dtype=np.int64))
        labels.append(names[mesh.face_visual[face]])
    return ObjectPieces(asset.object_id, links, pieces, np.array(piece_link, dtype=np.int64),
                        np.concatenate(samples) if samples else np.zeros((0, 3)),
                        np.concatenate(sample_link) if sample_link else np.zeros(0, dtype=np.int64),
                        np.concatenate(labels) if labels else np.zeros(0, dtype=str))


def _part_links(asset: Asset, tops: list[str]) -> list[list[str]]:
    """For each matched part (given by its top link), the links welded into it."""
    by_top = {p.top: p.links for p in parts(asset)}
    return [by_top[t] for t in tops]


POSE_STEPS = 25
"""Joint values tried across a joint's range when posing a part against the reference's (then refined)."""


def _pose_values(joint: Joint, steps: int = POSE_STEPS) -> np.ndarray:
    """The values of ``joint`` to try: a grid over its range, with 0 (the stored pose) first."""
    if joint.type == "continuous":
        grid = np.linspace(-np.pi, np.pi, steps, endpoint=False)
    elif joint.upper > joint.lower:
        grid = np.linspace(joint.lower, joint.upper, steps)
    else:
        grid = np.zeros(0)
    return np.concatenate([[0.0], grid[np.abs(grid) > 1e-9]])


def _posed_part(asset: Asset, samples: np.ndarray, top: str, q: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) surface ``samples`` of the part under ``top`` (object frame at rest) moved to the state ``q``,
    and the (4, 4) object-frame motion that does it."""
    motion = asset.link_transforms(q)[top] @ invert(asset.link_transforms()[top])
    return apply(motion, samples), motion


def _pose(reference: np.ndarray, asset: Asset, samples: np.ndarray, top: str, q: dict[str, float],
          box: Box, mirror: np.ndarray) -> float:
    """The value of the joint above ``top`` (a part of ``asset``, ``samples`` its surface samples at rest)
    at which the part, its ancestors in the state ``q``, best overlays the reference's part (``reference``
    normalised by the reference's root box; ``box`` the other's root box, ``mirror`` the root parts'
    reflection): see :func:`best_pose`."""
    joint = asset.parent_joint(top)
    if joint is None or not joint.movable:
        return 0.0
    values = _pose_values(joint)

    def candidates(vals: np.ndarray) -> list[np.ndarray]:
        return [box.normalise(_posed_part(asset, samples, top, {**q, joint.name: float(v)})[0]) for v in vals]

    k = best_pose(reference, candidates(values), 0, mirror)
    if k == 0:
        return 0.0
    step = float(np.abs(np.diff(np.sort(values))).max())
    fine = np.concatenate([[0.0], values[k] + np.linspace(-step, step, 9)])
    if joint.type != "continuous":
        fine = np.clip(fine, min(joint.lower, 0.0), max(joint.upper, 0.0))
    return float(fine[best_pose(reference, candidates(fine), 0, mirror)])


def _transfers(group: Group, assets: dict[str, Asset], items: dict[str, ObjectPieces],
               config: DecomposeConfig, work: Path) -> list[TransferRecord]:
    """Every member in turn as reference, its pieces carried onto every other member, part by part, the other
    member's parts first posed to match the reference's at rest (see :func:`best_pose`)."""
    links = {m: _part_links(assets[m], group.matches[m]) for m in group.members}
    records = []
    for ref in group.members:
        r = items[ref]
        for other in group.members:
            if other == ref:
                continue
            o = items[other]
            piece_ids, indices, primary, transforms, disagree, compared = [], [], [], [], [], 0
            poses: list[float] = []
            state: dict[str, float] = {}
            roots = []
            for item, part_links in ((r, links[ref][0]), (o, links[other][0])):
                rows = np.flatnonzero(np.isin(item.sample_link, [item.links.index(n) for n in part_links
                                                                   if n in item.links]))
                roots.append(item.samples[rows])
            boxes = [Box.around(x) if len(x) else None for x in roots]
            root_mirror = (best_mirror(boxes[0].normalise(roots[0]), boxes[1].normalise(roots[1]))
                           if boxes[0] and boxes[1] else np.ones(3))
            for k, (ref_links, other_links) in enumerate(zip(links[ref], links[other], strict=True)):
                ids = np.flatnonzero(np.isin(r.piece_link, [r.links.index(n) for n in ref_links if n in r.links]))
                own = np.flatnonzero(np.isin(r.sample_link, [r.links.index(n) for n in ref_links if n in r.links]))
                theirs = np.flatnonzero(np.isin(o.sample_link,
                                                [o.links.index(n) for n in other_links if n in o.links]))
                top = group.matches[other][k]
                joint = assets[other].parent_joint(top)
                if k and joint is not None and len(own) and len(theirs) and boxes[0] and boxes[1]:
                    state[joint.name] = _pose(boxes[0].normalise(r.samples[own]), assets[other], o.samples[theirs],
                                              top, state, boxes[1], root_mirror)
                if not len(ids) or not len(own) or not len(theirs):
                    continue
                posed, motion = _posed_part(assets[other], o.samples[theirs], top, state)
                hulls = [r.pieces[i] for i in ids]
                ref_box = Box.around(r.samples[own])
                ref_points = ref_box.normalise(r.samples[own])
                other_box = Box.around(posed)
                other_points = other_box.normalise(posed)
                mirror = best_mirror(ref_points, other_points)
                other_points = refine_affine(ref_points, other_points * mirror)
                reflect = np.eye(4)  # the mirror about the posed part's box centre
                reflect[:3, :3] = np.diag(mirror)
                reflect[:3, 3] = other_box.centre - mirror * other_box.centre
                labels = own_piece(r.samples[own], hulls)
                there = transfer(ref_points, labels, len(hulls), other_points, config.min_points,
                                 [ref_box.normalise(h.vertices) for h in hulls])
                for m in range(len(hulls)):
                    mine = majority(r.sample_labels[own], np.flatnonzero(labels == m))
                    counterpart = majority(o.sample_labels[theirs], there.indices[m])
                    if mine and counterpart:
                        compared += 1
                        if mine != counterpart:
                            disagree.append((len(piece_ids) + m, mine, counterpart))
                piece_ids.extend(ids.tolist())
                indices.extend(theirs[i] for i in there.indices)
                primary.extend(there.primary.tolist())
                transforms.extend([reflect @ motion] * len(ids))
                poses.extend([state.get(joint.name, 0.0) if k and joint is not None else 0.0] * len(ids))
            primary_arr = np.array(primary, dtype=np.int64)
            write_correspondence(work, PairCorrespondence(
                ref, other, np.array(piece_ids, dtype=np.int64), indices, primary_arr,
                np.array(transforms, dtype=np.float64).reshape(-1, 4, 4), np.array(poses, dtype=np.float64)))
            records.append(TransferRecord(
                ref, other, len(piece_ids), flagged=[int(m) for m in np.flatnonzero(primary_arr < config.min_points)],
                empty=[int(m) for m in np.flatnonzero(primary_arr == 0)],
                labels_agree=compared - len(disagree), labels_compared=compared, disagree=disagree,
                posed={name: round(v, 4) for name, v in state.items() if v}))
    return records


CORRESPONDENCE_VERSION = 2
"""Bumped when the correspondence changes meaning (2: the other object's parts posed against the reference's)."""


def _fingerprint(config: DecomposeConfig, found: list[LinkPieces], groups: list[dict]) -> str:
    """Digest of everything the artefacts of ``decompose`` depend on: settings, piece keys, groups."""
    return digest({"version": CORRESPONDENCE_VERSION, "config": asdict(config),
                   "links": [[lp.object_id, lp.link, lp.key] for lp in found], "groups": groups})


def _up_to_date(work: Path, fingerprint: str, found: list[LinkPieces]) -> list[TransferRecord] | None:
    """The transfers of the last run if it is :func:`~artiaug.io.workfolder.current` for ``fingerprint``
    with every piece and correspondence file it wrote."""
    pieces = [work / PIECES_DIR / f"{o}.npz" for o in {lp.object_id for lp in found}]
    previous = current(work / DECOMPOSE_FILE, fingerprint, pieces)
    if previous is None:
        return None
    try:
        transfers = DecomposeRecord.from_json(previous).transfers
    except (KeyError, TypeError):  # written by a version that recorded other fields
        return None
    files = [work / CORRESPONDENCE_DIR / t.reference / f"{t.other}.npz" for t in transfers]
    return transfers if all(intact(f) for f in files) else None


def decompose(work: Path, config: DecomposeConfig | None = None, jobs: int | None = None,
              progress: Progress | None = None, members: list[str] | None = None) -> DecomposeSummary:
    """Convex pieces for every link of every ingested object, and their correspondence within each group.

    Reads ``ingest.json``; writes ``pieces/``, ``correspondence/`` and
    ``decompose.json``. ``members`` restricts the work to those objects (a
    training split). Pieces come from the cache where it has them, and a work
    folder whose artefacts already match the objects and settings is left as it is.
    """
    config = config or DecomposeConfig()
    work = Path(work)
    ingested = read_ingest(work)
    if members is not None:
        ingested = ingested.only(set(members))
    assets = {object_id: load_object(folder) for object_id, folder in ingested.folders.items()}
    start = time.perf_counter()
    found = link_pieces(list(assets.values()), config, jobs, progress)
    seconds_pieces = time.perf_counter() - start
    fingerprint = _fingerprint(config, found, [asdict(g) for g in ingested.groups])
    start = time.perf_counter()
    transfers = _up_to_date(work, fingerprint, found)
    if transfers is None:
        items = {}
        for object_id, asset in assets.items():
            items[object_id] = _object_pieces(asset, found, config)
            write_object_pieces(work, items[object_id])
        transfers = []
        for g in ingested.groups:
            transfers.extend(_transfers(g, assets, items, config, work))
    summary = DecomposeSummary(ingested.category, config, found, transfers, seconds_pieces,
                               time.perf_counter() - start)
    write_json(work / DECOMPOSE_FILE, DecomposeRecord(
        summary.category, asdict(config), fingerprint, seconds_pieces, summary.seconds_transfer, summary.agreement(),
        [LinkRecord(lp.object_id, lp.link, lp.faces, len(lp.pieces), lp.seconds, lp.cached) for lp in found],
        transfers))
    return summary
