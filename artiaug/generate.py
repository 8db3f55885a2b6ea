"""The generation stages: synchronize the training shots, sample new objects, and ``augment`` (all stages).

Work-folder artefacts of ``sync``::

    sync/<reference>.npz   bases, cages and frames of the reference's pieces, the per-piece
                           coefficients y (n, M, K) towards every shot, the maps S (M, K, D),
                           the codes Z (n, D) and the Gaussian mixture over them
    sync.json              members, settings, energies and residuals per reference

``sample`` writes one PartNet-Mobility folder per sample under the output
folder, each validated; a sample that fails validation goes under
``rejected/`` with its report. ``augment`` runs every stage on a work folder,
resuming from what is already there.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
import zlib
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import get_args

import numpy as np

from artiaug import pipeline
from artiaug.asset import Asset
from artiaug.compose import Layout, PieceField, compose, layout, piece_field, scaling_displacements
from artiaug.correct import Corrector
from artiaug.decompose.correspond import too_few
from artiaug.deform.fit import FlipCheck, fit_coefficients, prepare_piece, triangle_quality
from artiaug.deform.network import load_checkpoint, select_device
from artiaug.deform.train import predict_bases
from artiaug.errors import ArtiaugError
from artiaug.ingest import parts
from artiaug.io.dataset import load_object
from artiaug.io.export import write_asset
from artiaug.io.pieces import load_npz, read_correspondence, read_object_pieces, save_npz
from artiaug.io.workfolder import (
    DECOMPOSE_FILE,
    INGEST_FILE,
    MODEL_FILE,
    REFERENCE_DIR,
    REJECTED_DIR,
    REPORT_FILE,
    SETTINGS_FILE,
    SHEET_DIR,
    SYNC_DIR,
    SYNC_FILE,
    TRAIN_FILE,
    digest,
    file_digest,
    read_json,
    write_json,
)
from artiaug.learning import FINE_TUNE, fine_tune
from artiaug.metrics import mean_distance
from artiaug.pipeline import pieces_in_link_frames
from artiaug.render import RenderError, contact_sheet, framing, render, write_png
from artiaug.settings import Mode, Settings
from artiaug.simready import Hull, SimReadyConfig, make_sim_ready
from artiaug.synchronize import CodeModel, SyncConfig, fit_code_model, synchronize
from artiaug.validate import AssetReport, ValidateConfig, validate_asset
from artiaug.validate.memory import piece_model
from artiaug.validate.run import StartDepths, load_mujoco, start_depths
from artiaug.validate.trim import settle, trim_limits, trim_record

log = logging.getLogger(__name__)

MODES: tuple[str, ...] = get_args(Mode)

Progress = Callable[[str], None]


def seeded_rng(seed: int, *keys: str | int) -> np.random.Generator:
    """A generator drawn from ``seed`` and ``keys`` (names, indices): the same keys give the same
    stream whatever ran before, so a resumed run draws what a whole run would have."""
    return np.random.default_rng([seed, *(zlib.crc32(str(k).encode()) for k in keys)])


@dataclass
class Reference:
    """The synchronized model of one reference object.

    Attributes:
        object_id: the reference.
        members: the training objects, in the order of ``y`` and ``codes``.
        bases: (M, K, 42, 3) bases of every piece, in each piece's normalised frame.
        cages: (M, 42, 3) cage vertices, normalised; ``faces`` (80, 3) the cage faces.
        centres: (M, 3) and ``scales`` (M,): each piece's frame (metres).
        y: (n, M, K) coefficients deforming each piece onto its counterpart in each member
            (zero for the reference itself).
        maps: (M, K, D) S_m; ``codes`` (n, D) the whitened global codes.
        model: the Gaussian mixture over ``codes``.
        joints: the reference's revolute joints; ``limits`` (n, J, 2) the matching joint's
            limits in each member, in the reference's sense of rotation (radians), and
            ``limit_map`` (D, J, 2) the least-squares map from a code to limits
            (exact on the members' codes when D = n).
    """

    object_id: str
    members: list[str]
    bases: np.ndarray
    cages: np.ndarray
    faces: np.ndarray
    centres: np.ndarray
    scales: np.ndarray
    y: np.ndarray
    maps: np.ndarray
    codes: np.ndarray
    model: CodeModel
    joints: list[str] = field(default_factory=list)
    limits: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 2)))
    limit_map: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 2)))

    def joint_limits(self, code: np.ndarray) -> dict[str, tuple[float, float]]:
        """Revolute limits for a (D,) code: the centre and width of each range kept within
        the members' centres and widths, so no range collapses or outgrows them.

        A joint whose members' ranges do not describe the same motion (some member's range
        overlaps the reference's by less than :data:`LIMITS_AGREE`, intersection over union:
        the objects store the part at different rest angles, as bucket handles are) keeps the
        reference's own range, since a blend of such numbers is no range of this shape.
        """
        if not self.joints:
            return {}
        raw = np.einsum("d,djk->jk", code, self.limit_map)
        centre, width = raw.mean(axis=1), np.abs(raw[:, 1] - raw[:, 0])
        centres, widths = self.limits.mean(axis=2), self.limits[:, :, 1] - self.limits[:, :, 0]
        centre = np.clip(centre, centres.min(axis=0), centres.max(axis=0))
        width = np.clip(width, widths.min(axis=0), widths.max(axis=0))
        own = self.limits[self.members.index(self.object_id)]
        out = {}
        for k, name in enumerate(self.joints):
            if limits_agreement(self.limits[:, k], own[k]) < LIMITS_AGREE:
                out[name] = (float(own[k, 0]), float(own[k, 1]))
            else:
                out[name] = (float(centre[k] - width[k] / 2), float(centre[k] + width[k] / 2))
        return out

    def metric_bases(self) -> np.ndarray:
        """(M, 126, K) bases in metres per unit coefficient (see :func:`metric_bases`)."""
        return metric_bases(self.bases, self.scales)

    def offsets(self, coefficients: np.ndarray) -> np.ndarray:
        """(M, 42, 3) cage vertex offsets, metres, for per-piece (M, K) ``coefficients``."""
        return np.einsum("mk,mkvd->mvd", coefficients, self.bases) * self.scales[:, None, None]

    def cages_metres(self) -> np.ndarray:
        return self.cages * self.scales[:, None, None] + self.centres[:, None, :]


LIMITS_AGREE = 0.5
"""Least intersection over union of a member's range with the reference's for the members' limits to be blended."""


