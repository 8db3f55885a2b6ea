"""The work folder and the stages behind the CLI: ingest, convert, validate, demo data.

Each stage reads the previous stage's artefacts from the work folder
(``work/<Category>`` by default) and writes its own; the CLI only parses
options and prints what these functions return.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from artiaug.asset import Asset
from artiaug.errors import ArtiaugError, DatasetError
from artiaug.ingest import Group, build_groups
from artiaug.io.dataset import Skip, find_objects, load_object
from artiaug.io.export import write_asset
from artiaug.io.workfolder import write_json
from artiaug.simready import SimReadyConfig, make_sim_ready
from artiaug.validate import AssetReport, Check, ValidateConfig, validate_asset

log = logging.getLogger(__name__)

INGEST_FILE = "ingest.json"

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


def convert(object_dir: Path, out: Path, *, config: SimReadyConfig | None = None, force: bool = False) -> Path:
    """Ingest one object folder and write it back, shape unchanged, as a sim-ready folder."""
    asset = load_object(object_dir)
    sim = make_sim_ready(asset, config or SimReadyConfig())
    provenance = {"stage": "convert", "source": str(Path(object_dir).resolve()), "collision": "hull"}
    return write_asset(sim, out, force=force, provenance=provenance)


def validate(folders: Iterable[Path], config: ValidateConfig | None = None,
             progress: Progress | None = None) -> list[AssetReport]:
    """Validate each folder; a folder that cannot be validated at all is a failed report."""
    reports = []
    for folder in folders:
        if progress:
            progress(Path(folder).name)
        try:
            reports.append(validate_asset(Path(folder), config))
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
    import tempfile

    import numpy as np

    from artiaug.demo import DEMO_CATEGORIES, make_demo_asset
    from artiaug.demo.texture import write_texture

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
