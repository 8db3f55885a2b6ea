"""The sync stage: per reference, the synchronized codes of the training shots and their mixture.

Work-folder artefacts::

    sync/<reference>.npz   bases, cages and frames of the reference's pieces, the per-piece
                           coefficients y (n, M, K) towards every shot, the maps S (M, K, D),
                           the codes Z (n, D) and the Gaussian mixture over them
    sync.json              members, settings, energies and residuals per reference
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from artiaug.asset import Asset
from artiaug.compose import blend_weights
from artiaug.decompose.correspond import too_few
from artiaug.deform.fit import PreparedPiece, fit_coefficients, prepare_piece
from artiaug.deform.mvc import mean_value_coordinates
from artiaug.deform.network import load_checkpoint, select_device
from artiaug.deform.train import predict_bases
from artiaug.errors import ArtiaugError
from artiaug.ingest import Group, parts
from artiaug.io.dataset import load_object
from artiaug.io.pieces import load_npz, read_correspondence, read_object_pieces, save_npz
from artiaug.io.workfolder import (
    MODEL_FILE,
    SYNC_DIR,
    SYNC_FILE,
    current,
    digest,
    file_digest,
    read_record,
    write_json,
)
from artiaug.simready import Hull
from artiaug.stages import Progress, seeded_rng
from artiaug.stages.decompose import read_decompose
from artiaug.stages.ingest import read_ingest
from artiaug.synchronize import CodeModel, SyncConfig, fit_code_model, synchronize


@dataclass
class Reference:
    """The synchronized model of one reference object.

    Attributes:
        object_id: the reference.
        members: the training objects, in the order of ``y`` and ``codes``.
        bases: (M, K, 42, 3) bases of every piece, in each piece's normalised frame.
        cages: (M, 42, 3) cage vertices, normalised; ``faces`` (80, 3) the cage faces.
        centres: (M, 3) and ``scales`` (M,): each piece's frame (metres).
        y: (n, M, K) coefficients deforming each piece onto its counterpart in each member (zero for
            the reference itself); where the member has nothing of the piece's kind, those that move
            it with the pieces around it (:func:`carried_target`).
        present: (n, M) bool, whether the member has a counterpart of the piece's kind
            (:meth:`~artiaug.io.pieces.PairCorrespondence.matched`; always for the reference); a
            piece present in the reference alone is carried by the field of the pieces around it
            (:meth:`carried`).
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
    present: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.present is None:  # every member has every piece
            self.present = np.ones(self.y.shape[:2], bool)

    def carried(self) -> list[int]:
        """The pieces no member but the reference has anything of (a button the other shots lack): every
        member only says they ride on the pieces around them, so in a sample their points follow the
        field of those pieces instead of their own (see :func:`~artiaug.compose.piece_field`)."""
        assert self.present is not None  # filled in on construction
        others = np.array([m != self.object_id for m in self.members])
        return [int(m) for m in np.flatnonzero(~self.present[others].any(axis=0))] if others.any() else []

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
          joints=np.array(ref.joints, dtype=str), limits=ref.limits, limit_map=ref.limit_map,
          present=ref.present)
    return path


def read_reference(work: Path, object_id: str) -> Reference:
    path = Path(work) / SYNC_DIR / f"{object_id}.npz"
    d = load_npz(path, "sync")
    if "present" not in d:
        raise ArtiaugError("synchronized by an earlier version of artiaug", path=path, fix="rerun 'artiaug sync'")
    return Reference(object_id, [str(m) for m in d["members"]], d["bases"], d["cages"], d["faces"], d["centres"],
                     d["scales"], d["y"], d["maps"], d["codes"],
                     CodeModel(d["gmm_weights"], d["gmm_means"], d["gmm_covariances"]),
                     [str(j) for j in d["joints"]], d["limits"], d["limit_map"], d["present"].astype(bool))


@dataclass
class SyncRecord:
    """One reference's synchronization: pieces, code size, rounds, energy and residuals (metres), the
    (member, piece) pairs where the member has nothing of the piece's kind (``absent``: the piece moves
    with the pieces around it there), and the pieces no other member has (``carried``)."""

    reference: str
    pieces: int
    code_dim: int
    rounds: int
    converged: bool
    energy: float
    residual_mean: float
    residual_max: float
    fit_seconds: float
    absent: int = 0
    carried: list[int] = field(default_factory=list)


@dataclass
class SyncSummary:
    """``sync.json``: the fingerprint of what synchronization depended on (members, settings, seed, the
    bases' and the decomposition's digests), the members, the ``[sync]`` settings (as
    :class:`SyncConfig` fields), the seed, the bases file, and one record per reference."""

    fingerprint: str
    members: list[str]
    config: dict
    seed: int
    weights: str
    references: list[SyncRecord]

    @classmethod
    def from_json(cls, data: dict) -> SyncSummary:
        """The record as :func:`~artiaug.io.workfolder.read_json` gives it back; raises KeyError or
        TypeError where it was written with other fields."""
        return cls(**{**data, "references": [SyncRecord(**r) for r in data["references"]]})


