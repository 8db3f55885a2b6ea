"""The ingest stage: a category's objects found, loaded and grouped by kinematic structure; demo data."""

from __future__ import annotations

import logging
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

from artiaug.asset import Asset
from artiaug.demo import DEMO_CATEGORIES, make_demo_asset
from artiaug.demo.texture import write_texture
from artiaug.errors import ArtiaugError, DatasetError
from artiaug.ingest import Group, build_groups
from artiaug.io.dataset import Skip, find_objects, load_object
from artiaug.io.export import write_asset
from artiaug.io.paths import keep_apart
from artiaug.io.workfolder import INGEST_FILE, read_record, write_json
from artiaug.simready import SimReadyConfig, make_sim_ready
from artiaug.stages import Progress, seeded_rng

log = logging.getLogger(__name__)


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
    """What ``ingest`` took, skipped and grouped; written as ``ingest.json``, read back by :func:`read_ingest`."""

    category: str
    data: str
    objects: list[ObjectRecord] = field(default_factory=list)
    skipped: list[Skip] = field(default_factory=list)
    groups: list[Group] = field(default_factory=list)

    @classmethod
    def from_json(cls, payload: dict) -> IngestSummary:
        """The summary as :func:`~artiaug.io.workfolder.write_json` wrote it."""
        return cls(payload["category"], payload["data"], [ObjectRecord(**r) for r in payload["objects"]],
                   [Skip(Path(s["folder"]), s["reason"]) for s in payload.get("skipped", [])],
                   [Group(**g) for g in payload["groups"]])

    @property
    def folders(self) -> dict[str, Path]:
        """Object id -> its folder."""
        return {r.object_id: Path(r.folder) for r in self.objects}

    def only(self, members: set[str]) -> IngestSummary:
        """The summary with only ``members`` left in its objects and groups (a group left empty dropped,
        a group whose reference is left out referred to its first member left)."""
        groups = []
        for g in self.groups:
            kept = [m for m in g.members if m in members]
            if kept:
                groups.append(Group(g.signature, kept, g.reference if g.reference in kept else kept[0], g.part_keys,
                                    {m: g.matches[m] for m in kept}))
        return replace(self, objects=[r for r in self.objects if r.object_id in members], groups=groups)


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
    keep_apart(work, "--work", {"DATA": data}, may_hold=True)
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


def read_ingest(work: Path) -> IngestSummary:
    """The ``ingest.json`` of a work folder; its absence names the command that writes it."""
    path = Path(work) / INGEST_FILE
    if not path.is_file():
        raise ArtiaugError("no ingested objects here", path=path,
                           fix="run 'artiaug ingest DATA --category C --work W' first")
    return read_record(path, IngestSummary.from_json)


def demo_data(out: Path, category: str, count: int = 6, seed: int = 0, *, force: bool = False,
              progress: Progress | None = None) -> list[Path]:
    """Write ``count`` procedural objects of ``category`` as PartNet-Mobility folders under ``out``.

    Folders are named ``<category>_<k>``; every random choice comes from ``seed``.
    """
    names = {c.lower(): c for c in DEMO_CATEGORIES}
    if category.lower() not in names:
        raise DatasetError(f"no demo objects for category '{category}'", element="--category",
                           fix=f"use one of {', '.join(DEMO_CATEGORIES)}")
    category = names[category.lower()]
    rng = seeded_rng(seed)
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

def split(ingested: IngestSummary, shots: int) -> tuple[list[str], list[str]]:
    """Training shots (the first ``shots`` members, by id, of the largest kinematic group) and the rest."""
    groups = ingested.groups
    if not groups:
        raise ArtiaugError("no kinematic group to train on", element=INGEST_FILE, fix="ingest objects first")
    group = max(groups, key=lambda g: (len(g.members), -groups.index(g)))
    train = sorted(group.members)[:shots]
    if len(train) < 2:
        raise ArtiaugError(f"only {len(train)} object in the largest kinematic group of '{ingested.category}'",
                           element=f"group {group.signature}", fix="give at least two objects of one structure")
    return train, [r.object_id for r in ingested.objects if r.object_id not in train]
