"""The train stage: pre-training the basis network and fine-tuning it on a category's shots.

``pretrain`` trains the basis network from scratch on the procedural transfer
corpus (and, given a dataset, on corresponding pieces of its categories);
``fine_tune`` fine-tunes the shipped (or given) weights on the pieces of one
category's work folder, with the physics term L_phy where ``[train] physics``
weighs it (:class:`TransferPhysics`), and ``train_shots`` does so for a
training split unless its checkpoint is current. Each writes the checkpoint and
a JSON record of the command, corpus, seed and losses beside it.
"""

from __future__ import annotations

import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TypeVar

import numpy as np

from artiaug.decompose.correspond import too_few
from artiaug.deform.corpus import make_corpus
from artiaug.deform.network import (
    BasisNetwork,
    NetworkConfig,
    load_checkpoint,
    save_checkpoint,
    select_device,
)
from artiaug.deform.train import TrainConfig, mean_fit, prepare_pairs, train
from artiaug.errors import ArtiaugError
from artiaug.io.paths import keep_apart
from artiaug.io.pieces import read_correspondence, read_object_pieces
from artiaug.io.workfolder import MODEL_FILE, TRAIN_FILE, current, digest, write_json
from artiaug.physics import ShotPhysics
from artiaug.settings import Settings, TrainSettings, load_settings
from artiaug.simready import Hull
from artiaug.stages import Stages, quiet, seeded_rng
from artiaug.stages.decompose import decompose, read_decompose
from artiaug.stages.ingest import IngestSummary, ingest, read_ingest
from artiaug.stages.sample import piece_thickness, reference_layout, trimmed_layout

PRETRAINED = Path(__file__).parent.parent / "deform" / "weights" / "pretrained.pt"


EpochProgress = Callable[[int, float], None]


Pairs = list[tuple[Hull, np.ndarray]]

T = TypeVar("T")


@dataclass(frozen=True)
class CategoryPair:
    """A piece of a reference object and its counterpart in another object.

    Attributes:
        hull: the reference's piece, metres; ``target`` (N, 3) the counterpart's points, metres,
            in the reference's handedness.
        reference, other: the two objects; ``piece`` the piece's index in the reference.
    """

    hull: Hull
    target: np.ndarray
    reference: str
    other: str
    piece: int


def category_pairs(work: Path, members: list[str] | None = None) -> list[CategoryPair]:
    """Every (reference piece, counterpart points) of a decomposed work folder, but the pieces the other
    object has nothing of (:meth:`~artiaug.io.pieces.PairCorrespondence.matched`).

    ``members`` restricts both ends of each pair to those objects (a training split).
    """
    work = Path(work)
    chosen = set(members) if members is not None else None
    items: dict[str, object] = {}
    pairs: list[CategoryPair] = []
    decomposed = read_decompose(work)
    least = int(decomposed.config["min_points"])
    for t in decomposed.transfers:
        ref, other = t.reference, t.other
        if chosen is not None and not (ref in chosen and other in chosen):
            continue
        for key in (ref, other):
            if key not in items:
                items[key] = read_object_pieces(work, key)
        corr = read_correspondence(work, ref, other)
        samples = items[other].samples
        matched = corr.matched(least)
        for m, piece_index in enumerate(corr.pieces):
            if not matched[m]:  # nothing of its kind there: no shape to learn
                continue
            target = corr.counterpart(samples, m)
            if too_few(target, ref, other, int(piece_index), "left out of training"):
                continue
            pairs.append(CategoryPair(items[ref].pieces[int(piece_index)], target, ref, other, int(piece_index)))
    return pairs