def read_sync(work: Path) -> SyncSummary:
    """The ``sync.json`` of a work folder; a missing or outdated one names the command that writes it."""
    return read_record(Path(work) / SYNC_FILE, SyncSummary.from_json)


def member_limits(assets: dict[str, Asset], group: Group, ref: str, members: list[str],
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
        part = group.matches[ref].index(joint.child)
        axis = frames[ref][joint.child][:3, :3] @ joint.axis
        for i, member in enumerate(members):
            theirs = assets[member].parent_joint(group.matches[member][part])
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


SYNC_VERSION = 2
"""Bumped when synchronization changes what it fits (2: where a member has nothing of a piece's kind, the
piece's coefficients towards it are those that move it with the pieces around it)."""


def carried_target(m: int, prepared: list[PreparedPiece], bases: np.ndarray, y: np.ndarray, present: np.ndarray,
                   hulls: list[Hull], piece_link: np.ndarray, blend: float) -> np.ndarray | None:
    """(N, 3) piece ``m``'s samples, normalised, moved as the field of the pieces around it moves them in a
    member that has nothing of its kind: the other pieces of its link that the member has (``present``
    (M,), their coefficients ``y`` (M, K) towards it, ``bases`` (M, K, 42, 3)), blended as sampling
    blends them (width ``blend`` x the link's diagonal), so the piece is carried by the one it sits
    on, as a button another object lacks; None where its link has no such piece."""
    hosts = [j for j in range(len(prepared)) if j != m and present[j] and piece_link[j] == piece_link[m]]
    if not hosts:
        return None
    frame = prepared[m].frame
    points = frame.to_metres(prepared[m].points)
    link = np.concatenate([h.vertices for h, k in zip(hulls, piece_link, strict=True) if k == piece_link[m]])
    weights = blend_weights(points, [hulls[j] for j in hosts], blend * float(np.linalg.norm(np.ptp(link, axis=0))))
    moved = points.copy()
    for w, j in zip(weights.T, hosts, strict=True):
        rows = np.flatnonzero(w > 0)
        if len(rows):
            cage = prepared[j].frame.to_metres(prepared[j].cage)
            offsets = np.einsum("k,kvd->vd", y[j], bases[j]) * prepared[j].frame.scale
            moved[rows] += w[rows, None] * (mean_value_coordinates(points[rows], cage, prepared[j].faces) @ offsets)
    return frame.to_unit(moved)


def sync(work: Path, members: list[str], config: SyncConfig | None = None, *, weights: Path | None = None,
         seed: int = 0, blend: float = 0.1, device: str = "auto", progress: Progress | None = None
         ) -> list[SyncRecord]:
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
    record = read_decompose(work)
    decomposed, least = record.fingerprint, int(record.config["min_points"])
    fingerprint = digest(sorted(members), asdict(config), seed, blend, file_digest(weights), decomposed,
                         SYNC_VERSION)
    path = work / SYNC_FILE
    previous = current(path, fingerprint, [work / SYNC_DIR / f"{m}.npz" for m in members])
    if previous is not None:
        try:
            return SyncSummary.from_json(previous).references
        except (KeyError, TypeError):  # written by a version that recorded other fields: synchronize again
            pass
    dev = select_device(device)
    network, _ = load_checkpoint(weights, dev)
    items = {m: read_object_pieces(work, m) for m in members}
    ingested = read_ingest(work)
    folders = ingested.folders
    group = next(g for g in ingested.groups if members[0] in g.members)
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
        present = np.zeros((len(members), len(prepared)), bool)
        present[members.index(ref)] = True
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
            matched = corr.matched(least)
            for j, m in enumerate(corr.pieces):
                if not matched[j]:  # nothing of its kind in this member: it moves with its neighbours there
                    continue
                target = prepared[m].frame.to_unit(corr.counterpart(items[other].samples, j))
                if too_few(target, ref, other, int(m), "moved with the pieces around it towards it"):
                    continue
                present[i, m] = True
                y[i, m] = fit_coefficients(prepared[m], bases[m], target, config.fit_rounds, config.fit_ridge,
                                            points=2048)
            for m in np.flatnonzero(~present[i]):
                target = carried_target(int(m), prepared, bases, y[i], present[i], items[ref].pieces,
                                        items[ref].piece_link, blend)
                if target is not None:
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
                              limit_map.reshape(result.codes.shape[1], len(joints), 2), present)
        write_reference(work, reference)
        records.append(SyncRecord(ref, len(prepared), result.codes.shape[1], len(result.energy), result.converged,
                                  result.energy[-1] if result.energy else 0.0, float(result.residual.mean()),
                                  float(result.residual.max()), fit_seconds, int((~present).sum()),
                                  reference.carried()))
    write_json(path, SyncSummary(fingerprint, members, asdict(config), seed, str(weights), records))
    return records
