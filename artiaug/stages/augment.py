"""The augment stage: every stage in order, from a dataset (or demo objects) to accepted samples."""

from __future__ import annotations

import logging
import shutil
import time
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path

from artiaug.card import CardFacts, dataset_card
from artiaug.errors import ArtiaugError
from artiaug.io.dataset import load_object
from artiaug.io.paths import keep_apart
from artiaug.io.workfolder import (
    ANIMATION_DIR,
    CARD_FILE,
    SETTINGS_FILE,
    SHEET_DIR,
    atomic_file,
    current,
    digest,
    write_json,
)
from artiaug.render import RenderError, animation, contact_sheet, framing, render, write_animation, write_png
from artiaug.settings import Settings
from artiaug.stages import Stages, quiet
from artiaug.stages.engine import Engine
from artiaug.stages.ingest import default_work, demo_data, ingest, split
from artiaug.stages.sample import SampleRecord, counts, read_report, reference_counts, sample, write_report
from artiaug.stages.sync import sync
from artiaug.stages.train import EpochProgress, fit_shots

log = logging.getLogger(__name__)


@dataclass
class AugmentSummary:
    """What one ``augment`` run did; written (with every sample) as ``report.json``.

    Attributes:
        shots: the training objects (references); ``held_out`` the category's other objects.
        attempted, passed, rejected: sample counts; ``first_try`` passed as drawn, ``corrected`` passed
            after correction (trimming aside), ``trimmed`` passed with a joint range trimmed;
            ``reasons`` counts rejections by failed check.
        stage_seconds: wall time of each stage.
        sheets: the contact sheets written; ``animations`` the sweep animations.
        skipped: references that could not be sampled, with why (the other references carry on).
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
    animations: list[str] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)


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


def write_animations(out: Path, references: dict[str, Path], records: list[SampleRecord], count: int) -> list[Path]:
    """A sweep animation (:func:`artiaug.render.animation`) of each reference and of its first ``count``
    accepted samples, as ``out/animations/<name>.gif``."""
    written = []
    for ref_id, folder in references.items():
        mine = [Path(r.path) for r in records if r.reference == ref_id and r.passed][:count]
        for name, path in [(ref_id, folder), *((p.name, p) for p in mine)]:
            try:
                frames = animation(load_object(path))
            except (RenderError, ArtiaugError) as exc:
                log.warning("no animation of %s: %s", name, exc)
                continue
            written.append(atomic_file(out / ANIMATION_DIR / f"{name}.gif", partial(write_animation, frames)))
    return written


def card_facts(summary: AugmentSummary, records: list[SampleRecord], settings: Settings, demo: bool) -> CardFacts:
    """What the dataset card of ``summary``'s output folder states; paths relative to that folder."""
    out = Path(summary.out)
    example = next((Path(r.path).name for r in records if r.passed), None)
    return CardFacts(summary.category, settings.seed, settings.per_shape, settings.source, summary.shots, demo,
                     reference_counts(records, summary.shots), example, settings.mjcf,
                     [Path(p).relative_to(out).as_posix() for p in summary.sheets],
                     [Path(p).relative_to(out).as_posix() for p in summary.animations])


@dataclass
class Prepared:
    """A category ready to sample (:func:`prepare`): its data (``demo``: built-in objects written there),
    work and output folders, shots (``references``: id -> object folder) and held-out objects, and
    the seconds each stage took."""

    category: str
    data: Path
    demo: bool
    work: Path
    out: Path
    shots: list[str]
    held_out: list[str]
    references: dict[str, Path]
    times: dict[str, float]