@dataclass
class TransferPhysics:
    """L_phy of a category's training pairs (:data:`~artiaug.deform.train.Physics`): the pairs of
    each transfer (a shot towards another shot) deform that shot's pieces by their coefficients, the
    shot's other pieces stay, and the term is the mean over the transfers of the composed shape's
    penetration (:meth:`~artiaug.physics.ShotPhysics.energy`).

    Attributes:
        shots: per shot, its physics.
        transfers: per (shot, other shot), the (pair index, piece index) of its pairs.
    """

    shots: dict[str, ShotPhysics]
    transfers: dict[tuple[str, str], list[tuple[int, int]]]

    @classmethod
    def of(cls, work: Path, pairs: list[CategoryPair], settings: Settings) -> TransferPhysics:
        """The physics of ``pairs`` of the work folder's objects, composed and swept as ``settings`` sample."""
        folders = read_ingest(work).folders
        transfers: dict[tuple[str, str], list[tuple[int, int]]] = {}
        for i, pair in enumerate(pairs):
            transfers.setdefault((pair.reference, pair.other), []).append((i, pair.piece))
        shots = {}
        for shot in sorted({r for r, _ in transfers}):
            lay = reference_layout(work, shot, folders[shot], settings.axis_span)
            thickness = piece_thickness(settings, lay.asset)
            lay, _ = trimmed_layout(lay, thickness, settings.validate, settings.trim_share)
            shots[shot] = ShotPhysics.build(lay, thickness, settings.validate, settings.blend, settings.hinge,
                                            settings.unturn, settings.wire)
        return cls(shots, transfers)

    def __call__(self, bases: np.ndarray, z: np.ndarray) -> tuple[float, np.ndarray]:
        value, grad = 0.0, np.zeros((len(z), *bases.shape[2:]))
        for (shot, _), members in self.transfers.items():
            physics = self.shots[shot]
            scales = physics.scales
            offsets = np.zeros((len(scales), *bases.shape[2:]))
            for i, m in members:
                offsets[m] = scales[m] * np.einsum("k,kvd->vd", z[i], bases[i])
            v, g = physics.energy(offsets)
            value += v / len(self.transfers)
            for i, m in members:
                grad[i] = g[m] * scales[m] / len(self.transfers)
        return value, grad


def _record(kind: str, config: TrainConfig, network: BasisNetwork, history, extra: dict) -> dict:
    return {"stage": kind, "command": " ".join(["artiaug", *sys.argv[1:]]) if sys.argv else "",
            "network": network.metadata(), "train": asdict(config), "epoch_chamfer": history.chamfer,
            "final_chamfer": history.chamfer[-1] if history.chamfer else None, "seconds": round(history.seconds, 1),
            **extra}


def dataset_pairs(data: Path, categories: list[str], per_category: int, seed: int) -> tuple[Pairs, dict]:
    """Up to ``per_category`` piece pairs from each category of ``data`` (ingested and decomposed apart)."""

    rng = seeded_rng(seed)
    pairs: Pairs = []
    counts = {}
    with tempfile.TemporaryDirectory(prefix="artiaug-pretrain-") as tmp:
        for category in categories:
            work = Path(tmp) / category
            ingest(data, category, work)
            decompose(work)
            found = category_pairs(work)
            pick = rng.permutation(len(found))[:per_category]
            pairs.extend((found[i].hull, found[i].target) for i in pick)
            counts[category] = len(pick)
    return pairs, counts


def pretrain(out: Path, *, pairs: int = 400, data: Path | None = None, categories: list[str] | None = None,
             per_category: int = 100, config: TrainConfig | None = None, device: str = "auto",
             progress: EpochProgress | None = None) -> dict:
    """Train a basis network from scratch on the transfer corpus; write ``out`` and ``out``.json."""
    out = Path(out)
    keep_apart(out, "--out", {"--data": data}, file=True)
    if out.is_dir() or out.suffix == ".json":  # the record is written beside it, as OUT.json
        raise ArtiaugError("is a folder" if out.is_dir() else "ends in .json, the name of the record beside it",
                           path=out, element="--out", fix="name a checkpoint file, such as bases.pt")
    config = config or TrainConfig()
    start = time.perf_counter()
    corpus = [(p.source, p.target) for p in make_corpus(pairs, config.seed)]
    counts: dict = {"procedural": len(corpus)}
    if data is not None and categories:
        extra, per = dataset_pairs(data, categories, per_category, config.seed)
        corpus.extend(extra)
        counts.update(per)
    network = BasisNetwork(NetworkConfig())
    prepared = prepare_pairs(corpus, network.config.points, config.seed)
    history = train(network, prepared, config, select_device(device), progress)
    record = _record("pretrain", config, network, history,
                     {"corpus": counts, "total_seconds": round(time.perf_counter() - start, 1)})
    out.parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint(out, network.cpu(), record)
    write_json(out.with_suffix(".json"), record)
    return record


def subsample(pairs: list[T], limit: int, seed: int) -> list[T]:
    """At most ``limit`` of ``pairs``, drawn from ``seed`` (all of them when there are fewer)."""
    if len(pairs) <= limit:
        return pairs
    return [pairs[i] for i in sorted(seeded_rng(seed).permutation(len(pairs))[:limit])]


