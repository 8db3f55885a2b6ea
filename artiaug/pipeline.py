"""The work folder and the stages behind the CLI: ingest, decompose, convert, validate, demo data.

Each stage reads the previous stage's artefacts from the work folder
(``work/<Category>`` by default) and writes its own; the CLI only parses
options and prints what these functions return.
"""

from __future__ import annotations

import logging
import os
import tempfile
import time
import zlib
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Literal, get_args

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
from artiaug.demo import DEMO_CATEGORIES, make_demo_asset
from artiaug.demo.texture import write_texture
from artiaug.errors import ArtiaugError, DatasetError
from artiaug.ingest import Group, build_groups, parts
from artiaug.io.dataset import Skip, find_objects, load_object
from artiaug.io.export import write_asset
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
    INGEST_FILE,
    PIECES_DIR,
    digest,
    read_json,
    write_json,
)
from artiaug.simready import Hull, SimReadyAsset, SimReadyConfig, make_sim_ready
from artiaug.transforms import apply, invert
from artiaug.validate import AssetReport, Check, ValidateConfig, validate_asset
from artiaug.validate.trim import trim_limits, trim_record

log = logging.getLogger(__name__)

Collision = Literal["pieces", "hull"]
"""Collision geometry: convex pieces per link, or one hull per visual."""
COLLISION_MODES: tuple[str, ...] = get_args(Collision)

Progress = Callable[[str], None]


def default_work(category: str) -> Path:
    """``work/<Category>`` under the current folder."""
    return Path("work") / category


@dataclass
class ObjectRecord:
    """One ingested object: id, folder, links, joints (name, type, limits) and signature."""

    object_id: str
    folder: str
    category: str
    links: list[str]
    joints: list[dict]
    signature: str
    vertices: int
    faces: int


@dataclass
class IngestSummary:
    """What ``ingest`` took, skipped and grouped; written as ``ingest.json``."""

    category: str
    data: str
    objects: list[ObjectRecord] = field(default_factory=list)
    skipped: list[Skip] = field(default_factory=list)
    groups: list[Group] = field(default_factory=list)


def _record(asset: Asset, signature: str) -> ObjectRecord:
    meshes = [v.mesh for link in asset.links.values() for v in link.visuals]
    return ObjectRecord(
        object_id=asset.object_id, folder=str(asset.source.parent if asset.source else ""), category=asset.category,
        links=list(asset.links), signature=signature,
        joints=[{"name": j.name, "type": j.type, "parent": j.parent, "child": j.child,
                 "lower": j.lower, "upper": j.upper} for j in asset.joints],
        vertices=sum(len(m.vertices) for m in meshes), faces=sum(len(m.faces) for m in meshes))


def ingest(data: Path, category: str, work: Path, progress: Progress | None = None) -> IngestSummary:
    """Load every object of ``category`` under ``data``, group and match them, write ``ingest.json``.

    An object that fails to load is skipped with its reason; no object at all is an error.
    """
    folders, skipped = find_objects(data, category)
    assets: list[Asset] = []
    for folder in folders:
        if progress:
            progress(folder.name)
        try:
            assets.append(load_object(folder))
        except ArtiaugError as exc:
            log.warning("skipped %s: %s", folder, exc)
            skipped.append(Skip(folder, str(exc)))
    if not assets:
        raise DatasetError(f"no usable '{category}' objects found"
                           + (f" ({len(skipped)} skipped: {skipped[0].reason})" if skipped else ""),
                           path=data, element="meta.json model_cat",
                           fix="check the category name and the dataset folder")
    groups = build_groups(assets)
    by_id = {m: g.signature for g in groups for m in g.members}
    summary = IngestSummary(category=category, data=str(Path(data).resolve()),
                            objects=[_record(a, by_id[a.object_id]) for a in assets], skipped=skipped,
                            groups=groups)
    if len(groups) > 1:
        log.warning("%s objects of '%s' fall into %d kinematic groups; later stages use each group apart",
                    len(assets), category, len(groups))
    write_json(Path(work) / INGEST_FILE, summary)
    return summary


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


def _run_coacd(vertices: np.ndarray, faces: np.ndarray, config: DecomposeConfig,
               diagonal: float) -> tuple[list[Hull], float]:
    start = time.perf_counter()
    pieces = decompose_mesh(vertices, faces, config, diagonal)
    return pieces, time.perf_counter() - start


