"""The sample stage: codes drawn, composed, exported, validated, trimmed and corrected, until each
reference has its accepted samples.

``sample`` writes one PartNet-Mobility folder per sample under the output
folder, each validated; a sample that fails validation goes under
``rejected/`` with its report.
"""

from __future__ import annotations

import logging
import os
import resource
import shutil
import socket
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any, get_args

import numpy as np
from threadpoolctl import threadpool_limits

from artiaug.asset import Asset
from artiaug.card import ReferenceCounts
from artiaug.compose import Layout, PieceField, compose, layout, parent_part, piece_field, scaling_displacements
from artiaug.correct import Corrector
from artiaug.deform.fit import FlipCheck, triangle_quality
from artiaug.errors import ArtiaugError
from artiaug.fidelity import FormLimits, WireRange, asset_wire_form, joint_gaps, part_distortion, wire_form
from artiaug.io.dataset import load_object
from artiaug.io.export import write_asset
from artiaug.io.paths import keep_apart
from artiaug.io.pieces import read_object_pieces
from artiaug.io.workfolder import (
    REFERENCE_DIR,
    REJECTED_DIR,
    REPORT_FILE,
    current,
    digest,
    read_json,
    read_record,
    write_json,
)
from artiaug.metrics import mean_distance
from artiaug.settings import Mode, Settings
from artiaug.simready import Hull, SimReadyConfig, make_sim_ready
from artiaug.stages import Progress, seeded_rng
from artiaug.stages.decompose import pieces_in_link_frames, read_decompose
from artiaug.stages.engine import Engine, Inline
from artiaug.stages.sync import Reference, read_reference, read_sync
from artiaug.synchronize import CodeModel, fit_code_model, synchronize
from artiaug.validate import AssetReport, ValidateConfig, validate_asset
from artiaug.validate.memory import piece_model
from artiaug.validate.run import StartDepths, load_mujoco, start_depths
from artiaug.validate.trim import settle, trim_limits, trim_record

log = logging.getLogger(__name__)


MODES: tuple[str, ...] = get_args(Mode)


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
        redraws: codes drawn again because they inverted a piece or put a wire out of proportion
            (:meth:`Generator.rejects`); ``shrink`` the factor (1: none) the last draw's deformation was
            scaled by when every redraw did.
        distortion: top link of each moving part -> what of its deformation no affine map explains
            (bends, kinks), a share of the part's diagonal (:func:`artiaug.fidelity.part_distortion`).
        gaps: revolute joint -> how much farther its child lies from the joint's axis than in the
            reference, a share of the diagonal (:func:`artiaug.fidelity.joint_gaps`).
        seats: every body pair touching at rest in the reference (``a|b``) -> how far apart the two
            are at rest in the version kept, a share of the diagonal (0: still touching; see
            :attr:`artiaug.validate.AssetReport.seats`).
        wires: top link of each wire-like part -> its proportions (``size`` against its parent's,
            ``aspect``: :func:`artiaug.fidelity.wire_form`), whether they are ``within`` the shots'
            range (:attr:`Generator.wires`), its ``distortion`` and its joint's ``gap`` (as above).
        code: the (P,) parameters θ of the version kept (see :meth:`Generator.displace`).
        joints: every movable joint of it: name, type and limits (radians or metres).
        bbox: its visual bounding box at rest, ``[[x, y, z], [x, y, z]]``, metres.
        worker: the process that made the attempt (``host:pid``) and ``peak_mb`` its peak resident
            memory by the attempt's end, MB.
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
    distortion: dict[str, float] = field(default_factory=dict)
    gaps: dict[str, float] = field(default_factory=dict)
    wires: dict[str, dict] = field(default_factory=dict)
    seats: dict[str, float] = field(default_factory=dict)
    code: list[float] = field(default_factory=list)
    joints: list[dict] = field(default_factory=list)
    bbox: list[list[float]] = field(default_factory=list)
    worker: str = ""
    peak_mb: float = 0.0


