"""Originals made simulation-ready (``convert``) and validated (``validate``)."""

from __future__ import annotations

import logging
import tempfile
from collections.abc import Iterable
from dataclasses import asdict, replace
from pathlib import Path
from typing import Literal, get_args

from artiaug.asset import Asset
from artiaug.decompose.convex import DecomposeConfig
from artiaug.errors import ArtiaugError, ExportError
from artiaug.ingest import parts
from artiaug.io.dataset import URDF_NAME, load_object
from artiaug.io.export import write_asset
from artiaug.io.paths import keep_apart
from artiaug.simready import Hull, SimReadyAsset, SimReadyConfig, make_sim_ready
from artiaug.stages import Progress
from artiaug.stages.decompose import link_pieces, pieces_in_link_frames
from artiaug.transforms import apply
from artiaug.validate import AssetReport, Check, ValidateConfig, validate_asset
from artiaug.validate.run import load_mujoco
from artiaug.validate.trim import trim_limits, trim_record

log = logging.getLogger(__name__)


Collision = Literal["pieces", "hull"]
"""Collision geometry: convex pieces per link, or one hull per visual."""


COLLISION_MODES: tuple[str, ...] = get_args(Collision)


FINE_PIECES = DecomposeConfig(threshold=0.02, max_convex_hull=64)
"""What ``convert`` decomposes again with, for the links that the default pieces make collide in a sweep."""


def convert(object_dir: Path, out: Path, *, config: SimReadyConfig | None = None, force: bool = False,
            collision: str = "pieces", decompose_config: DecomposeConfig | None = None,
            refine: DecomposeConfig | None = FINE_PIECES, validate_config: ValidateConfig | None = None,
            jobs: int | None = None, trim: bool = False, progress: Progress | None = None, mjcf: bool = False) -> Path:
    """Ingest one object folder and write it back, shape unchanged, as a sim-ready folder.

    ``collision`` is ``pieces`` (convex pieces of each link, from the cache or
    CoACD) or ``hull`` (one convex hull per visual mesh). With pieces and
    ``refine``, the asset is swept first (``validate_config``); the links of
    every body pair that penetrates beyond the tolerance are decomposed again
    with ``refine``, since coarse pieces bridge gaps that the meshes keep open.
    With ``trim``, joints whose sweep still penetrates have their limits trimmed
    to where contact begins (:func:`~artiaug.validate.trim.trim_limits`); ``meta.json``
    records what each gave up. ``progress`` is told what it is doing (``decomposed 7304/lid``). With
    ``mjcf``, the folder holds the asset as MJCF too (``model.xml``).
    """
    note = progress or (lambda what: None)
    if collision not in COLLISION_MODES:
        raise ArtiaugError(f"unknown collision mode '{collision}'", element="--collision",
                           fix=f"use one of {', '.join(COLLISION_MODES)}")
    keep_apart(out, "OUT_DIR", {"OBJECT_DIR": object_dir})
    note("reading")
    asset = load_object(object_dir)
    if not asset.category:
        log.warning("%s: meta.json names no category (model_cat): the default settings apply, and the written "
                    "meta.json names none either", Path(object_dir) / "meta.json")
    config = config or SimReadyConfig()
    provenance: dict = {"stage": "convert", "source": str(Path(object_dir).resolve()), "collision": collision}
    if collision == "hull":
        note("hulls")
        sim = make_sim_ready(asset, config)
    else:
        decompose_config = decompose_config or DecomposeConfig()
        note("decomposing")
        pieces = {lp.link: lp.pieces for lp in link_pieces([asset], decompose_config, jobs,
                                                          progress=lambda link: note(f"decomposed {link}"))}
        provenance["decompose"] = asdict(decompose_config)
        sim = make_sim_ready(asset, config, collisions=pieces_in_link_frames(asset, pieces))
        if refine is not None:
            sim, provenance["refined"] = _refine(asset, sim, pieces, config, refine, validate_config, jobs, note)
    if trim:
        note("trimming limits")
        asset = sim.asset  # without the visuals that could not be made loadable
        frames = asset.link_transforms()
        hulls = [(Hull(apply(frames[name], h.vertices), h.faces), name) for name, found in sim.collisions.items()
                 for h in found]
        limits = trim_limits(asset, [h for h, _ in hulls], [n for _, n in hulls], validate_config or ValidateConfig())
        trimmed = asset.with_limits(limits)
        provenance["trimmed"] = trim_record(asset, trimmed)
        sim = replace(sim, asset=trimmed)
    note("writing")
    return write_asset(sim, out, force=force, provenance=provenance,
                       check=lambda written: loads_in_mujoco(written, out), mjcf=mjcf)