def link_pieces(assets: list[Asset], config: DecomposeConfig, jobs: int | None = None,
                progress: Progress | None = None, only: set[str] | None = None) -> list[LinkPieces]:
    """Convex pieces of every link with geometry (of the links in ``only``), from the cache where it has them.

    Cache misses run CoACD in ``jobs`` worker processes (default: one per CPU),
    largest meshes first; each result is cached as soon as it arrives.
    """
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from multiprocessing import get_context

    done: list[LinkPieces] = []
    todo: list[tuple[Asset, str, np.ndarray, np.ndarray, float, str, LinkMesh]] = []
    for asset in assets:
        diagonal = asset.bbox_diagonal()
        for name in asset.links:
            if only is not None and name not in only:
                continue
            mesh = link_mesh(asset, name)
            if not len(mesh.faces):
                continue
            key = cache_key(mesh.vertices, mesh.faces, config, diagonal)
            cached = read_cached(key)
            if cached is not None:
                done.append(LinkPieces(asset.object_id, name, len(mesh.faces), cached, 0.0, True, key, mesh))
                if progress:
                    progress(f"{asset.object_id}/{name}")
            else:
                todo.append((asset, name, mesh.vertices, mesh.faces, diagonal, key, mesh))
    todo.sort(key=lambda t: -len(t[3]))
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo)))

    def finish(item: tuple, pieces: list[Hull], seconds: float) -> None:
        asset, name, _, faces, _, key, mesh = item
        write_cached(key, pieces)
        done.append(LinkPieces(asset.object_id, name, len(faces), pieces, seconds, False, key, mesh))
        if progress:
            progress(f"{asset.object_id}/{name}")

    if jobs == 1:
        for item in todo:
            finish(item, *_run_coacd(item[2], item[3], config, item[4]))
    elif todo:
        with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(_run_coacd, item[2], item[3], config, item[4]): item for item in todo}
            for future in as_completed(futures):
                finish(futures[future], *future.result())
    order = {(a.object_id, name): (i, k) for i, a in enumerate(assets) for k, name in enumerate(a.links)}
    return sorted(done, key=lambda lp: order[(lp.object_id, lp.link)])


def pieces_in_link_frames(asset: Asset, pieces: dict[str, list[Hull]]) -> dict[str, list[Hull]]:
    """Pieces moved from the object frame at rest into each link's own frame."""
    frames = asset.link_transforms()
    return {name: [Hull(apply(invert(frames[name]), h.vertices), h.faces) for h in pieces.get(name, [])]
            for name in asset.links}


FINE_PIECES = DecomposeConfig(threshold=0.02, max_pieces=64)
"""What ``convert`` decomposes again with, for the links that the default pieces make collide in a sweep."""


def convert(object_dir: Path, out: Path, *, config: SimReadyConfig | None = None, force: bool = False,
            collision: str = "pieces", decompose_config: DecomposeConfig | None = None,
            refine: DecomposeConfig | None = FINE_PIECES, validate_config: ValidateConfig | None = None,
            jobs: int | None = None, trim: bool = False) -> Path:
    """Ingest one object folder and write it back, shape unchanged, as a sim-ready folder.

    ``collision`` is ``pieces`` (convex pieces of each link, from the cache or
    CoACD) or ``hull`` (one convex hull per visual mesh). With pieces and
    ``refine``, the asset is swept first (``validate_config``); the links of
    every body pair that penetrates beyond the tolerance are decomposed again
    with ``refine``, since coarse pieces bridge gaps that the meshes keep open.
    With ``trim``, joints whose sweep still penetrates have their limits trimmed
    to where contact begins (:func:`~artiaug.validate.trim.trim_limits`); ``meta.json``
    records what each gave up.
    """
    if collision not in COLLISION_MODES:
        raise ArtiaugError(f"unknown collision mode '{collision}'", element="--collision",
                           fix=f"use one of {', '.join(COLLISION_MODES)}")
    asset = load_object(object_dir)
    config = config or SimReadyConfig()
    provenance: dict = {"stage": "convert", "source": str(Path(object_dir).resolve()), "collision": collision}
    if collision == "hull":
        sim = make_sim_ready(asset, config)
    else:
        decompose_config = decompose_config or DecomposeConfig()
        pieces = {lp.link: lp.pieces for lp in link_pieces([asset], decompose_config, jobs)}
        provenance["decompose"] = asdict(decompose_config)
        sim = make_sim_ready(asset, config, collisions=pieces_in_link_frames(asset, pieces))
        if refine is not None:
            sim, provenance["refined"] = _refine(asset, sim, pieces, config, refine, validate_config, jobs)
    if trim:
        frames = asset.link_transforms()
        hulls = [(Hull(apply(frames[name], h.vertices), h.faces), name) for name, found in sim.collisions.items()
                 for h in found]
        limits = trim_limits(asset, [h for h, _ in hulls], [n for _, n in hulls], validate_config or ValidateConfig())
        trimmed = asset.with_limits(limits)
        provenance["trimmed"] = trim_record(asset, trimmed)
        sim = replace(sim, asset=trimmed)
    return write_asset(sim, out, force=force, provenance=provenance)