def limits_agreement(ranges: np.ndarray, own: np.ndarray) -> float:
    """The least intersection over union of (n, 2) ``ranges`` with the (2,) range ``own``."""
    inter = np.clip(np.minimum(ranges[:, 1], own[1]) - np.maximum(ranges[:, 0], own[0]), 0.0, None)
    union = np.maximum(ranges[:, 1], own[1]) - np.minimum(ranges[:, 0], own[0])
    return float((inter / np.maximum(union, 1e-12)).min())


def metric_bases(bases: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """(M, 126, K) cage displacement, metres, per unit coefficient, of (M, K, 42, 3) normalised
    ``bases`` of pieces of (M,) ``scales`` (metres)."""
    m, k = bases.shape[:2]
    return (bases * scales[:, None, None, None]).reshape(m, k, -1).transpose(0, 2, 1)


def write_reference(work: Path, ref: Reference) -> Path:
    path = Path(work) / SYNC_DIR / f"{ref.object_id}.npz"
    save_npz(path, members=np.array(ref.members, dtype=str), bases=ref.bases, cages=ref.cages, faces=ref.faces,
          centres=ref.centres, scales=ref.scales, y=ref.y, maps=ref.maps, codes=ref.codes,
          gmm_weights=ref.model.weights, gmm_means=ref.model.means, gmm_covariances=ref.model.covariances,
          joints=np.array(ref.joints, dtype=str), limits=ref.limits, limit_map=ref.limit_map)
    return path


def read_reference(work: Path, object_id: str) -> Reference:
    d = load_npz(Path(work) / SYNC_DIR / f"{object_id}.npz", "sync")
    return Reference(object_id, [str(m) for m in d["members"]], d["bases"], d["cages"], d["faces"], d["centres"],
                     d["scales"], d["y"], d["maps"], d["codes"],
                     CodeModel(d["gmm_weights"], d["gmm_means"], d["gmm_covariances"]),
                     [str(j) for j in d["joints"]], d["limits"], d["limit_map"])


@dataclass
class SyncRecord:
    """One reference's synchronization: pieces, code size, rounds, energy and residuals (metres)."""

    reference: str
    pieces: int
    code_dim: int
    rounds: int
    converged: bool
    energy: float
    residual_mean: float
    residual_max: float
    fit_seconds: float


def member_limits(assets: dict[str, Asset], group: dict, ref: str, members: list[str],
                  mirrors: dict[str, dict[str, np.ndarray]], poses: dict[str, dict[str, float]] | None = None
                  ) -> tuple[list[str], np.ndarray]:
    """The reference's revolute joints and, per member, the limits of its matching joint (n, J, 2).

    Joints are matched through their child parts. A member's limits are counted from the
    state ``poses[member][link]`` in which its part matches the reference's at rest (radians,
    given for the reference's links; 0 where absent), and a member whose axis turns the
    other way (in the object frame, after the part's map ``mirrors[member][link]``)
    has its limits negated and swapped, so every row uses the reference's rest and sense.
    """
    poses = poses or {}
    asset = assets[ref]
    part_links = {p.top: p.links for p in parts(asset)}
    frames = {m: assets[m].link_transforms() for m in members}
    joints = [j for j in asset.joints if j.type == "revolute"]
    limits = np.zeros((len(members), len(joints), 2))
    for k, joint in enumerate(joints):
        part = group["matches"][ref].index(joint.child)
        axis = frames[ref][joint.child][:3, :3] @ joint.axis
        for i, member in enumerate(members):
            theirs = assets[member].parent_joint(group["matches"][member][part])
            if theirs is None or theirs.type != "revolute":
                limits[i, k] = (joint.lower, joint.upper)
                continue
            found = [mirrors.get(member, {}).get(link) for link in part_links[joint.child]]
            mirror = next((f for f in found if f is not None), np.eye(3))
            at = next((poses[member][n] for n in part_links[joint.child] if n in poses.get(member, {})), 0.0)
            other = np.linalg.det(mirror) * mirror @ frames[member][theirs.child][:3, :3] @ theirs.axis
            lower, upper = theirs.lower - at, theirs.upper - at
            limits[i, k] = (lower, upper) if axis @ other >= 0 else (-upper, -lower)
    return [j.name for j in joints], limits


def sync(work: Path, members: list[str], config: SyncConfig | None = None, *, weights: Path | None = None,
         seed: int = 0, device: str = "auto", progress: Progress | None = None) -> list[SyncRecord]:
    """Synchronize every member of a training split as a reference; write ``sync/`` and ``sync.json``.

    Reads the work folder's pieces and correspondences and the fine-tuned bases
    (``bases.pt``, or ``weights``). A work folder whose ``sync.json`` matches the
    members, settings and weights is left as it is.
    """

    config = config or SyncConfig()
    work = Path(work)
    weights = Path(weights) if weights else work / MODEL_FILE
    if not weights.is_file():
        raise ArtiaugError("no fine-tuned bases", path=weights, fix="run 'artiaug train' first")
    decomposed = read_json(work / DECOMPOSE_FILE)
    fingerprint = digest(sorted(members), asdict(config), seed, file_digest(weights), decomposed.get("fingerprint"))
    path = work / SYNC_FILE
    if path.is_file():
        previous = read_json(path)
        if previous.get("fingerprint") == fingerprint and all(
                (work / SYNC_DIR / f"{m}.npz").is_file() for m in members):
            return [SyncRecord(**r) for r in previous["references"]]
    dev = select_device(device)
    network, _ = load_checkpoint(weights, dev)
    items = {m: read_object_pieces(work, m) for m in members}
    ingested = read_json(work / INGEST_FILE)
    folders = {r["object_id"]: Path(r["folder"]) for r in ingested["objects"]}
    group = next(g for g in ingested["groups"] if members[0] in g["members"])
    assets = {m: load_object(folders[m]) for m in members}
    records = []
    for ref in members:
        if progress:
            progress(ref)
        start = time.perf_counter()
        rng = seeded_rng(seed, "sync", ref)
        prepared = [prepare_piece(h, network.config.points, rng) for h in items[ref].pieces]
        bases = predict_bases(network, prepared, dev)
        k = network.config.bases
        y = np.zeros((len(members), len(prepared), k))
        mirrors: dict[str, dict[str, np.ndarray]] = {}
        poses: dict[str, dict[str, float]] = {}
        for i, other in enumerate(members):
            if other == ref:
                continue
            corr = read_correspondence(work, ref, other)
            mirrors[other] = {items[ref].links[int(items[ref].piece_link[m])]: corr.transforms[j][:3, :3]
                              for j, m in enumerate(corr.pieces)}
            poses[other] = {items[ref].links[int(items[ref].piece_link[m])]: float(corr.poses[j])
                            for j, m in enumerate(corr.pieces)}
            for j, m in enumerate(corr.pieces):
                target = prepared[m].frame.to_unit(corr.counterpart(items[other].samples, j))
                if too_few(target, ref, other, int(m), "left undeformed towards it"):
                    continue
                y[i, m] = fit_coefficients(prepared[m], bases[m], target, config.fit_rounds, config.fit_ridge,
                                            points=2048)
        joints, limits = member_limits(assets, group, ref, members, mirrors, poses)
        fit_seconds = time.perf_counter() - start
        scales = np.array([p.frame.scale for p in prepared])
        result = synchronize(metric_bases(bases, scales), y, config)
        limit_map = np.linalg.lstsq(result.codes, limits.reshape(len(members), -1), rcond=None)[0]
        reference = Reference(ref, list(members), bases, np.stack([p.cage for p in prepared]), prepared[0].faces,
                              np.stack([p.frame.centre for p in prepared]), scales, y, result.maps, result.codes,
                              fit_code_model(result.codes, config, seed), joints, limits,
                              limit_map.reshape(result.codes.shape[1], len(joints), 2))
        write_reference(work, reference)
        records.append(SyncRecord(ref, len(prepared), result.codes.shape[1], len(result.energy), result.converged,
                                  result.energy[-1] if result.energy else 0.0, float(result.residual.mean()),
                                  float(result.residual.max()), fit_seconds))
    write_json(path, {"fingerprint": fingerprint, "members": members, "config": config, "seed": seed,
                      "weights": str(weights), "references": records})
    return records


@dataclass
class SampleRecord:
    """One attempt at a sample: where it went, whether it passed validation, why not (``reason``, and
    the ``failed`` checks), how it got there, and its times (seconds).

    Attributes:
        attempt: the attempt's index for its reference (its randomness comes from it alone).
        first_try: the drawn sample passed as drawn, before any correction.
        corrected: correction ran; ``correction`` its record (iterations, excess before and after as a
            share of the diagonal, Chamfer distance between the sample before and after, as a share
            of the diagonal, seconds).
        trimmed: joint -> share of its drawn range given up, for joints trimmed to where contact begins.
        range_kept: joint -> the width of its final range over the reference's (trimmed) range.
        apd: the accepted (or last) version's average penetration depth over the sweep, as a share
            of the diagonal (see :attr:`artiaug.validate.AssetReport.apd`).
        redraws: codes drawn again because they inverted a piece; ``shrink`` the factor (1: none)
            the last draw's deformation was scaled by when every redraw did.
    """

    name: str
    reference: str
    mode: str
    attempt: int
    passed: bool
    first_try: bool
    reason: str
    failed: list[str]
    first_failed: list[str]
    redraws: int
    shrink: float
    corrected: bool
    correction: dict
    trimmed: dict[str, float]
    range_kept: dict[str, float]
    apd: float
    seconds_compose: float
    seconds_export: float
    seconds_validate: float
    seconds_correct: float
    path: str


@dataclass
class Draw:
    """One sample before composition: its parameters θ (P,) (see :meth:`Generator.displace`),
    per-part (N_p, 3) displacements, metres, and revolute joint limits (name -> (lower, upper),
    radians) replacing the reference's."""

    params: np.ndarray
    displacements: list[np.ndarray]
    limits: dict[str, tuple[float, float]]


@dataclass
class Generator:
    """Draws samples of one reference in one mode: ``synchronized`` (global codes through S_m),
    ``independent`` (each piece its own code, fitted piece by piece) or ``scaling`` (random
    per-link anisotropic scaling in [0.8, 1.25] per axis, the usual baseline)."""

    reference: Reference | None
    lay: Layout
    field: PieceField | None
    mode: str
    piece_models: list[tuple[np.ndarray, CodeModel]] = field(default_factory=list)
    checked: list[FlipCheck] = field(default_factory=list)

    @classmethod
    def build(cls, lay: Layout, reference: Reference | None, mode: str, settings: Settings) -> Generator:
        if mode not in MODES:
            raise ArtiaugError(f"unknown sampling mode '{mode}'", element="--mode",
                               fix=f"use one of {', '.join(MODES)}")
        checked = []
        for pp in lay.parts:  # the well-shaped triangles of every visual and piece, to keep oriented
            meshes = [(rows, lay.asset.links[link].visuals[k].mesh.faces) for (link, k), rows in pp.visual_rows.items()]
            meshes += [(rows, lay.pieces[m].faces) for m, rows in pp.piece_rows.items()]
            faces = [f[triangle_quality(pp.points[rows], f) > settings.min_quality] + rows.start for rows, f in meshes]
            checked.append(FlipCheck.of(pp.points, np.concatenate([np.zeros((0, 3), np.int64), *faces])))
        if mode == "scaling":
            return cls(None, lay, None, mode, checked=checked)
        assert reference is not None
        field_ = piece_field(lay, reference.cages_metres(), reference.faces, settings.blend, settings.hinge)
        gen = cls(reference, lay, field_, mode, checked=checked)
        if mode == "independent":
            metric = reference.metric_bases()
            for m in range(len(reference.scales)):
                single = synchronize(metric[m:m + 1], reference.y[:, m:m + 1], settings.sync)
                gen.piece_models.append((single.maps[0], fit_code_model(single.codes, settings.sync, m)))
        return gen

    @property
    def params(self) -> int:
        """P, the length of a sample's parameter vector θ."""
        if self.mode == "scaling":
            return 3 * len(self.lay.asset.links)
        assert self.reference is not None
        if self.mode == "synchronized":
            return self.reference.maps.shape[2]
        return sum(s.shape[1] for s, _ in self.piece_models)

    def displace(self, theta: np.ndarray) -> list[np.ndarray]:
        """Per-part (N_p, 3) displacements, metres, of parameters θ (P,), linear in θ: the global code
        (``synchronized``), the per-piece codes one after another (``independent``), or each link's
        three scale factors less one, in link order (``scaling``)."""
        theta = np.asarray(theta, np.float64)
        if self.mode == "scaling":
            factors = {name: 1.0 + theta[3 * i:3 * i + 3] for i, name in enumerate(self.lay.asset.links)}
            return scaling_displacements(self.lay, factors)
        ref = self.reference
        assert ref is not None and self.field is not None
        if self.mode == "synchronized":
            coefficients = np.einsum("mkd,d->mk", ref.maps, theta)
        else:
            ends = np.cumsum([0] + [s.shape[1] for s, _ in self.piece_models])
            coefficients = np.stack([s @ theta[a:b] for (s, _), a, b in zip(self.piece_models, ends[:-1], ends[1:],
                                                                            strict=True)])
        return self.field.displacements(ref.offsets(coefficients))

    def draw(self, rng: np.random.Generator) -> Draw:
        """One random sample: its parameters, per-part displacements (see :func:`artiaug.compose.compose`)
        and limits."""
        limits: dict[str, tuple[float, float]] = {}
        if self.mode == "scaling":
            theta = np.concatenate([np.exp(rng.uniform(np.log(0.8), np.log(1.25), 3)) - 1.0
                                    for _ in self.lay.asset.links])
        elif self.mode == "synchronized":
            assert self.reference is not None
            theta = self.reference.model.sample(1, rng)[0]
            limits = self.reference.joint_limits(theta)
        else:  # no global code, so no object-level quantity such as a joint limit to carry
            theta = np.concatenate([model.sample(1, rng)[0] for _, model in self.piece_models])
        return Draw(theta, self.displace(theta), limits)

    def draw_valid(self, rng: np.random.Generator, redraws: int) -> tuple[Draw, int, float]:
        """A draw that flips no well-shaped triangle: up to ``redraws`` new draws, then the last
        one's deformation (and its change of limits) halved until it flips none; the
        deformation is linear in the parameters, and zero parameters are the reference.

        Returns the draw, the redraws made and the scale kept.
        """
        drawn = self.draw(rng)
        tries = 0
        while self.inverted(drawn.displacements) and tries < redraws:
            tries += 1
            drawn = self.draw(rng)
        scale = 1.0
        while self.inverted([d * scale for d in drawn.displacements]) and scale > 1e-3:
            scale /= 2
        if scale == 1.0:
            return drawn, tries, scale
        rest = {j.name: (j.lower, j.upper) for j in self.lay.asset.joints}
        limits = {n: tuple(r + scale * (v - r) for v, r in zip(lim, rest[n], strict=True))
                  for n, lim in drawn.limits.items()}
        return Draw(drawn.params * scale, [d * scale for d in drawn.displacements], limits), tries, scale

    def inverted(self, displacements: list[np.ndarray]) -> int:
        """Well-shaped triangles (visual meshes and pieces) that the displacements flip or collapse.

        Slivers are left out: their normals flip under the slightest smooth deformation
        without any visible fold.
        """
        return sum(check.count(pp.points + disp)
                   for pp, disp, check in zip(self.lay.parts, displacements, self.checked, strict=True))


def reference_layout(work: Path, object_id: str, folder: Path, axis_span: float = 0.0) -> Layout:
    """The reference object and its convex pieces, ready to deform (see :func:`layout` for ``axis_span``)."""
    asset = load_object(folder)
    items = read_object_pieces(work, object_id)
    return layout(asset, items.pieces, [items.links[int(i)] for i in items.piece_link], axis_span)


def _pieces_by_link(asset: Asset, pieces: list[Hull], piece_link: list[str]) -> dict[str, list[Hull]]:
    """Object-frame ``pieces`` (each on the link named in ``piece_link``) grouped by link, in link frames."""

    grouped: dict[str, list[Hull]] = {}
    for hull, link in zip(pieces, piece_link, strict=True):
        grouped.setdefault(link, []).append(hull)
    return pieces_in_link_frames(asset, grouped)


def _remove_sample(out: Path, name: str) -> None:
    """Remove sample ``name`` from ``out``, whether it passed (``out/name``) or was rejected (``out/rejected/name``)."""
    for place in (out / name, out / REJECTED_DIR / name):
        if place.exists():
            shutil.rmtree(place)


@dataclass
class Outcome:
    """One exported and validated version of a sample: the report (``None`` if validation could
    not run), whether it passed, why not, and its export and validation seconds."""

    report: AssetReport | None
    passed: bool
    reason: str
    failed: list[str]
    seconds_export: float
    seconds_validate: float


def stage(asset: Asset, pieces: list[Hull], piece_link: list[str], folder: Path, settings: Settings,
          provenance: dict, reference: StartDepths | None) -> Outcome:
    """Export ``asset`` with its collision ``pieces`` to ``folder`` (replacing it) and validate it
    against the ``reference``'s starting-pose contacts."""
    start = time.perf_counter()
    sim = make_sim_ready(asset, SimReadyConfig(), collisions=_pieces_by_link(asset, pieces, piece_link))
    write_asset(sim, folder, force=True, provenance=provenance)
    exported = time.perf_counter()
    try:
        report = validate_asset(folder, settings.validate, reference=reference)
        passed, reason = report.passed, report.summary()
        failed = [c.name for c in report.checks if not c.passed]
    except ArtiaugError as exc:
        report, passed, reason, failed = None, False, str(exc), ["validate"]
    return Outcome(report, passed, reason, failed, exported - start, time.perf_counter() - exported)


def place(out: Path, name: str, staged: Path, outcome: Outcome) -> Path:
    """Move a staged sample to ``out/name`` or, failed, to ``out/rejected/name`` with its report."""
    final = out / name if outcome.passed else out / REJECTED_DIR / name
    _remove_sample(out, name)  # a sample redone replaces its earlier outcome, passed or rejected
    final.parent.mkdir(parents=True, exist_ok=True)
    os.replace(staged, final)
    if not outcome.passed:
        write_json(final / "validate.json", outcome.report if outcome.report is not None else {"error": outcome.reason})
    return final


CORRECTABLE = frozenset({"sweep", "rest", "dynamics"})
"""Checks whose failure correction and trimming address (parts passing through each other)."""


def prepare_reference(work: Path, lay: Layout, thickness: float, config: ValidateConfig
                      ) -> tuple[Layout, StartDepths, StartDepths]:
    """The reference as samples are made from it: its joint limits trimmed to where its own contact
    begins (where the data itself collides), exported with its work-folder pieces as samples are
    (``work/references/<id>``, with what was trimmed in its ``meta.json``).

    Returns the layout with the trimmed limits and the starting-pose contacts that every sample
    is held to: of the exported folder (for validation) and of the in-memory
    model (for correction and trimming).
    """
    zero = [np.zeros_like(pp.points) for pp in lay.parts]
    untrimmed, pieces = compose(lay, zero, thickness)
    memory = start_depths(piece_model(untrimmed, pieces, lay.piece_link).model, config)
    limits = trim_limits(untrimmed, pieces, lay.piece_link, config, memory)
    asset = untrimmed.with_limits(limits)
    if limits:
        lay = replace(lay, asset=lay.asset.with_limits(limits))
        memory = start_depths(piece_model(asset, pieces, lay.piece_link).model, config)
    folder = Path(work) / REFERENCE_DIR / lay.asset.object_id
    sim = make_sim_ready(asset, SimReadyConfig(), collisions=_pieces_by_link(asset, pieces, lay.piece_link))
    write_asset(sim, folder, force=True, provenance={"stage": "reference", "object_id": lay.asset.object_id,
                                                       "trimmed": trim_record(untrimmed, asset)})
    return lay, start_depths(load_mujoco(folder / "mobility.urdf"), config), memory


def range_kept(reference: Asset, limits: dict[str, tuple[float, float]]) -> dict[str, float]:
    """Joint -> the width of ``limits`` over the width of the same joint's range in ``reference``."""
    out = {}
    for name, (lo, hi) in limits.items():
        j = reference.joint(name)
        out[name] = float((hi - lo) / (j.upper - j.lower)) if j.upper > j.lower else 1.0
    return out


def _chamfer(a: Asset, b: Asset, count: int = 2048) -> float:
    """Symmetric mean nearest-vertex distance between two versions of one object (same topology),
    as a share of ``a``'s diagonal, on ``count`` vertices drawn alike from both."""
    va, vb = a.all_vertices(), b.all_vertices()
    rows = np.random.default_rng(0).choice(len(va), min(count, len(va)), replace=False)
    return mean_distance(va[rows], vb[rows]) / max(a.bbox_diagonal(), 1e-12)


@dataclass
class _Reference:
    """What sampling one reference needs: its layout (limits trimmed), generator, piece thickness
    (metres), starting-pose contacts (of its exported folder and of its in-memory model) and
    correction, built on first use."""

    lay: Layout
    gen: Generator
    thickness: float
    starts: StartDepths
    memory: StartDepths
    corrector: Corrector | None = None

    def correct(self, settings: Settings) -> Corrector:
        if self.corrector is None:
            self.corrector = Corrector.build(self.lay, self.gen.displace, self.gen.params, settings.validate,
                                             self.thickness, settings.correct, self.memory,
                                             lambda theta: not self.gen.inverted(self.gen.displace(theta)),
                                             settings.unturn)
        return self.corrector


def attempt(ref: _Reference, index: int, name: str, out: Path, settings: Settings) -> SampleRecord:
    """Draw sample ``index`` of a reference, export and validate it; where parts pass through each
    other, (1) trim joint ranges that reach past the reference's own to where contact begins,
    (2) correct the parameters (those of a passing sample too, where its deepest new contact is beyond
    the correction's margin: the corrected version replaces it only if it passes as well), (3) trim any
    range to where contact begins if each keeps at least ``settings.min_kept`` of the reference's,
    (4) correct once more, to a deeper margin, a sample whose only failure left is a part that jams in
    the driven dynamics, (5) settle a part that rests at its stop deeper in contact than the
    reference's to where that contact ends; place it in ``out`` or ``out/rejected``."""
    lay, gen, mode = ref.lay, ref.gen, ref.gen.mode
    start = time.perf_counter()
    rng = seeded_rng(settings.seed, mode, lay.asset.object_id, index)
    drawn, redraws, shrink = gen.draw_valid(rng, settings.max_redraws)
    label = f"{lay.asset.name}_{index:03d}"
    asset, pieces = compose(lay, drawn.displacements, ref.thickness, name=label, limits=drawn.limits,
                            unturn=settings.unturn)
    asset.meta = {**lay.asset.meta, "anno_id": name}
    composed = time.perf_counter() - start
    provenance = {"stage": "sample", "mode": mode, "reference": lay.asset.object_id, "index": index,
                  "seed": settings.seed, "redraws": redraws, "shrink": shrink}
    staged = out / ".staging" / name
    outcome = stage(asset, pieces, lay.piece_link, staged, settings, provenance, ref.starts)
    first = outcome
    seconds = [outcome.seconds_export, outcome.seconds_validate, 0.0]
    correction: dict = {}
    trimmed: dict[str, dict] = {}

    def failing() -> bool:
        return not outcome.passed and set(outcome.failed) <= CORRECTABLE

    def retrim(keep: dict[str, tuple[float, float]] | None) -> dict[str, tuple[float, float]]:
        t = time.perf_counter()
        limits = trim_limits(asset, pieces, lay.piece_link, settings.validate, ref.memory, keep)
        seconds[2] += time.perf_counter() - t
        return limits

    def again(folder: Path = staged) -> Outcome:
        extra = {"correction": correction, "trimmed": trimmed}
        result = stage(asset, pieces, lay.piece_link, folder, settings, {**provenance, **extra}, ref.starts)
        seconds[0] += result.seconds_export
        seconds[1] += result.seconds_validate
        return result

    own = {j.name: (j.lower, j.upper) for j in lay.asset.joints if j.limited}
    if failing() and settings.trim:
        beyond = retrim(own)
        if beyond:
            before, asset = asset, asset.with_limits(beyond)
            _add_trims(trimmed, trim_record(before, asset))
            outcome = again()
    polish = settings.correct.enabled and outcome.passed and _worst_new(outcome) > settings.correct.margin * (
        settings.validate.tolerance)
    params, drawn_asset = drawn.params, asset

    def correct_to(margin: float) -> None:
        """Correct the parameters to ``margin`` (a share of the tolerance) and validate again."""
        nonlocal asset, pieces, outcome, params, correction, composed
        t = time.perf_counter()
        limits = {j.name: (j.lower, j.upper) for j in asset.joints if j.limited}
        fixed = ref.correct(settings).correct(params, limits, margin)
        displacements = gen.displace(fixed.params)
        seconds[2] += time.perf_counter() - t
        correction = {"iterations": fixed.iterations + correction.get("iterations", 0),
                      "scale": fixed.scale * correction.get("scale", 1.0),
                      "excess_before": correction.get("excess_before", fixed.excess[0]),
                      "excess_after": fixed.excess[1], "chamfer": correction.get("chamfer", 0.0),
                      "seconds": fixed.seconds + correction.get("seconds", 0.0), "polish": polish,
                      "taken": correction.get("taken", False), "margins": [*correction.get("margins", []), margin]}
        if np.array_equal(fixed.params, params) or gen.inverted(displacements):
            return
        t = time.perf_counter()
        corrected, corrected_pieces = compose(lay, displacements, ref.thickness, name=label, limits=fixed.limits,
                                              unturn=settings.unturn)
        corrected.meta = asset.meta
        composed += time.perf_counter() - t
        kept = asset, pieces
        asset, pieces = corrected, corrected_pieces
        if polish:  # a passing sample is never traded for a failing one: the corrected one is staged aside
            aside = staged.with_name(f"{name}.polished")
            trial = again(aside)
            if not trial.passed:
                shutil.rmtree(aside, ignore_errors=True)
                asset, pieces = kept
                return
            shutil.rmtree(staged)
            os.replace(aside, staged)
            outcome = trial
        else:
            outcome = again()
        params = fixed.params
        correction.update(chamfer=_chamfer(drawn_asset, asset), taken=True)

    if settings.correct.enabled and (failing() or polish):
        correct_to(settings.correct.margin)
    if failing() and settings.trim:
        cut = retrim(None)
        if cut and min(range_kept(lay.asset, {**own, **cut}).values()) >= settings.min_kept:
            before, asset = asset, asset.with_limits(cut)
            _add_trims(trimmed, trim_record(before, asset))
            outcome = again()
    if settings.correct.enabled and failing() and outcome.failed == ["dynamics"]:
        correct_to(settings.correct.margin * settings.correct.jam)  # a part jams on a contact the sweep allows
    if failing() and settings.trim and "rest" in outcome.failed:
        t = time.perf_counter()
        settled_asset, settled_pieces, settled = settle(asset, pieces, lay.piece_link, settings.validate, ref.memory)
        seconds[2] += time.perf_counter() - t
        if settled:
            before, asset, pieces = asset, settled_asset, settled_pieces
            _add_trims(trimmed, {n: {**r, "rest_moved": settled[n]} for n, r in trim_record(before, asset).items()})
            outcome = again()
    final = place(out, name, staged, outcome)
    apd = outcome.report.apd if outcome.report is not None else float("nan")
    limits = {j.name: (j.lower, j.upper) for j in asset.joints if j.limited and j.name in own}
    return SampleRecord(name, lay.asset.object_id, mode, index, outcome.passed, first.passed,
                        "" if outcome.passed else outcome.reason, outcome.failed, first.failed, redraws, shrink,
                        bool(correction), correction, {n: r["given_up"] for n, r in trimmed.items()},
                        range_kept(lay.asset, limits), apd, composed,
                        seconds[0], seconds[1], seconds[2], str(final))


def _worst_new(outcome: Outcome) -> float:
    """The deepest new penetration of a validated sample over its sweeps, as a share of its diagonal."""
    report = outcome.report
    return report.worst.fraction if report is not None and report.worst is not None else 0.0


def _add_trims(trimmed: dict[str, dict], new: dict[str, dict]) -> None:
    """Fold the :func:`trim_record` ``new`` into ``trimmed``: a joint trimmed twice keeps its first limits,
    and gives up its share of them."""
    for name, record in new.items():
        if name in trimmed:
            lo, hi = trimmed[name]["limits"]
            width = record["trimmed"][1] - record["trimmed"][0]
            record = {**record, "limits": [lo, hi], "given_up": float(1 - width / (hi - lo)) if hi > lo else 0.0}
        trimmed[name] = record


def _reference_state(work: Path, ref_id: str, folder: Path, mode: str, settings: Settings) -> _Reference:
    """Everything sampling reference ``ref_id`` (object folder ``folder``) in ``mode`` needs, its limits trimmed."""
    lay = reference_layout(work, ref_id, folder, settings.axis_span)
    reference = read_reference(work, ref_id) if mode != "scaling" else None
    thickness = piece_thickness(settings, lay.asset)
    lay, starts, memory = prepare_reference(work, lay, thickness, settings.validate)
    return _Reference(lay, Generator.build(lay, reference, mode, settings), thickness, starts, memory)


def piece_thickness(settings: Settings, reference: Asset) -> float:
    """Metres: the least thickness of a sample's collision pieces, the decomposition's own (a share of the
    reference's bounding-box diagonal), so a sample's pieces are as thick as its reference's."""
    return settings.decompose.min_thickness * reference.bbox_diagonal()


def sample_name(ref_id: str, mode: str, index: int) -> str:
    """The folder name of attempt ``index`` of reference ``ref_id`` in ``mode``."""
    return f"{ref_id}-{mode[:4]}-{index:03d}" if mode != "synchronized" else f"{ref_id}-{index:03d}"


def sample(work: Path, references: dict[str, Path], out: Path, settings: Settings, mode: str = "synchronized",
           progress: Progress | None = None) -> list[SampleRecord]:
    """``settings.per_shape`` accepted samples of every reference (object id -> folder), each exported
    and validated (corrected and trimmed where it fails), drawing new codes for rejected ones up to
    ``settings.attempts`` x ``per_shape`` attempts per reference.

    Attempts already under ``out`` (or ``out/rejected``) from an earlier run with the
    same settings, mode and synchronization are kept and reported again, not redone;
    those of an earlier run with other settings are removed, so the folder never mixes runs.
    """
    out = Path(out)
    fingerprint = digest(settings.as_dict(), mode, sorted(references), read_json(work / SYNC_FILE).get("fingerprint")
                          if mode != "scaling" else None)
    previous = {}
    if (out / REPORT_FILE).is_file():
        report = read_json(out / REPORT_FILE)
        if report.get("fingerprint") == fingerprint:
            previous = {r["name"]: SampleRecord(**r) for r in report.get("samples", [])}
        else:
            for name in (str(r.get("name", "")) for r in report.get("samples", [])):
                if name and Path(name).name == name:  # a sample folder's own name, nothing above it
                    _remove_sample(out, name)
    records: list[SampleRecord] = []
    cap = settings.attempts * settings.per_shape
    for ref_id, folder in references.items():
        state: _Reference | None = None
        accepted = index = 0
        while accepted < settings.per_shape and index < cap:
            name = sample_name(ref_id, mode, index)
            if progress:
                progress(name)
            old = previous.get(name)
            if old is not None and Path(old.path).is_dir():
                record = old
            else:
                state = state or _reference_state(work, ref_id, folder, mode, settings)
                record = attempt(state, index, name, out, settings)
            records.append(record)
            accepted += record.passed
            index += 1
        if accepted < settings.per_shape:
            log.warning("%s: %d of %d samples accepted after %d attempts", ref_id, accepted, settings.per_shape, cap)
        # so an interrupted run resumes from here
        write_json(out / REPORT_FILE, {"fingerprint": fingerprint, "samples": records})
    shutil.rmtree(out / ".staging", ignore_errors=True)
    return records


def correct_samples(work: Path, references: dict[str, Path], out: Path, settings: Settings,
                    mode: str = "synchronized", progress: Progress | None = None) -> list[SampleRecord]:
    """Correct the rejected samples of an earlier ``sample`` run in ``out`` (one made with correction
    off, or with other correction settings): each is drawn again from its seed, reference and attempt
    index and goes through :func:`attempt` with ``settings.correct``; the report is rewritten."""
    out = Path(out)
    if not (out / REPORT_FILE).is_file():
        raise ArtiaugError(f"no {REPORT_FILE} of a sample run", path=out, fix="run 'artiaug sample' first")
    report = read_json(out / REPORT_FILE)
    try:
        records = [SampleRecord(**r) for r in report.get("samples", [])]
    except TypeError as exc:
        raise ArtiaugError(f"the report was written by another version of artiaug ({exc})", path=out / REPORT_FILE,
                           fix="sample again into a new folder") from None
    states: dict[str, _Reference] = {}
    for i, record in enumerate(records):
        if record.passed or record.mode != mode or record.reference not in references:
            continue
        if progress:
            progress(record.name)
        if record.reference not in states:
            states[record.reference] = _reference_state(work, record.reference, references[record.reference], mode,
                                                        settings)
        records[i] = attempt(states[record.reference], record.attempt, record.name, out, settings)
    write_json(out / REPORT_FILE, {**report, "samples": records})
    shutil.rmtree(out / ".staging", ignore_errors=True)
    return records


@dataclass
class AugmentSummary:
    """What one ``augment`` run did; written (with every sample) as ``report.json``.

    Attributes:
        shots: the training objects (references); ``held_out`` the category's other objects.
        attempted, passed, rejected: sample counts; ``first_try`` passed as drawn, ``corrected`` passed
            after correction (trimming aside), ``trimmed`` passed with a joint range trimmed;
            ``reasons`` counts rejections by failed check.
        stage_seconds: wall time of each stage.
        sheets: the contact sheets written.
    """

    category: str
    data: str
    out: str
    shots: list[str]
    held_out: list[str]
    attempted: int = 0
    passed: int = 0
    rejected: int = 0
    first_try: int = 0
    corrected: int = 0
    trimmed: int = 0
    reasons: dict[str, int] = field(default_factory=dict)
    stage_seconds: dict[str, float] = field(default_factory=dict)
    sheets: list[str] = field(default_factory=list)


Stages = Callable[[str, int | None], Progress]


def quiet(stage: str, total: int | None) -> Progress:
    """The :data:`Stages` callback that shows nothing."""
    return lambda item: None


def split(ingested: dict, shots: int) -> tuple[list[str], list[str]]:
    """Training shots (the first ``shots`` members, by id, of the largest kinematic group) and the rest."""
    groups = ingested["groups"]
    if not groups:
        raise ArtiaugError("no kinematic group to train on", element=INGEST_FILE, fix="ingest objects first")
    group = max(groups, key=lambda g: (len(g["members"]), -groups.index(g)))
    train = sorted(group["members"])[:shots]
    if len(train) < 2:
        raise ArtiaugError(f"only {len(train)} object in the largest kinematic group of '{ingested['category']}'",
                           element=f"group {group['signature']}", fix="give at least two objects of one structure")
    return train, [r["object_id"] for r in ingested["objects"] if r["object_id"] not in train]


def _train_current(work: Path, shots: list[str], settings: Settings, fingerprint: str | None) -> bool:
    if not (work / MODEL_FILE).is_file() or not (work / TRAIN_FILE).is_file():
        return False
    record = read_json(work / TRAIN_FILE)
    return (record.get("members") == shots and record.get("decompose") == fingerprint
            and record.get("settings") == asdict(settings.train)
            and record.get("train", {}).get("seed") == settings.seed)


def train_shots(work: Path, shots: list[str], settings: Settings, device: str = "auto",
                progress: Callable[[int, float], None] | None = None) -> dict | None:
    """Fine-tune the shipped bases on the shots unless ``bases.pt`` already is that; the record, or ``None``."""

    fingerprint = read_json(work / DECOMPOSE_FILE).get("fingerprint")
    if _train_current(work, shots, settings, fingerprint):
        return None
    config = replace(FINE_TUNE, epochs=settings.train.epochs, lr=settings.train.lr, seed=settings.seed,
                     freeze_encoder=settings.train.freeze_encoder)
    return fine_tune(work, members=shots, config=config, max_pairs=settings.train.max_pairs, device=device,
                     progress=progress, provenance={"decompose": fingerprint, "settings": asdict(settings.train)})


def fit_shots(work: Path, ingested: dict, shots: list[str], settings: Settings, device: str = "auto",
              stages: Stages = quiet, epochs: Callable[[int, float], None] | None = None) -> dict[str, float]:
    """Decompose the shots and fine-tune the bases on them (each skipped when already current);
    the seconds each took."""
    times = {}
    t = time.perf_counter()
    links = sum(len(r["links"]) for r in ingested["objects"] if r["object_id"] in shots)
    pipeline.decompose(work, settings.decompose, progress=stages("decompose", links), members=shots)
    times["decompose"] = time.perf_counter() - t
    t = time.perf_counter()
    train_shots(work, shots, settings, device, epochs)
    times["train"] = time.perf_counter() - t
    return times


def write_sheets(out: Path, references: dict[str, Path], records: list[SampleRecord], count: int) -> list[Path]:
    """One contact sheet per reference: the reference and its first ``count`` samples (rendered headless)."""
    written = []
    for ref_id, folder in references.items():
        mine = [r for r in records if r.reference == ref_id][:count]
        try:
            reference = load_object(folder)
            samples = [(load_object(Path(r.path)), r.passed) for r in mine]
            frame = framing(reference, *(s for s, _ in samples))  # one framing per sheet, so size changes show
            tiles = [(render(s, frame=frame), passed) for s, passed in samples]
            sheet = contact_sheet(render(reference, frame=frame), tiles)
        except (RenderError, ArtiaugError) as exc:
            log.warning("no contact sheet for %s: %s", ref_id, exc)
            continue
        written.append(write_png(sheet, out / SHEET_DIR / f"{ref_id}.png"))
    return written


def augment(data: Path | None, category: str, out: Path, settings: Settings, *, work: Path | None = None,
            device: str = "auto", force: bool = False, stages: Stages | None = None,
            epochs: Callable[[int, float], None] | None = None) -> AugmentSummary:
    """Every stage in order: (demo data,) ingest, decompose, train, sync, sample, contact sheets, report.

    ``data`` None runs on procedural demo objects of ``category``. Each stage
    reuses what the work folder already holds for the same inputs and settings,
    and samples already written to ``out`` with the same settings are kept.
    ``stages(name, total)`` starts a stage's progress and returns its per-item callback.
    """
    stages = stages or quiet
    work = Path(work) if work else pipeline.default_work(category)
    out = Path(out)
    times: dict[str, float] = {}
    start = time.perf_counter()
    if data is None:
        data = work / "demo-data"
        if not any(data.glob("*/mobility.urdf")):
            count = max(6, settings.shots + 1)
            pipeline.demo_data(data, category, count, settings.seed, force=True, progress=stages("demo data", count))
        times["demo data"] = time.perf_counter() - start
    t = time.perf_counter()
    ingested = asdict(pipeline.ingest(Path(data), category, work, progress=stages("ingest", None)))
    times["ingest"] = time.perf_counter() - t
    shots, held_out = split(ingested, settings.shots)
    resolved = {"settings": settings.as_dict(), "data": str(Path(data).resolve()), "shots": shots,
                "held_out": held_out,
                "articulation": {r["object_id"]: [j for j in r["joints"] if j["type"] != "fixed"]
                                 for r in ingested["objects"] if r["object_id"] in shots}}
    if (out / SETTINGS_FILE).is_file() and json.loads(json.dumps(resolved, default=str)) != read_json(
            out / SETTINGS_FILE):
        if not force:
            raise ArtiaugError("this output folder holds samples made with other settings", path=out,
                               fix="choose another --out, or pass --force to replace it")
        shutil.rmtree(out)
    write_json(out / SETTINGS_FILE, resolved)
    times.update(fit_shots(work, ingested, shots, settings, device, stages, epochs))
    t = time.perf_counter()
    sync(work, shots, settings.sync, seed=settings.seed, device=device, progress=stages("sync", len(shots)))
    times["sync"] = time.perf_counter() - t
    t = time.perf_counter()
    folders = {r["object_id"]: Path(r["folder"]) for r in ingested["objects"]}
    references = {s: folders[s] for s in shots}
    records = sample(work, references, out, settings, progress=stages("sample", len(shots) * settings.per_shape))
    times["sample"] = time.perf_counter() - t
    t = time.perf_counter()
    sheets = write_sheets(out, references, records, settings.sheet)
    times["contact sheets"] = time.perf_counter() - t
    fixed = [r for r in records if r.passed and not r.first_try]
    summary = AugmentSummary(category, str(data), str(out), shots, held_out, attempted=len(records),
                             passed=sum(r.passed for r in records), rejected=sum(not r.passed for r in records),
                             first_try=sum(r.first_try for r in records),
                             corrected=sum(not r.trimmed for r in fixed), trimmed=sum(bool(r.trimmed) for r in fixed),
                             reasons=rejection_reasons(records), stage_seconds=times, sheets=[str(p) for p in sheets])
    write_json(out / REPORT_FILE, {"summary": summary, **read_json(out / REPORT_FILE)})
    return summary


def rejection_reasons(records: list[SampleRecord]) -> dict[str, int]:
    """Rejections counted by the checks that failed (``sweep``, ``load_mujoco``, ...)."""
    counts: dict[str, int] = {}
    for r in records:
        for name in r.failed:
            counts[name] = counts.get(name, 0) + 1
    return counts