def prepare(data: Path | None, category: str, out: Path, settings: Settings, *, work: Path | None = None,
            device: str = "auto", force: bool = False, stages: Stages | None = None,
            epochs: EpochProgress | None = None) -> Prepared:
    """The stages before sampling: (demo data,) ingest, decompose, train, sync; ``out`` checked against
    the settings its samples were made with (see :func:`augment`)."""
    stages = stages or quiet
    work = Path(work) if work else default_work(category)
    out = Path(out)
    keep_apart(out, "--out", {"DATA": data, "--work": work})
    keep_apart(work, "--work", {"DATA": data}, may_hold=True)
    times: dict[str, float] = {}
    start = time.perf_counter()
    demo = data is None
    if data is None:
        data = work / "demo-data"
        if not any(data.glob("*/mobility.urdf")):
            count = max(6, settings.shots + 1)
            demo_data(data, category, count, settings.seed, force=True, progress=stages("demo data", count))
        times["demo data"] = time.perf_counter() - start
    t = time.perf_counter()
    ingested = ingest(Path(data), category, work, progress=stages("ingest", None))
    times["ingest"] = time.perf_counter() - t
    shots, held_out = split(ingested, settings.shots)
    resolved = {"settings": settings.as_dict(), "data": str(Path(data).resolve()), "shots": shots,
                "held_out": held_out,
                "articulation": {r.object_id: [j for j in r.joints if j["type"] != "fixed"]
                                 for r in ingested.objects if r.object_id in shots}}
    fingerprint = digest(resolved)
    if (out / SETTINGS_FILE).is_file() and current(out / SETTINGS_FILE, fingerprint) is None:
        if not force:
            raise ArtiaugError("this output folder holds samples made with other settings", path=out,
                               fix="choose another --out, or pass --force to replace it")
        shutil.rmtree(out)
    write_json(out / SETTINGS_FILE, {"fingerprint": fingerprint, **resolved})
    times.update(fit_shots(work, ingested, shots, settings, device, stages, epochs))
    t = time.perf_counter()
    sync(work, shots, settings.sync, seed=settings.seed, blend=settings.blend, device=device,
         progress=stages("sync", len(shots)))
    times["sync"] = time.perf_counter() - t
    folders = ingested.folders
    return Prepared(category, Path(data), demo, work, out, shots, held_out, {s: folders[s] for s in shots}, times)


def finish(prepared: Prepared, settings: Settings, records: list[SampleRecord]) -> AugmentSummary:
    """After sampling: contact sheets, sweep animations, the dataset card and ``report.json`` (the
    sample report with the summary added)."""
    out, times = prepared.out, dict(prepared.times)
    report = read_report(out)
    sampled = {r: f for r, f in prepared.references.items() if r not in report.skipped}
    t = time.perf_counter()
    sheets = write_sheets(out, sampled, records, settings.sheet)
    times["contact sheets"] = time.perf_counter() - t
    t = time.perf_counter()
    animated = write_animations(out, sampled, records, settings.animations) if settings.animations else []
    times["animations"] = time.perf_counter() - t
    total = counts("all", records)
    summary = AugmentSummary(prepared.category, str(prepared.data), str(out), prepared.shots, prepared.held_out,
                             attempted=total.attempted, passed=total.passed, rejected=total.attempted - total.passed,
                             first_try=total.first_try, corrected=total.corrected, trimmed=total.trimmed,
                             reasons=total.reasons, stage_seconds=times, sheets=[str(p) for p in sheets],
                             animations=[str(p) for p in animated], skipped=report.skipped)
    card = dataset_card(card_facts(summary, records, settings, prepared.demo))
    atomic_file(out / CARD_FILE, lambda staged: staged.write_text(card, encoding="utf-8"))
    write_report(out, replace(report, summary=asdict(summary)))
    return summary


def augment(data: Path | None, category: str, out: Path, settings: Settings, *, work: Path | None = None,
            device: str = "auto", force: bool = False, stages: Stages | None = None,
            epochs: EpochProgress | None = None, engine: Engine | None = None) -> AugmentSummary:
    """Every stage in order: (demo data,) ingest, decompose, train, sync, sample, contact sheets, sweep
    animations, dataset card, report.

    ``data`` None runs on procedural demo objects of ``category``. Each stage
    reuses what the work folder already holds for the same inputs and settings,
    and samples already written to ``out`` with the same settings are kept.
    ``stages(name, total)`` starts a stage's progress and returns its per-item callback.
    Samples are made on ``engine`` (default: this process), with the same outcome on any.
    """
    stages = stages or quiet
    prepared = prepare(data, category, out, settings, work=work, device=device, force=force, stages=stages,
                       epochs=epochs)
    t = time.perf_counter()
    records = sample(prepared.work, prepared.references, prepared.out, settings, engine=engine,
                     progress=stages("sample", len(prepared.shots) * settings.per_shape))
    prepared.times["sample"] = time.perf_counter() - t
    return finish(prepared, settings, records)