def body_links(asset: Asset, body: str) -> list[str]:
    """The links that MuJoCo fuses into ``body``: the links of the part it tops (``world``: the root part)."""
    for part in parts(asset):
        if (part.top if part.joint is not None else "world") == body:
            return part.links
    return []


def _refine(asset: Asset, sim: SimReadyAsset, pieces: dict[str, list[Hull]], config: SimReadyConfig,
            fine: DecomposeConfig, validate_config: ValidateConfig | None,
            jobs: int | None) -> tuple[SimReadyAsset, dict]:
    """``sim`` (collision from ``pieces``) swept; if a body pair fails, the asset again with the
    links of every failing pair decomposed with ``fine``. Returns the asset and a record."""
    with tempfile.TemporaryDirectory(prefix="artiaug-refine-") as tmp:
        report = validate_asset(write_asset(sim, Path(tmp) / "asset"), validate_config)
    links = sorted({name for p in report.failures for body in (p.body_a, p.body_b)
                    for name in body_links(asset, body) if pieces.get(name)})
    if not links:
        return sim, {}
    log.info("%s: %s penetrate with the default pieces; decomposing %s finer", asset.object_id,
             ", ".join(f"{p.body_a}|{p.body_b}" for p in report.failures), ", ".join(links))
    finer = {lp.link: lp.pieces for lp in link_pieces([asset], fine, jobs, only=set(links))}
    refined = make_sim_ready(asset, config, collisions=pieces_in_link_frames(asset, {**pieces, **finer}))
    return refined, {"links": links, "decompose": asdict(fine),
                     "failures": [f"{p.body_a}|{p.body_b} {p.fraction:.2%}" for p in report.failures]}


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
        rng = np.random.default_rng([config.seed, zlib.crc32(f"{asset.object_id}/{name}".encode())])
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


def read_ingest(work: Path) -> dict:
    """The ``ingest.json`` of a work folder; its absence names the command that writes it."""
    path = Path(work) / INGEST_FILE
    if not path.is_file():
        raise ArtiaugError("no ingested objects here", path=path,
                           fix="run 'artiaug ingest DATA --category C --work W' first")
    return read_json(path)


CORRESPONDENCE_VERSION = 2
"""Bumped when the correspondence changes meaning (2: the other object's parts posed against the reference's)."""


def _fingerprint(config: DecomposeConfig, found: list[LinkPieces], groups: list[dict]) -> str:
    """Digest of everything the artefacts of ``decompose`` depend on: settings, piece keys, groups."""
    return digest({"version": CORRESPONDENCE_VERSION, "config": asdict(config),
                   "links": [[lp.object_id, lp.link, lp.key] for lp in found], "groups": groups})


def _up_to_date(work: Path, fingerprint: str, found: list[LinkPieces]) -> list[TransferRecord] | None:
    """The transfers of the last run if its artefacts match ``fingerprint`` and are all there."""
    path = work / DECOMPOSE_FILE
    if not path.is_file():
        return None
    try:
        previous = read_json(path)
    except ArtiaugError:
        return None
    if previous.get("fingerprint") != fingerprint:
        return None
    try:
        transfers = [TransferRecord(**{**t, "disagree": [tuple(d) for d in t["disagree"]]})
                     for t in previous["transfers"]]
    except (KeyError, TypeError):  # written by a version that recorded other fields
        return None
    files = [work / PIECES_DIR / f"{o}.npz" for o in {lp.object_id for lp in found}]
    files += [work / CORRESPONDENCE_DIR / t.reference / f"{t.other}.npz" for t in transfers]
    return transfers if all(f.is_file() for f in files) else None


