"""The ``artiaug`` command line: one thin command per stage.

Each command parses options, builds the stage's config, calls one function of
:mod:`artiaug.stages`, and prints a summary table. Errors of the
:class:`~artiaug.errors.ArtiaugError` family are caught here only, printed as
one line, and end the program with status 2; a failed validation ends it with 1.
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import wraps
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.console import Console
from rich.logging import RichHandler
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TaskID, TextColumn, TimeElapsedColumn
from rich.table import Table

from artiaug.errors import ArtiaugError, check_device, check_number, check_seed
from artiaug.io.dataset import category_of, read_meta
from artiaug.io.paths import keep_apart
from artiaug.io.workfolder import (
    ANIMATION_DIR,
    CARD_FILE,
    DECOMPOSE_FILE,
    INDEX_FILE,
    INGEST_FILE,
    MODEL_FILE,
    REPORT_FILE,
    SETTINGS_FILE,
    SHEET_DIR,
    SYNC_FILE,
    TRAIN_FILE,
    TUNE_FILE,
    read_json,
    write_json,
)
from artiaug.settings import Mode, load_settings
from artiaug.simready import SimReadyConfig
from artiaug.stages import convert as convert_stage
from artiaug.stages import decompose as decompose_stage
from artiaug.stages import ingest as ingest_stage
from artiaug.stages.engine import engine
from artiaug.validate import ValidateConfig
from artiaug.validate.report import Contacts, Others

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Generate simulator-ready articulated objects from a few PartNet-Mobility examples.")
# in a log (stderr not a terminal), a line of text stays one line and the closing tables get room for their
# columns, where rich would lay them out at 80
console = Console(stderr=True, soft_wrap=True, width=None if sys.stderr.isatty() else 160)

WorkOption = Annotated[Path | None, typer.Option("--work", help="Work folder (default: work/<Category>).")]
CategoryOption = Annotated[str | None, typer.Option("--category", help="Category, to find work/<Category>.")]
SettingsOption = Annotated[Path | None, typer.Option("--settings",
                                                     help="Settings file (default: pipelines/<category>.toml).")]
DeviceOption = Annotated[str, typer.Option("--device", help="auto (a GPU when present), cpu or cuda.")]
FormatOption = Annotated[str | None, typer.Option("--format", help="urdf, mjcf or urdf,mjcf: mjcf writes model.xml "
                                                                   "beside each mobility.urdf (always written).")]
FORMATS = ("urdf", "mjcf")
AnimationsOption = Annotated[bool, typer.Option(help="Sweep animations (GIF) of each reference and its first "
                                                     "samples (how many: settings, 3).")]
JobsOption = Annotated[int, typer.Option("--jobs", help="Worker processes for the per-sample work "
                                                        "(1: this process).")]
RayOption = Annotated[bool, typer.Option(
    "--ray", help="Run the per-sample work as Ray tasks: on a local Ray runtime (of --jobs CPUs where more than 1, "
                  "else of every core), or on the cluster at --ray-address. Needs pip install 'artiaug\\[ray]'.")]
RayAddressOption = Annotated[str | None, typer.Option(
    "--ray-address", help="With --ray: the Ray cluster to join ('auto': the one this machine belongs to).")]


def _mjcf(formats: str | None) -> bool | None:
    """Whether ``--format`` asks for MJCF (``None`` where it was not given; every folder has its URDF,
    which validation reads); a format other than urdf and mjcf is a one-line error."""
    if formats is None:
        return None
    asked = [f.strip().lower() for f in formats.split(",") if f.strip()]
    if not asked or any(f not in FORMATS for f in asked):
        raise ArtiaugError(f"--format {formats!r} cannot be used", element="--format",
                           fix="use urdf, mjcf or urdf,mjcf")
    return "mjcf" in asked


def _counts(minimum: int, **given: int | None) -> None:
    """A one-line error for each count option (``per_category=3`` is ``--per-category``) given below
    ``minimum``; typer's own range check prints a box of usage instead."""
    for name, value in given.items():
        if value is not None:
            check_number(value, name, at_least=minimum)


@app.callback()
def main(verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Show debug logging.")] = False) -> None:
    # on a terminal, rich's layout; in a log, one line per message, never wrapped at 80 columns
    handler = (RichHandler(console=console, show_path=False, show_time=False) if console.is_terminal
               else logging.StreamHandler(sys.stderr))
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO,
                        format="%(message)s" if console.is_terminal else "%(levelname)s %(message)s",
                        handlers=[handler], force=True)
    logging.getLogger("OpenGL").setLevel(logging.WARNING)


class Stopped(BaseException):
    """SIGTERM received: raised where the command is, so that its staging folders are removed on the way out."""


def _on_sigterm(signum: int, frame: Any) -> None:
    raise Stopped