@dataclass
class SampleReport:
    """``report.json`` of an output folder: the sample run's ``fingerprint`` (see :class:`SampleRun`), the
    record of every attempt, the references it could not sample (object id -> why), and, where the
    command that ran it added them, the run's resolved settings (``artiaug sample``) and what
    ``augment`` made of it (:class:`~artiaug.stages.augment.AugmentSummary` fields)."""

    fingerprint: str
    samples: list[SampleRecord]
    skipped: dict[str, str] = field(default_factory=dict)
    settings: dict[str, Any] | None = None
    summary: dict[str, Any] | None = None

    @classmethod
    def from_json(cls, data: dict) -> SampleReport:
        """The report as :func:`~artiaug.io.workfolder.read_json` gives it back; raises KeyError or
        TypeError where it was written with other fields."""
        return cls(data["fingerprint"], [SampleRecord(**r) for r in data["samples"]], dict(data.get("skipped", {})),
                   data.get("settings"), data.get("summary"))

    def to_json(self) -> dict[str, Any]:
        """The JSON object written: the summary and settings first, where there are any."""
        head = {k: v for k, v in (("summary", self.summary), ("settings", self.settings)) if v is not None}
        return {**head, "fingerprint": self.fingerprint, "samples": self.samples, "skipped": self.skipped}


def read_report(out: Path) -> SampleReport:
    """The :class:`SampleReport` of output folder ``out``; a missing, broken or outdated one names the
    command to rerun."""
    return read_record(Path(out) / REPORT_FILE, SampleReport.from_json)


