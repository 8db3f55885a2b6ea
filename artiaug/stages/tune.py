"""The tune stage: a per-category setting chosen by leave-one-shot-out among the training shots.

The split is evaluate's (the first ``shots`` objects of the largest kinematic
group; the rest are the test set), and the test objects are read only by
ingest, which the split needs. Each fold holds one shot out: the bases are
fine-tuned on the other shots (their pieces from the decomposition cache, in a
work folder of the fold's own), and for each candidate setting those shots
are synchronized and ``draws`` codes drawn from each, composed in memory
(neither exported, validated nor corrected) and scored by the squared
Chamfer distance from the held-out shot to its nearest draw: MMD with one
test object, how well the draws from the others reach a shape of the
category they have not seen. The candidate with the least mean over the
folds is chosen.

Draws come from their own streams (``seeded_rng(seed, "tune", ...)``), none
of which ``sample`` or ``evaluate`` draws from.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from artiaug.compose import compose
from artiaug.errors import ArtiaugError
from artiaug.io.dataset import load_object
from artiaug.io.paths import keep_apart
from artiaug.io.workfolder import INGEST_FILE, TUNE_DIR, TUNE_FILE, write_json
from artiaug.metrics import chamfer_matrix, object_cloud
from artiaug.settings import Settings, with_setting
from artiaug.stages import Stages, quiet, seeded_rng
from artiaug.stages.evaluate import POINTS
from artiaug.stages.ingest import default_work, ingest, split
from artiaug.stages.sample import reference_state
from artiaug.stages.sync import sync
from artiaug.stages.train import fit_shots

PROTOCOL = "leave-one-shot-out among the training shots"


@dataclass
class Candidate:
    """One setting of the grid: its values (setting -> value as written), per held-out shot the squared
    Chamfer distance (normalised clouds) from it to its nearest draw, and their mean."""

    values: dict[str, str]
    folds: dict[str, float] = field(default_factory=dict)
    mean: float = float("nan")


@dataclass
class TuneResult:
    """A finished tune: the category, protocol, shots, draws per shot and seed, every candidate and the
    values of the chosen one (least mean)."""

    category: str
    protocol: str
    shots: list[str]
    draws: int
    seed: int
    candidates: list[Candidate]
    chosen: dict[str, str]
    seconds: float = 0.0

    def table(self) -> str:
        """Markdown: one row per candidate, the chosen one marked."""
        keys = list(self.candidates[0].values)
        head = [*keys, *(f"without {s}" for s in self.shots), "mean"]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for c in self.candidates:
            mark = "**" if c.values == self.chosen else ""
            cells = [*(c.values[k] for k in keys), *(f"{1e3 * c.folds[s]:.3f}" for s in self.shots),
                     f"{mark}{1e3 * c.mean:.3f}{mark}"]
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n\nsquared Chamfer x 10^3 from each held-out shot to its nearest draw\n"

    def toml(self) -> str:
        """The chosen values as lines of a settings file, with how they were chosen."""
        tables: dict[str, list[str]] = {}
        for key, value in self.chosen.items():
            table, _, name = key.rpartition(".")
            tables.setdefault(table or "augment", []).append(f"{name} = {value}")
        note = (f"# chosen by artiaug tune ({self.protocol}; shots {', '.join(self.shots)}; "
                f"{self.draws} draws per shot, seed {self.seed})")
        return "\n".join([note, *(line for t, rows in tables.items() for line in (f"[{t}]", *rows))]) + "\n"


def parse_grid(items: list[str]) -> dict[str, list[str]]:
    """``--grid`` items (``sync.spread=1,3,5``) as setting -> its candidate values, as written."""
    grid: dict[str, list[str]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        choices = [v.strip() for v in values.split(",") if v.strip()]
        if not sep or not key.strip() or not choices:
            raise ArtiaugError(f"'{item}' is not SETTING=VALUE,VALUE", element="--grid",
                               fix="write e.g. --grid sync.spread=1,3,5")
        if key.strip() in grid:
            raise ArtiaugError(f"'{key.strip()}' is given twice", element="--grid", fix="give each setting once")
        grid[key.strip()] = choices
    if not grid:
        raise ArtiaugError("nothing to tune", element="--grid", fix="give at least one --grid SETTING=VALUES")
    return grid


def candidates(settings: Settings, grid: dict[str, list[str]]) -> list[tuple[dict[str, str], Settings]]:
    """Every combination of the grid's values, each with ``settings`` so changed (each value checked
    and typed as a settings file's)."""
    out = []
    for combo in itertools.product(*grid.values()):
        values = dict(zip(grid, combo, strict=True))
        changed = settings
        for key, text in values.items():
            changed = with_setting(changed, key, text)
        out.append((values, changed))
    return out