def _command(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Run ``fn``, turning an ArtiaugError into one red line and exit status 2, and an interrupt
    (Ctrl-C, SIGTERM) into one line and the shell's status for it (130, 143) once every staging
    folder the command had open is removed; finished work (cached pieces, written stages) is kept."""

    @wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        main = threading.current_thread() is threading.main_thread()  # only there can a handler be set
        previous = signal.signal(signal.SIGTERM, _on_sigterm) if main else None
        try:
            # options every command checks alike, before any stage runs, not when the first one reaches for them
            if "device" in kwargs:
                check_device(kwargs["device"])
            if kwargs.get("seed") is not None:
                check_seed(kwargs["seed"])
            return fn(*args, **kwargs)
        except ArtiaugError as exc:
            console.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None
        except (KeyboardInterrupt, Stopped) as exc:
            name = "SIGTERM" if isinstance(exc, Stopped) else "interrupted"
            console.print(f"[bold red]stopped ({name}):[/] finished work is kept; run the command again to "
                          "resume", highlight=False, soft_wrap=True)
            raise typer.Exit(143 if isinstance(exc, Stopped) else 130) from None
        finally:
            if main:
                signal.signal(signal.SIGTERM, previous)

    return wrapper


class _Step:
    """The callback of :func:`_progress`: called, it marks the start of the next item; :meth:`note` only
    says what the current item is doing."""

    def __init__(self, bar: Progress, task: TaskID) -> None:
        self.bar, self.task, self.first = bar, task, True

    def __call__(self, item: str) -> None:
        if not self.first:
            self.bar.advance(self.task)
        self.first = False
        self.bar.update(self.task, item=item)

    def note(self, what: str) -> None:
        self.bar.update(self.task, item=what)


@contextmanager
def _progress(label: str, total: int | None) -> Iterator[_Step]:
    """A transient progress bar; the yielded callback marks the start of the next item."""
    with Progress(TextColumn(f"{label} [bold]{{task.fields[item]}}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=console, transient=True) as bar:
        yield _Step(bar, bar.add_task(label, total=total, item=""))


@app.command()
@_command
def ingest(
    data: Annotated[Path, typer.Argument(help="PartNet-Mobility dataset/ folder or one object folder.")],
    category: Annotated[str, typer.Option(help="Category to take (meta.json model_cat).")],
    work: WorkOption = None,
) -> None:
    """Read a category's objects, group them by kinematic structure and match their links."""
    work = work or ingest_stage.default_work(category)
    with _progress("ingest", None) as step:
        summary = ingest_stage.ingest(data, category, work, progress=step)
    table = Table(title=f"{category}: {len(summary.objects)} objects taken, {len(summary.skipped)} skipped")
    for col in ("object", "links", "joints", "faces", "group"):
        table.add_column(col)
    group_of = {m: i for i, g in enumerate(summary.groups) for m in g.members}
    for rec in summary.objects:
        joints = ", ".join(f"{j['type']}" for j in rec.joints if j["type"] != "fixed")
        table.add_row(rec.object_id, str(len(rec.links)), joints, str(rec.faces), str(group_of[rec.object_id]))
    console.print(table)
    for i, g in enumerate(summary.groups):
        console.print(f"group {i} {g.signature}: {len(g.members)} objects, parts {', '.join(g.part_keys)}")
    for skip in summary.skipped:
        console.print(f"[yellow]skipped[/] {skip.folder}: {skip.reason}", highlight=False)
    console.print(f"wrote {work / INGEST_FILE}")


def _work(work: Path | None, category: str | None) -> Path:
    """The work folder: ``--work``, else ``work/<--category>``, else the only one under ``work/``."""
    if work:
        return work
    if category:
        return ingest_stage.default_work(category)
    found = sorted(p.parent for p in Path("work").glob(f"*/{INGEST_FILE}"))
    if len(found) != 1:
        raise ArtiaugError(f"{len(found)} ingested work folders under work/", element="--work",
                           fix="pass --work or --category")
    return found[0]


@app.command()
@_command
def decompose(
    work: WorkOption = None,
    category: CategoryOption = None,
    settings: SettingsOption = None,
    threshold: Annotated[float | None, typer.Option(help="CoACD concavity threshold; lower is finer "
                                                         "(default: settings, 0.05).")] = None,
    max_pieces: Annotated[int | None, typer.Option(help="Most convex pieces per link, CoACD's max_convex_hull "
                                                        "(default: settings, 16).")] = None,
    jobs: Annotated[int | None, typer.Option(help="Worker processes (default: one per CPU).")] = None,
    seed: Annotated[int | None, typer.Option(help="Random seed, CoACD and surface samples (default: settings, "
                                                  "0).")] = None,
) -> None:
    """Split every link into convex pieces and carry each object's pieces onto the others of its group."""
    from dataclasses import replace

    _counts(1, max_pieces=max_pieces, jobs=jobs)
    work = _work(work, category)
    ingested = ingest_stage.read_ingest(work)
    config = load_settings(ingested.category, settings).decompose
    given = {"threshold": threshold, "max_convex_hull": max_pieces, "seed": seed}
    config = replace(config, **{k: v for k, v in given.items() if v is not None})
    links = sum(len(rec.links) for rec in ingested.objects)
    with _progress("decompose", links) as step:
        summary = decompose_stage.decompose(work, config, jobs=jobs, progress=step)
    table = Table(title=f"{summary.category}: {sum(len(lp.pieces) for lp in summary.links)} pieces in "
                        f"{len(summary.links)} links")
    for col in ("object", "pieces per link", "faces", "seconds", "cached"):
        table.add_column(col)
    for object_id in dict.fromkeys(lp.object_id for lp in summary.links):
        mine = [lp for lp in summary.links if lp.object_id == object_id]
        table.add_row(object_id, ", ".join(f"{lp.link} {len(lp.pieces)}" for lp in mine),
                      str(sum(lp.faces for lp in mine)), f"{sum(lp.seconds for lp in mine):.1f}",
                      f"{sum(lp.cached for lp in mine)}/{len(mine)}")
    console.print(table)
    flagged = [t for t in summary.transfers if t.flagged]
    for t in flagged:
        console.print(f"[yellow]flagged[/] {t.reference} -> {t.other}: pieces {t.flagged} have "
                      f"{'empty' if t.empty else 'tiny'} counterparts (under {config.min_points} points: "
                      f"nothing of their kind there): left out of training, moved with the pieces around them",
                      highlight=False)
    agreement = summary.agreement()
    misses = ", ".join(f"{mine} as {theirs} {n}" for (mine, theirs), n in summary.disagreements().most_common(3))
    console.print(f"{len(summary.transfers)} transfers, {len(flagged)} with flagged pieces; part names agree "
                  f"for {'-' if agreement is None else f'{agreement:.1%}'} of pieces"
                  f"{f' (most often missed: {misses})' if misses else ''}; "
                  f"pieces {summary.seconds_pieces:.1f} s, transfer {summary.seconds_transfer:.1f} s")
    console.print(f"wrote {work / DECOMPOSE_FILE}")


@app.command()
@_command
def convert(
    object_dir: Annotated[Path, typer.Argument(help="A PartNet-Mobility object folder.")],
    out_dir: Annotated[Path, typer.Argument(help="Folder to write (must not exist unless --force).")],
    force: Annotated[bool, typer.Option(help="Replace an existing output folder.")] = False,
    density: Annotated[float, typer.Option(help="Density for link masses, kg/m^3.")] = 500.0,
    damping_time: Annotated[float, typer.Option(help="Seconds in which joint damping slows what a joint carries "
                                                     "to 1/e of its speed; 0 for no damping.")] = 1.0,
    collision: Annotated[convert_stage.Collision, typer.Option(help="pieces (convex pieces per link) or hull "
                                                                    "(one per visual).")]
    = "pieces",
    threshold: Annotated[float | None, typer.Option(help="CoACD concavity threshold for --collision pieces "
                                                         "(default: settings, 0.05).")] = None,
    max_pieces: Annotated[int | None, typer.Option(help="Most convex pieces per link, CoACD's max_convex_hull "
                                                        "(default: settings, 16).")] = None,
    refine: Annotated[bool, typer.Option(help="Sweep first, and decompose the links whose pieces collide again "
                                              "finer (threshold 0.02, up to 64 pieces).")] = True,
    trim_limits: Annotated[bool, typer.Option(help="Trim the limits of joints whose parts still pass through each "
                                                   "other to where contact begins (recorded in meta.json).")]
    = False,
    settings: SettingsOption = None,
    formats: FormatOption = None,
) -> None:
    """Write one object back, shape unchanged, as a sim-ready URDF + OBJ folder.

    The decomposition takes the \\[decompose] table of the settings of the object's category
    (meta.json model_cat), which --threshold and --max-pieces override.
    """
    from dataclasses import replace

    _counts(1, max_pieces=max_pieces)
    decompose = load_settings(category_of(read_meta(object_dir)), settings).decompose
    decompose = replace(decompose, threshold=decompose.threshold if threshold is None else threshold,
                        max_convex_hull=max_pieces or decompose.max_convex_hull)
    config, mjcf = SimReadyConfig(density=density, damping_time=damping_time), bool(_mjcf(formats))
    with _progress("convert", None) as step:
        out = convert_stage.convert(object_dir, out_dir, config=config, force=force, collision=collision,
                                    decompose_config=decompose, refine=convert_stage.FINE_PIECES if refine else None,
                                    trim=trim_limits, progress=step.note, mjcf=mjcf)
    console.print(f"wrote {out}")


@app.command()
@_command
def validate(
    asset_dirs: Annotated[list[Path], typer.Argument(help="Folders with a mobility.urdf.")],
    report: Annotated[Path | None, typer.Option(help="Write the JSON report here.")] = None,
    steps: Annotated[int, typer.Option(help="Joint values per sweep.")] = 64,
    tolerance: Annotated[float, typer.Option(help="Allowed new penetration, fraction of bbox diagonal.")] = 0.01,
    pybullet: Annotated[bool, typer.Option(help="Also load each asset in PyBullet.")] = True,
    sapien: Annotated[bool, typer.Option(help="Also load each asset in SAPIEN 3 (pip install "
                                              "'artiaug\\[sapien]').")] = False,
    genesis: Annotated[bool, typer.Option(help="Also load each asset in Genesis (pip install "
                                               "'artiaug\\[genesis]').")] = False,
    contacts: Annotated[Contacts, typer.Option(help="geoms (every pair of collision meshes) or bodies (deepest "
                                               "contact per body pair).")] = "geoms",
    others: Annotated[Others, typer.Option(help="Where the other joints sit while one sweeps: limits (at rest, "
                                           "then at their limits) or rest (at rest only).")] = "limits",
    reference: Annotated[Path | None, typer.Option(help="The asset these were made from (same links, joints and "
                                                        "collision pieces): each sweep's starting pose may be no "
                                                        "deeper than the reference's.")] = None,
) -> None:
    """Load in MuJoCo and PyBullet (and SAPIEN, Genesis), sweep every joint, check penetration and dynamics.

    Without --reference, penetration already there at rest is listed (the 'at rest' column) and fails only
    beyond 5% of the diagonal, a part inside another.
    """
    config = ValidateConfig(steps=steps, tolerance=tolerance, pybullet=pybullet, sapien=sapien, genesis=genesis,
                            contacts=contacts, others=others)
    if report:
        keep_apart(report, "--report", {**{f"ASSET_DIRS {d.name}": d for d in asset_dirs}, "--reference": reference},
                   file=True)
    with _progress("validate", len(asset_dirs)) as step:
        reports = convert_stage.validate(asset_dirs, config, progress=step, reference=reference, detail=step.note)
    table = Table(title=f"{sum(r.passed for r in reports)}/{len(reports)} assets pass")
    for col in ("asset", "result", "worst new penetration", "at rest", "APD x10^2", "detail"):
        table.add_column(col)
    for r in reports:
        worst = f"{r.worst.fraction:.2%} {r.worst.body_a}|{r.worst.body_b}" if r.worst else "-"
        rest = ", ".join(f"{k} {v:.1%}" for k, v in r.rest_contacts.items() if v > tolerance) or "-"
        table.add_row(Path(r.path).name, "[green]pass[/]" if r.passed else "[red]FAIL[/]", worst, rest,
                      f"{100 * r.apd:.3f}", "" if r.passed else r.summary())
    console.print(table)
    if report:
        write_json(report, {"config": config, "passed": sum(r.passed for r in reports), "total": len(reports),
                            "assets": reports})
        console.print(f"wrote {report}")
    if not all(r.passed for r in reports):
        raise typer.Exit(1)


def _epoch_progress(label: str) -> Any:
    return Progress(TextColumn(f"{label} epoch"), BarColumn(), MofNCompleteColumn(),
                    TextColumn("chamfer {task.fields[loss]}"), TimeElapsedColumn(), console=console, transient=True)


@app.command()
@_command
def pretrain(
    out: Annotated[Path, typer.Option(help="Checkpoint to write (a .json record goes beside it).")],
    data: Annotated[Path | None, typer.Option(help="PartNet-Mobility dataset/ folder for real pieces.")] = None,
    categories: Annotated[str, typer.Option(help="Comma-separated categories of --data to take pieces from.")]
    = "StorageFurniture,Refrigerator,Faucet,Microwave,TrashCan,Oven",
    pairs: Annotated[int, typer.Option(help="Procedural corpus pairs.")] = 400,
    per_category: Annotated[int, typer.Option(help="Most piece pairs per dataset category.")] = 100,
    epochs: Annotated[int, typer.Option(help="Epochs.")] = 20,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    device: DeviceOption = "auto",
) -> None:
    """Train the basis network from scratch on the transfer corpus."""
    _counts(1, pairs=pairs, per_category=per_category, epochs=epochs)
    # deferred: it loads torch (seconds), which --help and the light commands do without
    from artiaug.deform.train import TrainConfig
    from artiaug.stages.train import pretrain as run

    with _epoch_progress("pretrain") as bar:
        task = bar.add_task("pretrain", total=epochs, loss="-")
        record = run(out, pairs=pairs, data=data, categories=[c for c in categories.split(",") if c] if data else None,
                     per_category=per_category, config=TrainConfig(epochs=epochs, seed=seed), device=device,
                     progress=lambda e, loss: bar.update(task, completed=e + 1, loss=f"{loss:.3g}"))
    _training_table("pretrain", record)
    console.print(f"wrote {out}")


@app.command()
@_command
def train(
    work: WorkOption = None,
    category: CategoryOption = None,
    settings: SettingsOption = None,
    weights: Annotated[Path | None, typer.Option(help="Starting weights (default: the shipped ones).")] = None,
    epochs: Annotated[int | None, typer.Option(help="Epochs (default: settings, 8).")] = None,
    seed: Annotated[int | None, typer.Option(help="Random seed (default: settings, 0).")] = None,
    device: DeviceOption = "auto",
) -> None:
    """Fine-tune the basis network on the decomposed pieces of a work folder (the settings' \\[train] table)."""
    from dataclasses import replace

    # deferred: it loads torch (seconds), which --help and the light commands do without
    from artiaug.stages.train import FINE_TUNE, fine_tune

    _counts(1, epochs=epochs)
    work = _work(work, category)
    resolved = load_settings(ingest_stage.read_ingest(work).category, settings)
    config = replace(FINE_TUNE, epochs=epochs or resolved.train.epochs, lr=resolved.train.lr,
                     freeze_encoder=resolved.train.freeze_encoder, physics=resolved.train.physics,
                     seed=resolved.seed if seed is None else seed)
    with _epoch_progress("train") as bar:
        task = bar.add_task("train", total=config.epochs, loss="-")
        record = fine_tune(work, weights=weights, config=config, max_pairs=resolved.train.max_pairs, device=device,
                           progress=lambda e, loss: bar.update(task, completed=e + 1, loss=f"{loss:.3g}"),
                           settings=resolved)
    _training_table("train", record)
    console.print(f"wrote {work / MODEL_FILE}")


def _training_table(label: str, record: dict) -> None:
    table = Table(title=f"{label}: {record['seconds']:.0f} s")
    physics = record.get("epoch_physics") or []
    columns = ["pairs", "epochs", "first epoch chamfer", "last epoch chamfer", "fit before", "fit after"]
    for col in columns + (["L_phy first, last epoch"] if physics else []):
        table.add_column(col)
    losses = record["epoch_chamfer"]
    pairs = record.get("pairs") or sum(record.get("corpus", {}).values())
    row = [str(pairs), str(len(losses)), f"{losses[0]:.4g}", f"{losses[-1]:.4g}",
           f"{record['fit_before']:.4g}" if "fit_before" in record else "-",
           f"{record['fit_after']:.4g}" if "fit_after" in record else "-"]
    table.add_row(*row, *([f"{physics[0]:.3g}, {physics[-1]:.3g}"] if physics else []))
    console.print(table)


@app.command("demo-data")
@_command
def demo_data(
    out: Annotated[Path, typer.Argument(help="Folder to write the objects into.")],
    category: Annotated[str, typer.Option(help="Scissors, StorageFurniture or Eyeglasses.")] = "Scissors",
    count: Annotated[int, typer.Option(help="Number of objects.")] = 6,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    force: Annotated[bool, typer.Option(help="Replace existing object folders.")] = False,
) -> None:
    """Write procedural objects in PartNet-Mobility layout (no dataset needed)."""
    _counts(1, count=count)
    with _progress("demo-data", count) as step:
        written = ingest_stage.demo_data(out, category, count, seed, force=force, progress=step)
    console.print(f"wrote {len(written)} {category} objects under {out}")


@contextmanager
def _stages() -> Iterator[Callable[[str, int | None], Callable[[str], None]]]:
    """One progress bar per stage, kept on screen when the stage is done."""
    with Progress(TextColumn("{task.description:<10} [bold]{task.fields[item]}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=console) as bar:
        def finish() -> None:  # a stage that skipped its work still shows as done
            if bar.tasks:
                last = bar.tasks[-1]
                bar.update(last.id, completed=last.total or 1, total=last.total or 1, item="")

        def start(stage: str, total: int | None) -> Callable[[str], None]:
            finish()
            task = bar.add_task(stage, total=total, item="")

            def step(item: str) -> None:
                bar.update(task, item=item)
                bar.advance(task)

            return step

        yield start
        finish()


def _members(work: Path) -> list[str]:
    """The training shots of a work folder: those ``train`` fine-tuned on, else the largest group."""
    members = read_json(work / TRAIN_FILE).get("members") if (work / TRAIN_FILE).is_file() else None
    return list(members) if members else ingest_stage.split(ingest_stage.read_ingest(work), 10**6)[0]


@app.command()
@_command
def sync(
    work: WorkOption = None,
    category: CategoryOption = None,
    settings: SettingsOption = None,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    device: DeviceOption = "auto",
) -> None:
    """Per-piece coefficients towards every shot, synchronized into global codes, and their Gaussian mixture."""
    # deferred: it loads torch (seconds), which --help and the light commands do without
    from artiaug.stages.sync import sync as run

    work = _work(work, category)
    members = _members(work)
    resolved = load_settings(ingest_stage.read_ingest(work).category, settings)
    with _progress("sync", len(members)) as step:
        records = run(work, members, resolved.sync, seed=seed, blend=resolved.blend, device=device, progress=step)
    table = Table(title=f"synchronized {len(records)} references")
    for col in ("reference", "pieces", "code size", "rounds", "converged", "residual mean / max (m)",
                "absent pieces / carried"):
        table.add_column(col)
    for r in records:
        table.add_row(r.reference, str(r.pieces), str(r.code_dim), str(r.rounds), "yes" if r.converged else "no",
                      f"{r.residual_mean:.2e} / {r.residual_max:.2e}", f"{r.absent} / {len(r.carried)}")
    console.print(table)
    console.print(f"wrote {work / SYNC_FILE}")


def _sample_table(title: str, records: list) -> None:
    """Per reference: attempts, first-try passes, passes after correction (and trimming), rejections by check."""
    # deferred: it loads torch (seconds), which --help and the light commands do without
    from artiaug.stages.sample import reference_counts

    table = Table(title=title)
    for col in ("reference", "attempts", "first try", "corrected", "trimmed", "accepted", "rejected by",
                "correct s (median)", "APD x10^2 (mean)"):
        table.add_column(col)
    for c in reference_counts(records):
        mine = [r for r in records if r.reference == c.reference]
        table.add_row(c.reference, str(c.attempted), str(c.first_try), str(c.corrected), str(c.trimmed),
                      str(c.passed), ", ".join(f"{k} {v}" for k, v in c.reasons.items()) or "-",
                      f"{np.median([r.seconds_correct for r in mine]):.2f}",
                      f"{100 * np.nanmean([r.apd for r in mine]):.3f}")
    console.print(table)


@app.command()
@_command
def sample(
    work: WorkOption = None,
    category: CategoryOption = None,
    out: Annotated[Path | None, typer.Option(help="Output folder (default: out/<Category>).")] = None,
    per_shape: Annotated[int | None, typer.Option(help="Samples per reference (default: settings).")] = None,
    seed: Annotated[int | None, typer.Option(help="Random seed (default: settings).")] = None,
    mode: Annotated[Mode, typer.Option(help="synchronized, independent (per-piece codes) or scaling (baseline).")]
    = "synchronized",
    settings: SettingsOption = None,
    correct: Annotated[bool | None, typer.Option(help="Correct samples whose parts pass through each other "
                                                      "(default: settings, on).")] = None,
    formats: FormatOption = None,
) -> None:
    """Draw codes, deform every reference, export and validate each sample, correct those whose parts pass
    through each other, and draw again for rejected ones up to the attempt cap (failures go to rejected/)."""
    # deferred: it loads torch (seconds), which --help and the light commands do without
    from dataclasses import replace

    from artiaug.stages.sample import read_report, write_report
    from artiaug.stages.sample import sample as run
    from artiaug.stages.sync import read_sync

    work = _work(work, category)
    ingested = ingest_stage.read_ingest(work)
    resolved = _with_correction(load_settings(ingested.category, settings, per_shape=per_shape, seed=seed,
                                              mjcf=_mjcf(formats)), correct)
    members = _members(work) if mode == "scaling" else read_sync(work).members
    folders = ingested.folders
    out = out or Path("out") / ingested.category
    with _progress("sample", len(members) * resolved.per_shape) as step:
        records = run(work, {m: folders[m] for m in members}, out, resolved, mode, progress=step)
    report = read_report(out)
    write_report(out, replace(report, settings=resolved.as_dict()))
    _sample_table(f"{sum(r.passed for r in records)} samples accepted of {len(records)} attempts", records)
    _skipped(report.skipped)
    console.print(f"wrote {out / REPORT_FILE}")


def _skipped(skipped: dict[str, str]) -> None:
    """One line per reference that could not be sampled, with why."""
    for ref_id, reason in skipped.items():
        console.print(f"[yellow]skipped reference {ref_id}[/]: {reason}")


def _with_correction(settings: Any, correct: bool | None) -> Any:
    """``settings`` with correction switched on or off where the command line says so."""
    from dataclasses import replace

    return settings if correct is None else replace(settings, correct=replace(settings.correct, enabled=correct))


@app.command()
@_command
def correct(
    out: Annotated[Path, typer.Argument(help="Output folder of an earlier 'artiaug sample' run.")],
    work: WorkOption = None,
    category: CategoryOption = None,
    mode: Annotated[Mode, typer.Option(help="The mode the samples were drawn in.")] = "synchronized",
    settings: SettingsOption = None,
) -> None:
    """Correct the rejected samples of a sample run (one made with --no-correct, say): each is drawn again from
    its seed and moved, in its own code space, until its parts stop passing through each other."""
    # deferred: it loads torch (seconds), which --help and the light commands do without
    from artiaug.stages.correct import correct_samples
    from artiaug.stages.sample import read_report

    work = _work(work, category)
    ingested = ingest_stage.read_ingest(work)
    report = read_report(out)
    run = read_json(out / SETTINGS_FILE)["settings"] if (out / SETTINGS_FILE).is_file() else (
        report.settings or {})  # augment's resolved settings, or sample's
    resolved = _with_correction(load_settings(ingested.category, settings, seed=run.get("seed"),
                                              per_shape=run.get("per_shape")), True)
    folders = ingested.folders
    todo = sum(not r.passed for r in report.samples)
    with _progress("correct", todo) as step:
        records = correct_samples(work, folders, out, resolved, mode, progress=step)
    _sample_table(f"{sum(r.passed for r in records)} samples accepted of {len(records)} attempts", records)
    console.print(f"wrote {out / REPORT_FILE}")


@app.command()
@_command
def augment(
    data: Annotated[Path | None, typer.Argument(help="PartNet-Mobility dataset/ folder (default: demo objects).")]
    = None,
    category: Annotated[str, typer.Option(help="Category (meta.json model_cat).")] = "Scissors",
    out: Annotated[Path | None, typer.Option(help="Output folder (default: out/<Category>).")] = None,
    work: WorkOption = None,
    shots: Annotated[int | None, typer.Option(help="Training objects (default: settings, 5).")] = None,
    per_shape: Annotated[int | None, typer.Option(help="Samples per training object (default: 40).")] = None,
    seed: Annotated[int | None, typer.Option(help="Random seed (default: 0).")] = None,
    settings: SettingsOption = None,
    device: DeviceOption = "auto",
    force: Annotated[bool, typer.Option(help="Replace an output folder made with other settings.")] = False,
    correct: Annotated[bool | None, typer.Option(help="Correct samples whose parts pass through each other "
                                                      "(default: settings, on).")] = None,
    formats: FormatOption = None,
    animations: AnimationsOption = True,
    jobs: JobsOption = 1,
    ray: RayOption = False,
    ray_address: RayAddressOption = None,
) -> None:
    """All stages: ingest, decompose, train, sync, sample (validated and corrected), contact sheets, sweep
    animations, the dataset card (README.md) and the report."""
    # deferred: it loads torch (seconds), which --help and the light commands do without
    from artiaug.stages.augment import augment as run
    from artiaug.stages.sample import read_report

    _counts(1, jobs=jobs)
    resolved = _with_correction(load_settings(category, settings, shots=shots, per_shape=per_shape, seed=seed,
                                              mjcf=_mjcf(formats), animations=None if animations else 0), correct)
    out = out or Path("out") / category
    with _stages() as start:
        bar: list[Callable[[str], None]] = []

        def epochs(epoch: int, loss: float) -> None:
            if not bar:
                bar.append(start("train", resolved.train.epochs))
            bar[0](f"chamfer {loss:.3g}")

        with _engine(jobs, ray, ray_address) as workers:
            summary = run(data, category, out, resolved, work=work, device=device, force=force, stages=start,
                          epochs=epochs, engine=workers)
    table = Table(title=f"{category}: stages")
    for col in ("stage", "seconds"):
        table.add_column(col)
    for stage, seconds in summary.stage_seconds.items():
        table.add_row(stage, f"{seconds:.1f}")
    console.print(table)
    records = read_report(out).samples
    _sample_table(f"{category}: {summary.passed} samples accepted of {summary.attempted} attempts "
                  f"({summary.first_try} first try, {summary.corrected} corrected, {summary.trimmed} trimmed)",
                  records)
    _skipped(summary.skipped)
    console.print(f"shots {', '.join(summary.shots)}; samples in {out}, contact sheets in {out / SHEET_DIR}, "
                  f"animations in {out / ANIMATION_DIR}; wrote {out / CARD_FILE} and {out / REPORT_FILE}")


@contextmanager
def _engine(jobs: int, ray: bool, address: str | None) -> Iterator[Any]:
    """The engine of ``--jobs``/``--ray``/``--ray-address`` (:func:`artiaug.stages.engine.engine`), closed on the
    way out: stopped at once on an interrupt or an error, so no queued attempt runs on."""
    workers = engine(jobs, ray, address)
    try:
        yield workers
    except BaseException:
        workers.close(abort=True)
        raise
    workers.close()


@app.command()
@_command
def dataset(
    categories: Annotated[str, typer.Option(help="Comma-separated categories (meta.json model_cat); each one's "
                                                 "pipelines/<Category>.toml applies.")],
    data: Annotated[Path | None, typer.Argument(help="PartNet-Mobility dataset/ folder (default: demo objects).")]
    = None,
    out: Annotated[Path, typer.Option(help="Output folder: one folder per category, index.jsonl, report.json.")]
    = Path("out/dataset"),
    work: Annotated[Path | None, typer.Option("--work", help="Work folders' parent (default: work).")] = None,
    shots: Annotated[int | None, typer.Option(help="Training objects per category (default: settings, 5).")]
    = None,
    per_shape: Annotated[int | None, typer.Option(help="Samples per training object (default: settings, 40).")]
    = None,
    seed: Annotated[int | None, typer.Option(help="Random seed (default: 0).")] = None,
    settings: Annotated[Path | None, typer.Option(
        "--settings", help="Folder of <Category>.toml settings files; a category without one there reads "
                           "pipelines/<Category>.toml, else the defaults.")] = None,
    device: DeviceOption = "auto",
    force: Annotated[bool, typer.Option(help="Replace category folders made with other settings.")] = False,
    formats: FormatOption = None,
    animations: AnimationsOption = True,
    jobs: JobsOption = 1,
    ray: RayOption = False,
    ray_address: RayAddressOption = None,
) -> None:
    """Many categories at once, as augment makes each, the per-sample work spread over --jobs worker processes
    or Ray; one index of every accepted asset (index.jsonl). Rerun the same command to resume."""
    # deferred: it loads torch (seconds), which --help and the light commands do without
    from artiaug.stages.dataset import dataset as run

    _counts(1, jobs=jobs)
    names = [c.strip() for c in categories.split(",") if c.strip()]
    if settings is not None and not settings.is_dir():
        raise ArtiaugError("not a folder", path=settings, element="--settings",
                           fix="give the folder that holds <Category>.toml files")
    files = {c: settings / f"{c}.toml" if settings is not None and (settings / f"{c}.toml").is_file() else None
             for c in names}
    resolved = {c: load_settings(c, files[c], shots=shots, per_shape=per_shape, seed=seed, mjcf=_mjcf(formats),
                                 animations=None if animations else 0) for c in names}
    with _engine(jobs, ray, ray_address) as workers, Progress(
            TextColumn("{task.description:<16}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[state]}"),
            TimeElapsedColumn(), TextColumn("eta {task.fields[eta]}"), console=console) as bar:
        tasks = {c: bar.add_task(c, total=resolved[c].shots * resolved[c].per_shape, state="preparing", eta="-")
                 for c in names}
        began: dict[str, float] = {}

        def show(report: Any) -> None:
            now = time.perf_counter()
            rate = report.accepted / max(now - began.setdefault(report.category, now), 1e-9) * 60
            left = report.wanted - report.accepted
            eta = "-" if report.finished or not report.accepted else f"{left / rate:.1f} min"
            state = (f"[red]{escape(report.error.splitlines()[0][:60])}" if report.error else
                     f"tried {report.attempted}, rejected {report.rejected}, {rate:.1f}/min"
                     + (" done" if report.finished else ""))
            bar.update(tasks[report.category], completed=report.accepted, total=report.wanted, state=state, eta=eta)

        summary = run(data, names, out, resolved, workers, work=work, device=device, force=force, progress=show)
    table = Table(title=f"dataset: {summary.assets} assets in {summary.seconds / 60:.1f} min "
                        f"({summary.width} at once)")
    for col in ("category", "attempts", "accepted", "rejected by", "prepare s", "sample s", "note"):
        table.add_column(col)
    for report in summary.categories:
        seconds = report.stage_seconds
        prepare = sum(v for k, v in seconds.items() if k not in ("sample", "contact sheets", "animations"))
        table.add_row(report.category, str(report.attempted), str(report.accepted),
                      ", ".join(f"{k} {v}" for k, v in report.reasons.items()) or "-",
                      f"{prepare:.0f}" if seconds else "-", f"{seconds.get('sample', 0.0):.0f}" if seconds else "-",
                      escape(report.error.splitlines()[0]) if report.error else
                      (f"skipped {', '.join(report.skipped)}" if report.skipped else ""))
    console.print(table)
    console.print(f"wrote {out / INDEX_FILE} and {out / REPORT_FILE}")


@app.command()
@_command
def evaluate(
    data: Annotated[Path, typer.Argument(help="PartNet-Mobility dataset/ folder.")],
    category: Annotated[str, typer.Option(help="Category (meta.json model_cat).")],
    out: Annotated[Path | None, typer.Option(help="Output folder (default: out/evaluate/<Category>).")] = None,
    work: WorkOption = None,
    shots: Annotated[int | None, typer.Option(help="Training objects; the rest are the test set.")] = None,
    per_shape: Annotated[int | None, typer.Option(help="Samples per training object.")] = None,
    seeds: Annotated[str, typer.Option(help="Comma-separated seeds to average over.")] = "0,1,2",
    methods: Annotated[str, typer.Option(help="Comma-separated: shots, scaling, independent, uncorrected "
                                               "(ours without the physics step), ours.")]
    = "shots,scaling,independent,uncorrected,ours",
    settings: SettingsOption = None,
    device: DeviceOption = "auto",
    score_only: Annotated[bool, typer.Option("--score-only", help="Score the samples an earlier evaluate left in "
                                             "--out again, as they are (after a change to the metrics).")] = False,
) -> None:
    """MMD, COV, 1-NNA and JSD of our samples and the baselines against the held-out objects."""
    # deferred: it loads torch (seconds), which --help and the light commands do without
    from artiaug.stages.evaluate import evaluate as run

    resolved = load_settings(category, settings, shots=shots, per_shape=per_shape)
    try:
        seed_list = [int(s) for s in seeds.split(",") if s.strip()]
    except ValueError:
        raise ArtiaugError(f"seeds '{seeds}' are not integers", element="--seeds", fix="write e.g. 0,1,2") from None
    for s in seed_list:
        check_seed(s, "seeds")
    out = out or Path("out") / "evaluate" / category
    with _stages() as start:
        result = run(data, category, out, resolved, work=work, seeds=seed_list,
                     methods=tuple(m.strip() for m in methods.split(",") if m.strip()), device=device, stages=start,
                     score_only=score_only)
    console.print(result.table(), highlight=False)
    console.print(f"{result.seconds:.0f} s; wrote {out / 'evaluation.json'} and {out / (category + '.md')}")


@app.command()
@_command
def tune(
    data: Annotated[Path, typer.Argument(help="PartNet-Mobility dataset/ folder.")],
    category: Annotated[str, typer.Option(help="Category (meta.json model_cat).")],
    grid: Annotated[list[str], typer.Option(help="SETTING=VALUE,VALUE...: an \\[augment] field or table.field "
                                                 "(sync.spread=1,3,5); repeat for more settings.")],
    out: Annotated[Path | None, typer.Option(help="Output folder (default: out/tune/<Category>).")] = None,
    work: WorkOption = None,
    shots: Annotated[int | None, typer.Option(help="Training objects (the evaluation's split).")] = None,
    draws: Annotated[int, typer.Option(help="Codes drawn per shot in each fold.")] = 40,
    seed: Annotated[int | None, typer.Option(help="Random seed (default: settings).")] = None,
    settings: SettingsOption = None,
    device: DeviceOption = "auto",
) -> None:
    """Choose settings by leave-one-shot-out among the training shots, never looking at the test objects."""
    # deferred: it loads torch (seconds), which --help and the light commands do without
    from artiaug.stages.tune import parse_grid
    from artiaug.stages.tune import tune as run

    _counts(3, shots=shots)
    _counts(1, draws=draws)
    resolved = load_settings(category, settings, shots=shots, seed=seed)
    out = out or Path("out") / "tune" / category
    with _stages() as start:
        result = run(data, category, out, resolved, parse_grid(grid), work=work, draws=draws, device=device,
                     stages=start)
    console.print(result.table(), highlight=False)
    console.print(result.toml(), highlight=False, markup=False)
    console.print(f"{result.seconds:.0f} s; wrote {out / TUNE_FILE}")
