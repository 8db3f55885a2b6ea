"""The dataset stage: many categories in one run, their per-sample work spread over an engine.

Every category goes through the stages ``augment`` runs (its own settings file applies) and is
written to ``OUT/<Category>/`` exactly as ``augment`` writes it. Preparing a category (ingest,
decompose, fine-tuning, synchronization) is one task on the engine, so categories prepare in
parallel; each category's attempts are scheduled as soon as its bases exist. Each attempt's
randomness derives from the seed, the mode, its reference and its index alone, and each
reference's attempts are made exactly as a run one at a time makes them
(:class:`~artiaug.stages.sample.ReferencePlan`), so the same command gives the same assets
whatever the engine and the number of workers. A rerun resumes: finished attempts are kept,
unfinished ones redone, and the index is rebuilt from what is on disk.

``OUT/index.jsonl`` holds one line per accepted asset (see :func:`index_entries`) and
``OUT/report.json`` one record per category (:class:`CategoryReport`).
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

from artiaug.errors import ArtiaugError
from artiaug.io.paths import keep_apart
from artiaug.io.workfolder import INDEX_FILE, REPORT_FILE, SETTINGS_FILE, atomic_file, read_json, write_json
from artiaug.settings import Settings
from artiaug.stages.augment import Prepared, finish, prepare
from artiaug.stages.engine import Engine
from artiaug.stages.sample import SampleRecord, SampleRun, Scheduler, counts, forget_states, read_report

log = logging.getLogger(__name__)


@dataclass
class CategoryReport:
    """One category of a dataset run.

    Attributes:
        category: the category; ``out`` its output folder.
        wanted: accepted samples asked for (shots x per shape); ``attempted``, ``accepted`` so far.
        reasons: rejections by failed check.
        stage_seconds: wall time of each stage (``sample``: from the bases' arrival to the last attempt).
        skipped: references that could not be sampled, with why.
        error: why the category could not be made at all ("" when it was).
        finished: every attempt of the category is made.
    """

    category: str
    out: str
    wanted: int = 0
    attempted: int = 0
    accepted: int = 0
    reasons: dict[str, int] = field(default_factory=dict)
    stage_seconds: dict[str, float] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    error: str = ""
    finished: bool = False

    @property
    def rejected(self) -> int:
        return self.attempted - self.accepted


DatasetProgress = Callable[[CategoryReport], None]
"""Called with a category's report each time it changes (a category prepared, an attempt made)."""


@dataclass
class DatasetSummary:
    """What one ``dataset`` run did; written as ``report.json``.

    Attributes:
        out: the output folder; ``categories`` every category's report.
        assets: the accepted assets indexed.
        seconds: wall time; ``sampling_seconds`` from the first category's bases to the last attempt.
        width: the engine's tasks at once.
        workers: peak resident memory (MB) of each process that made attempts (``host:pid``).
    """

    out: str
    categories: list[CategoryReport]
    assets: int
    seconds: float
    sampling_seconds: float
    width: int
    workers: dict[str, float] = field(default_factory=dict)


def _prepare(data: Path | None, category: str, out: Path, settings: Settings, work: Path, device: str,
             force: bool) -> Prepared:
    """:func:`~artiaug.stages.augment.prepare` as a task (no progress to show where it runs)."""
    return prepare(data, category, out, settings, work=work, device=device, force=force)


def dataset(data: Path | None, categories: list[str], out: Path, settings: dict[str, Settings], engine: Engine, *,
            work: Path | None = None, device: str = "auto", force: bool = False,
            progress: DatasetProgress | None = None) -> DatasetSummary:
    """Every category of ``categories`` (each with its ``settings``) from ``data`` (None: the built-in demo
    objects) into ``out/<Category>``, on ``engine``, with work folders ``<work>/<Category>`` (default
    ``work/<Category>``). A category that cannot be made is reported with why and the others carry on;
    none made is an error."""
    if not categories:
        raise ArtiaugError("no categories", element="--categories", fix="name one or more, e.g. Laptop,Bucket")
    out = Path(out)
    root = Path(work) if work else Path("work")
    keep_apart(out, "--out", {"DATA": data, "--work": root})
    start = time.perf_counter()
    reports = {c: CategoryReport(c, str(out / c), wanted=settings[c].shots * settings[c].per_shape)
               for c in categories}
    runs: dict[str, tuple[Prepared, SampleRun, float]] = {}
    workers: dict[str, float] = {}
    sampled = [float("inf"), 0.0]  # when the first bases arrived, when the last attempt ended

    def tell(report: CategoryReport) -> None:
        if progress:
            progress(report)

    def made(run: SampleRun, record: SampleRecord) -> None:
        workers[record.worker] = max(workers.get(record.worker, 0.0), record.peak_mb)
        sampled[1] = time.perf_counter()
        category = run.settings.category
        tally = counts(category, run.records())
        report = reports[category]
        report.attempted, report.accepted, report.reasons = tally.attempted, tally.passed, tally.reasons
        tell(report)

    scheduler = Scheduler(engine, made)

    def prepared(category: str, future: Future) -> None:
        report = reports[category]
        try:
            ready: Prepared = future.result()
            run = SampleRun.open(ready.work, ready.references, ready.out, settings[category])
        except ArtiaugError as exc:
            log.warning("skipped category %s: %s", category, exc)
            report.error, report.finished = str(exc), True
            tell(report)
            return
        report.wanted = len(ready.shots) * settings[category].per_shape
        runs[category] = (ready, run, time.perf_counter())
        sampled[0] = min(sampled[0], runs[category][2])
        scheduler.add(run)
        tell(report)

    for category in categories:
        scheduler.submit(partial(prepared, category), _prepare, data, category, out / category, settings[category],
                         root / category, device, force)
    def close_finished() -> None:
        for category, (ready, run, began) in runs.items():
            if run.finished and not reports[category].finished:
                _finish(reports[category], ready, run, settings[category], began)
                tell(reports[category])

    try:
        while scheduler.step():
            close_finished()
        close_finished()  # runs whose every attempt an earlier run had made finish without a task
    finally:
        forget_states()
    made_any = [c for c in categories if not reports[c].error]
    if not made_any:
        first = reports[categories[0]].error
        raise ArtiaugError(f"no category could be made ({len(categories)} failed; {categories[0]}: {first})",
                           path=out, element="--categories", fix="see each category's reason above")
    entries = index_entries(out, made_any)
    atomic_file(out / INDEX_FILE, lambda staged: staged.write_text(
        "".join(json.dumps(e, sort_keys=True) + "\n" for e in entries), encoding="utf-8"))
    summary = DatasetSummary(str(out), [reports[c] for c in categories], len(entries), time.perf_counter() - start,
                             max(sampled[1] - sampled[0], 0.0), engine.width, workers)
    write_json(out / REPORT_FILE, summary)
    return summary


def _finish(report: CategoryReport, ready: Prepared, run: SampleRun, settings: Settings, began: float) -> None:
    """Close a category's finished run and write what ``augment`` writes after sampling."""
    report.finished = True
    try:
        records = run.close()
    except ArtiaugError as exc:
        report.error, report.skipped = str(exc), run.skipped()
        return
    ready.times["sample"] = time.perf_counter() - began
    summary = finish(ready, settings, records)
    report.attempted, report.accepted, report.reasons = summary.attempted, summary.passed, summary.reasons
    report.stage_seconds, report.skipped = summary.stage_seconds, summary.skipped


def index_entries(out: Path, categories: list[str]) -> list[dict]:
    """One entry per accepted asset under ``out/<Category>`` on disk, in category, reference and attempt
    order: its path (relative to ``out``), category, reference shot, seed, mode, attempt and code θ,
    movable joints (name, type, limits), bounding box (metres), APD, what validation said, and its
    provenance (``meta.json``'s record, the settings fingerprint and the data it came from)."""
    entries = []
    for category in categories:
        folder = out / category
        if not (folder / REPORT_FILE).is_file():
            continue
        settings = read_json(folder / SETTINGS_FILE)
        for record in read_report(folder).samples:
            asset = folder / record.name
            if not record.passed or not (asset / "mobility.urdf").is_file():
                continue
            meta = json.loads((asset / "meta.json").read_text(encoding="utf-8"))
            entries.append({
                "path": f"{category}/{record.name}", "category": category, "reference": record.reference,
                "seed": meta.get("artiaug", {}).get("seed"), "mode": record.mode, "attempt": record.attempt,
                "code": record.code, "joints": record.joints, "bbox": record.bbox, "apd": record.apd,
                "validate": {"passed": True, "first_try": record.first_try, "corrected": record.corrected,
                             "trimmed": record.trimmed, "failed_first": record.first_failed},
                "provenance": {**meta.get("artiaug", {}), "settings": settings.get("fingerprint"),
                               "data": Path(settings.get("data", "")).name, "source_id": meta.get("source_id")},
            })
    return entries


def digests(out: Path) -> dict[str, str]:
    """SHA-256 (hex) of ``out``'s index and of every file of every asset it lists, by path under ``out``:
    two runs delivered the same dataset where these agree."""
    out = Path(out)
    found = {INDEX_FILE: hashlib.sha256((out / INDEX_FILE).read_bytes()).hexdigest()}
    for line in (out / INDEX_FILE).read_text(encoding="utf-8").splitlines():
        asset = out / json.loads(line)["path"]
        for path in sorted(p for p in asset.rglob("*") if p.is_file()):
            found[path.relative_to(out).as_posix()] = hashlib.sha256(path.read_bytes()).hexdigest()
    return found