def draw_clouds(work: Path, members: list[str], folders: dict[str, Path], settings: Settings, draws: int,
                seed: int) -> list[np.ndarray]:
    """(POINTS, 3) normalised clouds of ``draws`` synchronized codes drawn from each of ``members``
    (synchronized in ``work``), composed in memory as sampling composes them."""
    clouds = []
    for ref_id in members:
        ref = reference_state(work, ref_id, folders[ref_id], "synchronized", settings)
        for i in range(draws):
            drawn, _, _ = ref.gen.draw_valid(seeded_rng(seed, "tune", ref_id, i), settings.max_redraws)
            asset, _ = compose(ref.lay, drawn.displacements, ref.thickness, limits=drawn.limits,
                               unturn=settings.unturn)
            clouds.append(object_cloud(asset, POINTS, seeded_rng(seed, "tune cloud", ref_id, i)))
    return clouds


def tune(data: Path, category: str, out: Path, settings: Settings, grid: dict[str, list[str]], *,
         work: Path | None = None, draws: int = 40, device: str = "auto", stages: Stages | None = None
         ) -> TuneResult:
    """Score every candidate of ``grid`` by leave-one-shot-out; write ``out/tune.json``.

    Each fold's work folder is ``work/tune/without-<shot>``; a rerun reuses its fine-tuned bases.
    """
    stages = stages or quiet
    start = time.perf_counter()
    work = Path(work) if work else default_work(category)
    out = Path(out)
    keep_apart(out, "--out", {"DATA": data, "--work": work})
    options = candidates(settings, grid)
    ingested = ingest(Path(data), category, work, progress=stages("ingest", None))
    shots, _ = split(ingested, settings.shots)
    if len(shots) < 3:
        raise ArtiaugError(f"{len(shots)} shots leave too few to hold one out", element="--shots",
                           fix="use at least 3 shots")
    folders = ingested.folders
    seed = settings.seed
    held_clouds = {s: object_cloud(load_object(folders[s]), POINTS, seeded_rng(seed, "tune cloud", s))
                   for s in shots}
    result = [Candidate(values) for values, _ in options]
    for held in shots:
        members = [s for s in shots if s != held]
        fold = work / TUNE_DIR / f"without-{held}"
        write_json(fold / INGEST_FILE, ingested)
        step = stages(f"without {held}", len(options))
        for candidate, (values, changed) in zip(result, options, strict=True):
            step(", ".join(f"{k}={v}" for k, v in values.items()))
            fit_shots(fold, ingested, members, changed, device)
            sync(fold, members, changed.sync, seed=seed, blend=changed.blend, device=device)
            made = draw_clouds(fold, members, folders, changed, draws, seed)
            candidate.folds[held] = float(chamfer_matrix(made, [held_clouds[held]]).min())
    for candidate in result:
        candidate.mean = float(np.mean([candidate.folds[s] for s in shots]))
    best = min(result, key=lambda c: c.mean)
    tuned = TuneResult(category, PROTOCOL, shots, draws, seed, result, dict(best.values),
                       time.perf_counter() - start)
    write_json(out / TUNE_FILE, tuned)
    return tuned