def loads_in_mujoco(folder: Path, name: Path) -> None:
    """Raise :class:`ExportError` naming ``name`` unless MuJoCo compiles the URDF of ``folder`` (the
    asset as written, before it takes ``name``'s place): ``convert`` reports success only for what a
    simulator loads."""
    import mujoco  # deferred, as validation defers it: the simulator loads only where a check runs

    try:
        load_mujoco(folder / URDF_NAME)
    except (ValueError, mujoco.FatalError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ExportError(f"the written asset does not load in MuJoCo ({first})", path=name,
                          fix="nothing was written; report the object, whose geometry passed every input check"
                          ) from exc


def body_links(asset: Asset, body: str) -> list[str]:
    """The links that MuJoCo fuses into ``body``: the links of the part it tops (``world``: the root part)."""
    for part in parts(asset):
        if (part.top if part.joint is not None else "world") == body:
            return part.links
    return []


def _refine(asset: Asset, sim: SimReadyAsset, pieces: dict[str, list[Hull]], config: SimReadyConfig,
            fine: DecomposeConfig, validate_config: ValidateConfig | None,
            jobs: int | None, note: Progress) -> tuple[SimReadyAsset, dict]:
    """``sim`` (collision from ``pieces``) swept; if a body pair fails, the asset again with the
    links of every failing pair decomposed with ``fine``. Returns the asset and a record."""
    with tempfile.TemporaryDirectory(prefix="artiaug-refine-") as tmp:
        report = validate_asset(write_asset(sim, Path(tmp) / "asset"), validate_config, progress=note)
    links = sorted({name for p in report.failures for body in (p.body_a, p.body_b)
                    for name in body_links(asset, body) if pieces.get(name)})
    if not links:
        return sim, {}
    log.info("%s: %s penetrate with the default pieces; decomposing %s finer", asset.object_id,
             ", ".join(f"{p.body_a}|{p.body_b}" for p in report.failures), ", ".join(links))
    note("decomposing finer")
    finer = {lp.link: lp.pieces for lp in link_pieces([asset], fine, jobs, only=set(links),
                                                      progress=lambda link: note(f"decomposed {link} finer"))}
    refined = make_sim_ready(asset, config, collisions=pieces_in_link_frames(asset, {**pieces, **finer}))
    return refined, {"links": links, "decompose": asdict(fine),
                     "failures": [f"{p.body_a}|{p.body_b} {p.fraction:.2%}" for p in report.failures]}


def validate(folders: Iterable[Path], config: ValidateConfig | None = None,
             progress: Progress | None = None, reference: Path | None = None,
             detail: Progress | None = None) -> list[AssetReport]:
    """Validate each folder (against ``reference``, see :func:`validate_asset`); a folder that cannot be
    validated at all is a failed report. ``progress`` is told of each folder, ``detail`` of what is
    being checked in it (``7304: sweeping joint_1``)."""
    reports = []
    for folder in folders:
        name = Path(folder).name
        if progress:
            progress(name)
        note = (lambda what, name=name: detail(f"{name}: {what}")) if detail else None
        try:
            reports.append(validate_asset(Path(folder), config, reference=reference, progress=note))
        except ArtiaugError as exc:
            report = AssetReport(path=str(folder))
            report.checks.append(Check("load_mujoco", False, str(exc)))
            reports.append(report)
    return reports
