"""The evaluate stage: our samples and the baselines against the held-out objects of a category.

Methods, all on the same split (the first ``shots`` objects of the largest
kinematic group as training shots, every other object of the category as the
test set) and the same seeds:

- ``shots``: the training objects themselves (no generation);
- ``scaling``: random per-link anisotropic scaling in [0.8, 1.25] per axis, joints moved with it;
- ``independent``: ours with an independent code per piece instead of synchronized codes;
- ``ours``: synchronized codes.

Generated samples are exported and validated exactly as ``augment`` does, so
validity (the share delivered) is measured alongside the distribution
metrics, which are computed on the accepted samples (every draw for
``uncorrected``), COV and 1-NNA also balanced (see :mod:`artiaug.metrics`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from artiaug.errors import ArtiaugError
from artiaug.io.dataset import load_object
from artiaug.io.paths import keep_apart
from artiaug.io.workfolder import EVALUATION_FILE, REPORT_FILE, write_json
from artiaug.metrics import DRAWS, Scores, object_cloud, score
from artiaug.settings import Settings
from artiaug.stages import Progress, Stages, quiet, seeded_rng
from artiaug.stages.ingest import default_work, ingest, split
from artiaug.stages.sample import read_report, sample
from artiaug.stages.sync import sync
from artiaug.stages.train import fit_shots

METHODS = ("shots", "scaling", "independent", "uncorrected", "ours")
MODE = {"scaling": "scaling", "independent": "independent", "uncorrected": "synchronized", "ours": "synchronized"}
UNCORRECTED = "uncorrected"
"""Ours without the physics step: ``per_shape`` codes drawn per shot, neither corrected, trimmed nor
settled, and every draw scored (validity is then the share that passed as drawn), so that what
correction does to the distribution shows against ``ours``."""
POINTS = 4096


@dataclass
class MethodResult:
    """One method on one seed: its scores (over the accepted samples, which are what a user receives;
    over every draw for :data:`UNCORRECTED`) and,
    for generated samples, the attempts, those accepted (``valid``), those that passed as drawn
    (``first_try``) and the mean APD of the accepted ones (a share of the diagonal)."""

    method: str
    seed: int
    scores: Scores
    attempted: int
    valid: int | None
    first_try: int | None = None
    apd: float | None = None

    @property
    def validity(self) -> float | None:
        return self.valid / self.attempted if self.valid is not None and self.attempted else None


@dataclass
class Evaluation:
    """Every method on every seed, for one category; ``table()`` gives the markdown summary."""

    category: str
    shots: list[str]
    test: list[str]
    per_shape: int
    seeds: list[int]
    results: list[MethodResult] = field(default_factory=list)
    seconds: float = 0.0

    def mean(self, method: str) -> dict[str, float | None]:
        """Each score's mean over the seeds (a balanced one's spread: the mean of its per-seed standard
        deviations over the draws), validity and first try as shares of the attempts, APD."""
        mine = [r for r in self.results if r.method == method]
        out: dict[str, float | None] = {k: float(np.mean([getattr(r.scores, k) for r in mine]))
                                        for k in ("mmd", "cov", "cov_balanced", "cov_sd", "nna", "nna_sd", "jsd")}
        valid = [r.validity for r in mine if r.validity is not None]
        out["validity"] = float(np.mean(valid)) if valid else None
        first = [r.first_try / r.attempted for r in mine if r.first_try is not None and r.attempted]
        out["first_try"] = float(np.mean(first)) if first else None
        apd = [r.apd for r in mine if r.apd is not None]
        out["apd"] = float(np.mean(apd)) if apd else None
        return out

    def table(self) -> str:
        """Markdown table: MMD x10^3, COV % (every sample; balanced, with its spread), 1-NNA % (balanced),
        JSD over the accepted samples, first-try and corrected validity % of the attempts, APD x10^2;
        means over the seeds."""
        lines = [f"**{self.category}** ({len(self.shots)} shots, {len(self.test)} test objects, "
                 f"{self.per_shape} accepted samples asked per shot, seeds {', '.join(map(str, self.seeds))}; "
                 f"balanced: as many samples as test objects, {DRAWS} draws, mean ± standard deviation)", "",
                 "| method | MMD ×10³ ↓ | COV % ↑ | COV % balanced ↑ | 1-NNA % balanced ↓ | JSD ↓ | first try % ↑ "
                 "| valid % ↑ | APD ×10² ↓ |",
                 "|---|---|---|---|---|---|---|---|---|"]
        for method in METHODS:
            if not any(r.method == method for r in self.results):
                continue
            m = self.mean(method)

            def share(key: str, m: dict = m) -> str:
                return "-" if m[key] is None else f"{100 * m[key]:.1f}"

            apd = "-" if m["apd"] is None else f"{100 * m['apd']:.3f}"
            lines.append(f"| {method} | {1e3 * m['mmd']:.3f} | {100 * m['cov']:.1f} "
                         f"| {100 * m['cov_balanced']:.1f} ± {100 * m['cov_sd']:.1f} "
                         f"| {100 * m['nna']:.1f} ± {100 * m['nna_sd']:.1f} | "
                         f"{m['jsd']:.4f} | {share('first_try')} | {share('validity')} | {apd} |")
        return "\n".join(lines) + "\n"


def clouds(folders: list[Path], seed: int, progress: Progress | None = None) -> list[np.ndarray]:
    """(POINTS, 3) normalised surface cloud of each object folder at rest, drawn from ``seed`` and the
    folder's name: the clouds every method is scored on."""
    out = []
    for folder in folders:
        if progress:
            progress(folder.name)
        out.append(object_cloud(load_object(folder), POINTS, seeded_rng(seed, "cloud", folder.name)))
    return out