FINE_TUNE = TrainConfig(epochs=TrainSettings.epochs, lr=TrainSettings.lr, freeze_encoder=TrainSettings.freeze_encoder,
                        physics=TrainSettings.physics)


def fine_tune(work: Path, *, weights: Path | None = None, members: list[str] | None = None,
              config: TrainConfig = FINE_TUNE, max_pairs: int = TrainSettings.max_pairs, device: str = "auto",
              out: Path | None = None, progress: EpochProgress | None = None, provenance: dict | None = None,
              settings: Settings | None = None) -> dict:
    """Fine-tune ``weights`` (default: the shipped pre-trained ones) on a work folder's pairs.

    At most ``max_pairs`` (piece, counterpart) pairs are used, drawn from
    ``config.seed``, which bounds the time on a laptop CPU. With ``config.physics``
    above 0, L_phy joins the loss, its transfers composed and swept as ``settings``
    (the category's) sample. Writes ``bases.pt`` and ``train.json`` in the work folder
    (or ``out``); ``provenance`` joins the record.
    """
    dev = select_device(device)
    network, source = load_checkpoint(weights or PRETRAINED, dev)
    chosen = subsample(category_pairs(work, members), max_pairs, config.seed)
    prepared = prepare_pairs([(p.hull, p.target) for p in chosen], network.config.points, config.seed)
    physics = None
    if config.physics > 0:
        physics = TransferPhysics.of(work, chosen, settings or load_settings(read_ingest(work).category))
    before = mean_fit(network, prepared, dev, config)
    history = train(network, prepared, config, dev, progress, physics)
    record = _record("train", config, network, history,
                     {"weights": str(weights or PRETRAINED), "pretrained_record": source.get("corpus"),
                      "pairs": len(prepared), "members": members, "fit_before": before,
                      "epoch_physics": history.physics,
                      "fit_after": mean_fit(network, prepared, dev, config), **(provenance or {})})
    out = Path(out) if out else Path(work) / MODEL_FILE
    save_checkpoint(out, network.cpu(), record)
    write_json(out.with_name(TRAIN_FILE), record)
    return record


TRAIN_VERSION = 2
"""Bumped when fine-tuning changes what it learns from (2: the pieces an object has nothing of left out)."""


def train_shots(work: Path, shots: list[str], settings: Settings, device: str = "auto",
                progress: EpochProgress | None = None) -> dict | None:
    """Fine-tune the shipped bases on the shots unless ``bases.pt`` already is that (the work folder's
    ``train.json`` is :func:`~artiaug.io.workfolder.current` for the shots, the decomposition, the
    ``[train]`` settings and the seed, and, with the physics term, how samples are composed); the record,
    or ``None``."""

    decomposed = read_decompose(work).fingerprint
    composed = ([settings.blend, settings.hinge, settings.axis_span, settings.unturn, settings.wire,
                 asdict(settings.validate)] if settings.train.physics else [])
    fingerprint = digest(shots, decomposed, asdict(settings.train), settings.seed, TRAIN_VERSION, *composed)
    if current(work / TRAIN_FILE, fingerprint, [work / MODEL_FILE]) is not None:
        return None
    config = replace(FINE_TUNE, epochs=settings.train.epochs, lr=settings.train.lr, seed=settings.seed,
                     freeze_encoder=settings.train.freeze_encoder, physics=settings.train.physics)
    return fine_tune(work, members=shots, config=config, max_pairs=settings.train.max_pairs, device=device,
                     progress=progress, provenance={"fingerprint": fingerprint, "decompose": decomposed,
                                                    "settings": asdict(settings.train)}, settings=settings)


def fit_shots(work: Path, ingested: IngestSummary, shots: list[str], settings: Settings, device: str = "auto",
              stages: Stages = quiet, epochs: EpochProgress | None = None) -> dict[str, float]:
    """Decompose the shots and fine-tune the bases on them (each skipped when already current);
    the seconds each took."""
    times = {}
    t = time.perf_counter()
    links = sum(len(r.links) for r in ingested.objects if r.object_id in shots)
    decompose(work, settings.decompose, progress=stages("decompose", links), members=shots)
    times["decompose"] = time.perf_counter() - t
    t = time.perf_counter()
    train_shots(work, shots, settings, device, epochs)
    times["train"] = time.perf_counter() - t
    return times