def write_report(out: Path, report: SampleReport) -> Path:
    """Write ``report`` as ``out/report.json``, atomically."""
    return write_json(Path(out) / REPORT_FILE, report.to_json())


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
    per-link anisotropic scaling in [0.8, 1.25] per axis, the usual baseline).

    ``wires`` holds, for each wire-like part (:func:`~artiaug.compose.wire_like`) of a field's mode, the
    range of proportions (:func:`~artiaug.fidelity.wire_form`) of the reference and of its
    reconstructions of the shots: a draw outside it is drawn again, as one that flips a triangle."""

    reference: Reference | None
    lay: Layout
    field: PieceField | None
    mode: str
    piece_models: list[tuple[np.ndarray, CodeModel]] = field(default_factory=list)
    checked: list[FlipCheck] = field(default_factory=list)
    wires: dict[int, WireRange] = field(default_factory=dict)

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
        field_ = piece_field(lay, reference.cages_metres(), reference.faces, settings.blend, settings.hinge,
                             carried=reference.carried(), wire=settings.wire, plate=settings.plate)
        gen = cls(reference, lay, field_, mode, checked=checked)
        if settings.wire:
            shots = [[np.zeros_like(pp.points) for pp in lay.parts]]
            shots += [field_.displacements(reference.offsets(y)) for y in reference.y]
            for c in (c for c, pp in enumerate(lay.parts) if pp.wire and parent_part(lay, c) is not None):
                gen.wires[c] = WireRange.of(np.stack([gen.wire_forms(d)[c] for d in shots]))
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
        """A draw that :meth:`rejects` nothing of (no flipped triangle, wires in proportion): up to
        ``redraws`` new draws, then the last one's deformation (and its change of limits) halved until
        it passes; the deformation is linear in the parameters, and zero parameters are the reference.

        Returns the draw, the redraws made and the scale kept.
        """
        drawn = self.draw(rng)
        tries = 0
        while self.rejects(drawn.displacements) and tries < redraws:
            tries += 1
            drawn = self.draw(rng)
        scale = 1.0
        while self.rejects([d * scale for d in drawn.displacements]) and scale > 1e-3:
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

    def wire_forms(self, displacements: list[np.ndarray]) -> dict[int, np.ndarray]:
        """Each wire-like part (with a parent) -> its (2,) proportions (:func:`~artiaug.fidelity.wire_form`)
        under per-part ``displacements``, metres."""
        def visuals(p: int) -> np.ndarray:
            pp = self.lay.parts[p]
            return np.concatenate([(pp.points + displacements[p])[rows] for rows in pp.visual_rows.values()])

        return {c: wire_form(visuals(c), visuals(up)) for c, pp in enumerate(self.lay.parts)
                if pp.wire and (up := parent_part(self.lay, c)) is not None and pp.visual_rows}

    def rejects(self, displacements: list[np.ndarray]) -> bool:
        """Whether a draw must be drawn again: it flips a well-shaped triangle (:meth:`inverted`) or gives a
        wire-like part proportions outside its range (:attr:`wires`)."""
        if self.inverted(displacements):
            return True
        forms = self.wire_forms(displacements) if self.wires else {}
        return any(not self.wires[c].holds(form) for c, form in forms.items() if c in self.wires)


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
    sim = make_sim_ready(asset, SimReadyConfig(damping_time=settings.damping_time),
                         collisions=_pieces_by_link(asset, pieces, piece_link))
    write_asset(sim, folder, force=True, provenance=provenance, mjcf=settings.mjcf)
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


CORRECTABLE = frozenset({"sweep", "rest", "seat", "dynamics"})
"""Checks whose failure correction and trimming address (parts passing through each other, or lifted off
what they rest on)."""


def trimmed_layout(lay: Layout, thickness: float, config: ValidateConfig, share: float = 1.0
                   ) -> tuple[Layout, StartDepths]:
    """``lay`` with its joint limits trimmed to where its own contact begins (where the data itself
    collides; beyond ``share`` of the tolerance), and the starting-pose contacts of its in-memory
    model with those limits."""
    zero = [np.zeros_like(pp.points) for pp in lay.parts]
    return _trimmed(lay, *compose(lay, zero, thickness), config, share)


def _trimmed(lay: Layout, asset: Asset, pieces: list[Hull], config: ValidateConfig, share: float
             ) -> tuple[Layout, StartDepths]:
    """:func:`trimmed_layout` of ``lay`` composed undeformed as ``asset`` with ``pieces``."""
    memory = start_depths(piece_model(asset, pieces, lay.piece_link).model, config)
    limits = trim_limits(asset, pieces, lay.piece_link, config, memory, share=share)
    if not limits:
        return lay, memory
    lay = replace(lay, asset=lay.asset.with_limits(limits))
    return lay, start_depths(piece_model(asset.with_limits(limits), pieces, lay.piece_link).model, config)


def prepare_reference(work: Path, lay: Layout, thickness: float, config: ValidateConfig, share: float = 1.0
                      ) -> tuple[Layout, StartDepths, StartDepths]:
    """The reference as samples are made from it: its joint limits trimmed to where its own contact
    begins (where the data itself collides; beyond ``share`` of the tolerance), exported with its
    work-folder pieces as samples are (``work/references/<id>``, with what was trimmed in its
    ``meta.json``).

    Returns the layout with the trimmed limits and the starting-pose contacts that every sample
    is held to: of the exported folder (for validation) and of the in-memory
    model (for correction and trimming).
    """
    zero = [np.zeros_like(pp.points) for pp in lay.parts]
    untrimmed, pieces = compose(lay, zero, thickness)
    lay, memory = _trimmed(lay, untrimmed, pieces, config, share)
    asset = untrimmed.with_limits({j.name: (j.lower, j.upper) for j in lay.asset.joints})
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
    rows = seeded_rng(0).choice(len(va), min(count, len(va)), replace=False)
    return mean_distance(va[rows], vb[rows]) / max(a.bbox_diagonal(), 1e-12)


@dataclass
class ReferenceState:
    """What sampling one reference needs: its layout (limits trimmed), generator, piece thickness
    (metres), starting-pose contacts (of its exported folder and of its in-memory model), the form
    limits its samples are held to (``None``: none) and correction, built on first use."""

    lay: Layout
    gen: Generator
    thickness: float
    starts: StartDepths
    memory: StartDepths
    form: FormLimits | None = None
    corrector: Corrector | None = None

    def correct(self, settings: Settings) -> Corrector:
        if self.corrector is None:
            self.corrector = Corrector.build(self.lay, self.gen.displace, self.gen.params, settings.validate,
                                             self.thickness, settings.correct, self.memory,
                                             lambda theta: not self.gen.rejects(self.gen.displace(theta)),
                                             settings.unturn)
        return self.corrector


def attempt(ref: ReferenceState, index: int, name: str, out: Path, settings: Settings) -> SampleRecord:
    """Draw sample ``index`` of a reference, export and validate it; where parts pass through each
    other, (1) trim joint ranges that reach past the reference's own to where contact begins (every
    trim here at ``settings.trim_share`` of the tolerance),
    (2) correct the parameters (those of a passing sample too, where its deepest new contact is beyond
    the correction's margin: the corrected version replaces it only if it passes as well), (3) trim any
    range to where contact begins if each keeps at least ``settings.min_kept`` of the reference's,
    (4) correct once more, to a deeper margin, a sample whose only failure left is a part that jams in
    the driven dynamics, (5) settle a part that rests at its stop deeper in contact than the
    reference's to where that contact ends; (6) reject a passing sample whose parts left the range of
    forms of the shots (``ref.form``; its first try counts as failed where the draw already had); place
    it in ``out`` or ``out/rejected``."""
    lay, gen, mode = ref.lay, ref.gen, ref.gen.mode
    start = time.perf_counter()
    rng = seeded_rng(settings.seed, mode, lay.asset.object_id, index)
    drawn, redraws, shrink = gen.draw_valid(rng, settings.max_redraws)
    label = f"{lay.asset.name}_{index:03d}"
    asset, pieces = compose(lay, drawn.displacements, ref.thickness, name=label, limits=drawn.limits,
                            unturn=settings.unturn)
    drawn_misshapen = ref.form is not None and bool(
        ref.form.beyond(part_distortion(lay.asset, asset), joint_gaps(lay.asset, asset)))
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
        limits = trim_limits(asset, pieces, lay.piece_link, settings.validate, ref.memory, keep,
                             share=settings.trim_share)
        seconds[2] += time.perf_counter() - t
        return limits

    def again(folder: Path = staged) -> Outcome:
        extra = {"correction": {k: v for k, v in correction.items() if k != "seconds"}, "trimmed": trimmed}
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
        if np.array_equal(fixed.params, params) or gen.rejects(displacements):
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
    distortion, gaps = part_distortion(lay.asset, asset), joint_gaps(lay.asset, asset)
    beyond = ref.form.beyond(distortion, gaps) if ref.form is not None and outcome.passed else []
    if beyond:  # no correction restores a part's form: a new code is the answer
        outcome = replace(outcome, passed=False, reason="form: " + "; ".join(beyond), failed=["form"])
    final = place(out, name, staged, outcome)
    apd = outcome.report.apd if outcome.report is not None else float("nan")
    limits = {j.name: (j.lower, j.upper) for j in asset.joints if j.limited and j.name in own}
    return SampleRecord(name, lay.asset.object_id, mode, index, outcome.passed, first.passed and not drawn_misshapen,
                        "" if outcome.passed else outcome.reason, outcome.failed, first.failed, redraws, shrink,
                        bool(correction), correction, {n: r["given_up"] for n, r in trimmed.items()},
                        range_kept(lay.asset, limits), apd, composed,
                        seconds[0], seconds[1], seconds[2], str(final), distortion, gaps,
                        wire_record(ref, asset, distortion, gaps),
                        dict(outcome.report.seats) if outcome.report is not None else {},
                        [float(v) for v in params],
                        [{"name": j.name, "type": j.type, "lower": float(j.lower), "upper": float(j.upper)}
                         for j in asset.movable_joints()],
                        [[float(v) for v in corner] for corner in asset.bbox()])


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


def reference_state(work: Path, ref_id: str, folder: Path, mode: str, settings: Settings) -> ReferenceState:
    """Everything sampling reference ``ref_id`` (object folder ``folder``) in ``mode`` needs, its limits trimmed."""
    lay = reference_layout(work, ref_id, folder, settings.axis_span)
    reference = read_reference(work, ref_id) if mode != "scaling" else None
    thickness = piece_thickness(settings, lay.asset)
    lay, starts, memory = prepare_reference(work, lay, thickness, settings.validate, settings.trim_share)
    gen = Generator.build(lay, reference, mode, settings)
    form = None
    if reference is not None and settings.form:
        assert gen.field is not None  # every mode with a reference has a piece field
        shots = [compose(lay, gen.field.displacements(reference.offsets(y)), thickness, unturn=settings.unturn)[0]
                 for member, y in zip(reference.members, reference.y, strict=True) if member != ref_id]
        form = FormLimits.of(lay.asset, shots, settings.validate.tolerance)
    return ReferenceState(lay, gen, thickness, starts, memory, form)


def wire_record(ref: ReferenceState, asset: Asset, distortion: dict[str, float], gaps: dict[str, float]
                ) -> dict[str, dict]:
    """:attr:`SampleRecord.wires` of ``asset``, a sample of ``ref`` with part ``distortion`` and joint ``gaps``."""
    out = {}
    for c, allowed in ref.gen.wires.items():
        part, up = ref.lay.parts[c].part, parent_part(ref.lay, c)
        assert up is not None  # a wire's range is kept only where it has a parent (Generator.build)
        form = asset_wire_form(asset, part.links, ref.lay.parts[up].part.links)
        out[part.top] = {"size": float(form[0]), "aspect": float(form[1]), "within": allowed.holds(form),
                         "distortion": distortion.get(part.top, 0.0), "gap": gaps.get(str(part.joint), 0.0)}
    return out


def piece_thickness(settings: Settings, reference: Asset) -> float:
    """Metres: the least thickness of a sample's collision pieces, the decomposition's own (a share of the
    reference's bounding-box diagonal), so a sample's pieces are as thick as its reference's."""
    return settings.decompose.min_thickness * reference.bbox_diagonal()


def sample_name(ref_id: str, mode: str, index: int) -> str:
    """The folder name of attempt ``index`` of reference ``ref_id`` in ``mode``."""
    return f"{ref_id}-{mode[:4]}-{index:03d}" if mode != "synchronized" else f"{ref_id}-{index:03d}"


@dataclass(frozen=True)
class AttemptJob:
    """One attempt, as any process runs it (:func:`run_attempt`).

    Attributes:
        work: the work folder; ``reference`` the reference's id and ``folder`` its object folder.
        out: the output folder the sample goes to.
        settings: the run's settings; ``mode`` its sampling mode; ``index`` the attempt's index.
        basis: the fingerprint of everything the reference's sampling state is built from (the
            run's settings, mode and synchronization, and the decomposition).
    """

    work: Path
    reference: str
    folder: Path
    out: Path
    settings: Settings
    mode: str
    index: int
    basis: str


STATES_KEPT = 4
"""Reference sampling states a process keeps for the attempts it runs next (each is built in seconds)."""

_states: dict[tuple[str, ...], ReferenceState] = {}


def forget_states() -> None:
    """Let go of the reference states this process built (:func:`run_attempt`), once its runs are done."""
    _states.clear()


def run_attempt(job: AttemptJob) -> SampleRecord:
    """:func:`attempt` ``job``, on whatever process runs it, its linear algebra on one thread (see
    :mod:`artiaug.stages.engine`); a process builds each reference's :class:`ReferenceState` once and
    keeps the last :data:`STATES_KEPT`."""
    key = (str(job.work), job.reference, str(job.folder), job.mode, job.basis)
    with threadpool_limits(limits=1):
        state = _states.get(key)
        if state is None:
            while len(_states) >= STATES_KEPT:
                _states.pop(next(iter(_states)))
            state = _states[key] = reference_state(job.work, job.reference, job.folder, job.mode, job.settings)
        record = attempt(state, job.index, sample_name(job.reference, job.mode, job.index), job.out, job.settings)
    return replace(record, worker=f"{socket.gethostname()}:{os.getpid()}",
                   peak_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)


@dataclass
class ReferencePlan:
    """The attempts of one reference: in index order, until ``per_shape`` have passed or ``cap`` were made.

    No more attempts are in flight than could still be needed (those passed and those running
    never exceed ``per_shape``), so however many run at once, the attempts made are exactly those a
    run one at a time makes. Attempts of an earlier run (``previous``) whose folders are still on
    disk are taken as they are.
    """

    reference: str
    folder: Path
    per_shape: int
    cap: int
    previous: dict[int, SampleRecord] = field(default_factory=dict)
    done: dict[int, SampleRecord] = field(default_factory=dict)
    running: set[int] = field(default_factory=set)
    next_index: int = 0
    error: str | None = None

    @property
    def passed(self) -> int:
        return sum(r.passed for r in self.done.values())

    def take(self) -> int | None:
        """The index of the next attempt to run (now running), or None while none is needed."""
        while self.error is None and self.next_index < self.cap and self.passed + len(self.running) < self.per_shape:
            index = self.next_index
            self.next_index += 1
            old = self.previous.get(index)
            if old is not None and Path(old.path).is_dir():
                self.done[index] = old
                continue
            self.running.add(index)
            return index
        return None

    def settle(self, index: int, record: SampleRecord | None, error: str | None = None) -> None:
        """Attempt ``index`` ended with ``record``, or could not be made (``error``: the reference is skipped)."""
        self.running.discard(index)
        if error is not None:
            self.error = self.error or error
        elif record is not None:
            self.done[index] = record

    @property
    def finished(self) -> bool:
        return not self.running and (self.error is not None or self.passed >= self.per_shape
                                     or self.next_index >= self.cap)

    def records(self) -> list[SampleRecord]:
        return [] if self.error is not None else [self.done[i] for i in sorted(self.done)]


@dataclass
class SampleRun:
    """Sampling a set of references into one output folder (see :func:`sample`): its plans, one per
    reference, and the fingerprint its ``report.json`` carries."""

    work: Path
    out: Path
    settings: Settings
    mode: str
    fingerprint: str
    basis: str
    plans: list[ReferencePlan]

    @classmethod
    def open(cls, work: Path, references: dict[str, Path], out: Path, settings: Settings,
             mode: str = "synchronized") -> SampleRun:
        """A run of ``settings.per_shape`` accepted samples of every reference (object id -> folder): an
        earlier run's attempts with the same settings, mode and synchronization are kept; those of
        an earlier run with other settings are removed, so the folder never mixes runs, and so is
        what a killed run left half-written (its staging folder and temporary files)."""
        out = Path(out)
        keep_apart(out, "--out", {"--work": work, **{f"reference {r}": f for r, f in references.items()}})
        for stale in [out / ".staging", *out.glob(".*.tmp")]:  # left by a run that was killed
            if stale.is_dir():
                shutil.rmtree(stale)
            elif stale.exists():
                stale.unlink()
        fingerprint = digest(settings.as_dict(), mode, sorted(references), read_sync(work).fingerprint
                             if mode != "scaling" else None)
        previous: dict[str, SampleRecord] = {}
        report = current(out / REPORT_FILE, fingerprint)
        if report is not None:
            previous = {r.name: r for r in SampleReport.from_json(report).samples}
        elif (out / REPORT_FILE).is_file():
            for name in (str(r.get("name", "")) for r in read_json(out / REPORT_FILE).get("samples", [])):
                if name and Path(name).name == name:  # a sample folder's own name, nothing above it
                    _remove_sample(out, name)
        cap = settings.attempts * settings.per_shape
        plans = [ReferencePlan(ref_id, Path(folder), settings.per_shape, cap,
                               {r.attempt: r for r in previous.values() if r.reference == ref_id and r.mode == mode})
                 for ref_id, folder in references.items()]
        return cls(Path(work), out, settings, mode, fingerprint, digest(fingerprint, read_decompose(work).fingerprint),
                   plans)

    def job(self, plan: ReferencePlan, index: int) -> AttemptJob:
        return AttemptJob(self.work, plan.reference, plan.folder, self.out, self.settings, self.mode, index, self.basis)

    @property
    def finished(self) -> bool:
        return all(plan.finished for plan in self.plans)

    def skipped(self) -> dict[str, str]:
        return {p.reference: p.error for p in self.plans if p.error is not None}

    def records(self) -> list[SampleRecord]:
        return [r for plan in self.plans for r in plan.records()]

    def write(self) -> None:
        """``report.json`` with the attempts so far, so an interrupted run resumes from them."""
        write_report(self.out, SampleReport(self.fingerprint, self.records(), self.skipped()))

    def close(self) -> list[SampleRecord]:
        """The finished run's records, its report written; a skipped reference's attempts are removed,
        and every reference skipped is an error."""
        for plan in self.plans:
            if plan.error is not None:
                log.warning("skipped reference %s: %s", plan.reference, plan.error)
                for record in plan.done.values():
                    _remove_sample(self.out, record.name)
            elif plan.passed < plan.per_shape:
                log.warning("%s: %d of %d samples accepted after %d attempts", plan.reference, plan.passed,
                            plan.per_shape, plan.cap)
        self.write()
        shutil.rmtree(self.out / ".staging", ignore_errors=True)
        skipped = self.skipped()
        if self.plans and len(skipped) == len(self.plans):
            first = next(iter(skipped.values()))
            raise ArtiaugError(f"no reference could be sampled ({len(skipped)} skipped: {first})",
                               path=self.out / REPORT_FILE, element="skipped",
                               fix="see each reference's reason in the report")
        return self.records()


class Scheduler:
    """Keeps an engine's ``width`` of tasks in flight: the attempts of any number of runs (each run's
    references in order, each reference's attempts in index order), and any other task given it."""

    def __init__(self, engine: Engine, progress: Callable[[SampleRun, SampleRecord], None] | None = None) -> None:
        self.engine = engine
        self.progress = progress
        self.runs: list[SampleRun] = []
        self.tasks: dict[Future, Callable[[Future], None]] = {}

    def submit(self, then: Callable[[Future], None], fn: Callable[..., Any], *args: Any) -> None:
        """Run ``fn(*args)`` on the engine; ``then(future)`` is called with it once it is done."""
        self.tasks[self.engine.submit(fn, *args)] = then

    def add(self, run: SampleRun) -> None:
        self.runs.append(run)

    def _fill(self) -> None:
        while len(self.tasks) < self.engine.width:
            found = next(((run, plan, index) for run in self.runs for plan in run.plans
                          if (index := plan.take()) is not None), None)
            if found is None:
                return
            run, plan, index = found
            self.submit(partial(self._attempted, run, plan, index), run_attempt, run.job(plan, index))

    def _attempted(self, run: SampleRun, plan: ReferencePlan, index: int, future: Future) -> None:
        try:
            record = future.result()
        except ArtiaugError as exc:
            plan.settle(index, None, str(exc))
            return
        plan.settle(index, record)
        if plan.error is not None:  # the reference was skipped while this attempt ran
            _remove_sample(run.out, record.name)
            return
        run.write()
        if self.progress:
            self.progress(run, record)

    def step(self) -> bool:
        """Fill the engine, wait for one task to end and hand it on; False once nothing is left to run."""
        self._fill()
        if not self.tasks:
            return False
        done, _ = wait(self.tasks, return_when=FIRST_COMPLETED)
        for future in done:
            self.tasks.pop(future)(future)
        return True


def sample(work: Path, references: dict[str, Path], out: Path, settings: Settings, mode: str = "synchronized",
           progress: Progress | None = None, engine: Engine | None = None) -> list[SampleRecord]:
    """``settings.per_shape`` accepted samples of every reference (object id -> folder), each exported
    and validated (corrected and trimmed where it fails), drawing new codes for rejected ones up to
    ``settings.attempts`` x ``per_shape`` attempts per reference; on ``engine`` (default: this
    process), with the same outcome on any.

    Attempts already under ``out`` (or ``out/rejected``) from an earlier run with the
    same settings, mode and synchronization are kept and reported again, not redone;
    those of an earlier run with other settings are removed, so the folder never mixes runs.

    A reference that cannot be sampled (its work-folder artefacts cannot be prepared for sampling)
    is skipped with one logged line naming it, why and what to do, and listed in ``report.json``
    under ``skipped``; the others carry on. Every reference skipped is an error.
    """
    run = SampleRun.open(work, references, out, settings, mode)
    scheduler = Scheduler(engine or Inline(), (lambda _, record: progress(record.name)) if progress else None)
    scheduler.add(run)
    try:
        while scheduler.step():
            pass
    finally:
        forget_states()
    return run.close()


def counts(name: str, records: list[SampleRecord]) -> ReferenceCounts:
    """What ``records`` come to, under ``name``: attempts, passes (as drawn, after correction, after
    trimming) and rejections by check."""
    fixed = [r for r in records if r.passed and not r.first_try]
    return ReferenceCounts(name, len(records), sum(r.passed for r in records), sum(r.first_try for r in records),
                           sum(not r.trimmed for r in fixed), sum(bool(r.trimmed) for r in fixed),
                           rejection_reasons(records))


def reference_counts(records: list[SampleRecord], references: list[str] | None = None) -> list[ReferenceCounts]:
    """:func:`counts` per reference: ``references``, or those of ``records`` in the order they first appear."""
    chosen = references if references is not None else list(dict.fromkeys(r.reference for r in records))
    return [counts(ref, [r for r in records if r.reference == ref]) for ref in chosen]


def rejection_reasons(records: list[SampleRecord]) -> dict[str, int]:
    """Rejections counted by the checks that failed (``sweep``, ``load_mujoco``, ...)."""
    counts: dict[str, int] = {}
    for r in records:
        for name in r.failed:
            counts[name] = counts.get(name, 0) + 1
    return counts