def evaluate(data: Path, category: str, out: Path, settings: Settings, *, work: Path | None = None,
             seeds: list[int] | None = None, methods: tuple[str, ...] = METHODS, device: str = "auto",
             stages: Stages | None = None, score_only: bool = False) -> Evaluation:
    """Score every method against the held-out objects; write ``out/evaluation.json`` and ``out/<category>.md``.

    The bases are fine-tuned once (seed ``settings.seed``); each seed then
    synchronizes, samples and scores anew. With ``score_only``, the samples an
    earlier evaluation left in ``out`` are scored again as they are (after a
    change to the metrics), and nothing is trained, synchronized or sampled.
    """

    for method in methods:
        if method not in METHODS:
            raise ArtiaugError(f"unknown method '{method}'", element="--methods", fix=f"use {', '.join(METHODS)}")
    stages = stages or quiet
    seeds = seeds or [0, 1, 2]
    start = time.perf_counter()
    work = Path(work) if work else default_work(category)
    out = Path(out)
    keep_apart(out, "--out", {"DATA": data, "--work": work})
    ingested = ingest(Path(data), category, work, progress=stages("ingest", None))
    shots, test_ids = split(ingested, settings.shots)
    if not test_ids:
        raise ArtiaugError(f"no held-out objects of '{category}' left after {len(shots)} shots", path=data,
                           element="--shots", fix="use fewer shots or more objects")
    folders = ingested.folders
    if not score_only:
        fit_shots(work, ingested, shots, settings, device, stages)
    test = clouds([folders[t] for t in test_ids], 0, stages("test clouds", len(test_ids)))
    result = Evaluation(category, shots, test_ids, settings.per_shape, list(seeds))
    for seed in seeds:
        if "shots" in methods:
            given = clouds([folders[s] for s in shots], seed)
            result.results.append(MethodResult("shots", seed, score(given, test, seeded_rng(seed, "score", "shots")),
                                               len(shots), None))
        run = replace(settings, seed=seed)
        if not score_only and any(m in methods for m in ("independent", "ours")):
            sync(work, shots, run.sync, seed=seed, blend=run.blend, device=device,
                 progress=stages(f"sync {seed}", len(shots)))
        for method in methods:
            if method == "shots":
                continue
            target = out / method / f"seed{seed}"
            mine = (replace(run, attempts=1, trim=False, correct=replace(run.correct, enabled=False))
                    if method == UNCORRECTED else run)
            if score_only and not (target / REPORT_FILE).is_file():
                raise ArtiaugError(f"no {method} samples of seed {seed} to score", path=target, element="--score-only",
                                   fix="run the same evaluate without --score-only first")
            records = read_report(target).samples if score_only else sample(
                work, {s: folders[s] for s in shots}, target, mine, MODE[method],
                progress=stages(f"{method} {seed}", len(shots) * run.per_shape))
            paths = [Path(r.path) for r in records if r.passed or method == UNCORRECTED]
            if not paths:
                raise ArtiaugError(f"no {method} sample of seed {seed} was accepted in {len(records)} attempts",
                                   path=target, fix="raise [augment] attempts, or look at the rejected reports")
            made = clouds(paths, seed, stages(f"score {method} {seed}", len(paths)))
            accepted = [r for r in records if r.passed]
            result.results.append(MethodResult(method, seed, score(made, test, seeded_rng(seed, "score", method)),
                                               len(records), len(accepted), sum(r.first_try for r in records),
                                               float(np.mean([r.apd for r in accepted])) if accepted else None))
    result.seconds = time.perf_counter() - start
    write_json(out / EVALUATION_FILE, {"summary": result, "means": {m: result.mean(m) for m in methods}})
    (out / f"{category}.md").write_text(result.table(), encoding="utf-8")
    return result