def _restrict(groups: list[dict], members: set[str]) -> list[dict]:
    """The groups with only ``members`` left in them (groups left empty dropped)."""
    out = []
    for g in groups:
        kept = [m for m in g["members"] if m in members]
        if kept:
            out.append({**g, "members": kept, "reference": g["reference"] if g["reference"] in kept else kept[0],
                        "matches": {m: g["matches"][m] for m in kept}})
    return out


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
        chosen = set(members)
        ingested = {**ingested, "objects": [r for r in ingested["objects"] if r["object_id"] in chosen],
                    "groups": _restrict(ingested["groups"], chosen)}
    assets = {rec["object_id"]: load_object(Path(rec["folder"])) for rec in ingested["objects"]}
    start = time.perf_counter()
    found = link_pieces(list(assets.values()), config, jobs, progress)
    seconds_pieces = time.perf_counter() - start
    fingerprint = _fingerprint(config, found, ingested["groups"])
    start = time.perf_counter()
    transfers = _up_to_date(work, fingerprint, found)
    if transfers is None:
        items = {}
        for object_id, asset in assets.items():
            items[object_id] = _object_pieces(asset, found, config)
            write_object_pieces(work, items[object_id])
        transfers = []
        for g in ingested["groups"]:
            transfers.extend(_transfers(Group(**g), assets, items, config, work))
    summary = DecomposeSummary(ingested["category"], config, found, transfers, seconds_pieces,
                               time.perf_counter() - start)
    write_json(work / DECOMPOSE_FILE, {
        "category": summary.category, "config": config, "fingerprint": fingerprint,
        "seconds_pieces": seconds_pieces, "seconds_transfer": summary.seconds_transfer,
        "label_agreement": summary.agreement(),
        "links": [{"object_id": lp.object_id, "link": lp.link, "faces": lp.faces, "pieces": len(lp.pieces),
                   "seconds": lp.seconds, "cached": lp.cached} for lp in found],
        "transfers": transfers})
    return summary


def validate(folders: Iterable[Path], config: ValidateConfig | None = None,
             progress: Progress | None = None, reference: Path | None = None) -> list[AssetReport]:
    """Validate each folder (against ``reference``, see :func:`validate_asset`); a folder that cannot be
    validated at all is a failed report."""
    reports = []
    for folder in folders:
        if progress:
            progress(Path(folder).name)
        try:
            reports.append(validate_asset(Path(folder), config, reference=reference))
        except ArtiaugError as exc:
            report = AssetReport(path=str(folder))
            report.checks.append(Check("load_mujoco", False, str(exc)))
            reports.append(report)
    return reports


def demo_data(out: Path, category: str, count: int = 6, seed: int = 0, *, force: bool = False,
              progress: Progress | None = None) -> list[Path]:
    """Write ``count`` procedural objects of ``category`` as PartNet-Mobility folders under ``out``.

    Folders are named ``<category>_<k>``; every random choice comes from ``seed``.
    """
    names = {c.lower(): c for c in DEMO_CATEGORIES}
    if category.lower() not in names:
        raise DatasetError(f"no demo objects for category '{category}'", element="--category",
                           fix=f"use one of {', '.join(DEMO_CATEGORIES)}")
    category = names[category.lower()]
    rng = np.random.default_rng(seed)
    written = []
    with tempfile.TemporaryDirectory(prefix="artiaug-demo-") as tmp:
        for k in range(count):
            object_id = f"{category.lower()}_{k:03d}"
            if progress:
                progress(object_id)
            texture = write_texture(Path(tmp) / f"texture_{k}.png", rng)
            asset = make_demo_asset(category, rng, texture)
            asset.object_id = object_id
            asset.name = f"{asset.name}_{k:03d}"
            asset.meta = {"anno_id": object_id, "model_cat": category}
            sim = make_sim_ready(asset, SimReadyConfig())
            written.append(write_asset(sim, Path(out) / object_id, force=force,
                                       provenance={"stage": "demo-data", "seed": seed, "index": k}))
    return written
