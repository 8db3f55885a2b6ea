"""Target-driven benchmark of the deformation model (``make bench``).

For Laptop, Bucket (5 shots) and Scissors (4 shots) from the shared sample, and
every ordered pair (source, target) of the shots: the source object deformed
onto the target, coefficients solved per piece, and the squared Chamfer
distance to the target (4096 points per link, both clouds divided by the
target's bounding-box diagonal). Variants:

(a) no deformation; (b) one cage per link (the link's hull, no hierarchy),
fine-tuned bases; (c) bases from a network trained from scratch on the
category only (encoder and decoder, same epochs and pairs); (d) pre-trained
bases, not fine-tuned; (e) pre-trained and fine-tuned as ``artiaug train``
does it (the decoder only). Coefficients are fitted without inverting a piece triangle (see
:func:`~artiaug.deform.fit.fit_coefficients`); the inverted or collapsed piece
triangles of each variant are counted all the same, with the fine-tuning time. Pieces come from the user's piece cache.
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from harness import machine, parser, peak_rss_mb

from artiaug.decompose.correspond import own_piece
from artiaug.deform.fit import count_inverted, fit_coefficients, prepare_piece
from artiaug.deform.mvc import mean_value_coordinates
from artiaug.deform.network import BasisNetwork, NetworkConfig, load_checkpoint
from artiaug.deform.train import TrainConfig, predict_bases, prepare_pairs, train
from artiaug.io.pieces import read_correspondence, read_object_pieces
from artiaug.metrics import chamfer
from artiaug.simready import convex_hull
from artiaug.stages.decompose import decompose
from artiaug.stages.ingest import ingest
from artiaug.stages.train import FINE_TUNE, PRETRAINED, category_pairs, fine_tune, subsample

SHOTS = {"Laptop": 5, "Bucket": 5, "Scissors": 4}
VARIANTS = ("a_none", "b_link_cage", "c_scratch", "d_pretrained", "e_finetuned")


class Source:
    """A source object prepared for one network: pieces caged, object samples weighted per piece."""

    def __init__(self, work: Path, object_id: str, seed: int) -> None:
        self.item = read_object_pieces(work, object_id)
        rng = np.random.default_rng(seed)
        self.pieces = [prepare_piece(h, 4096, rng) for h in self.item.pieces]
        self.owner = np.full(len(self.item.samples), -1, dtype=np.int64)  # -1: a link without pieces
        for li in range(len(self.item.links)):
            ids = np.flatnonzero(self.item.piece_link == li)
            mine = np.flatnonzero(self.item.sample_link == li)
            if len(ids) and len(mine):
                self.owner[mine] = ids[own_piece(self.item.samples[mine], [self.item.pieces[i] for i in ids])]
        self.weights = {}
        for m, piece in enumerate(self.pieces):
            pts = self.item.samples[self.owner == m]
            self.weights[m] = mean_value_coordinates(piece.frame.to_unit(pts), piece.cage, piece.faces)

    def deformed_object(self, offsets: list[np.ndarray]) -> np.ndarray:
        """(S, 3) object samples, each moved by its piece's cage offsets (normalised, per piece)."""
        out = self.item.samples.copy()
        for m, piece in enumerate(self.pieces):
            sel = self.owner == m
            out[sel] = piece.frame.to_metres(piece.frame.to_unit(out[sel]) + self.weights[m] @ offsets[m])
        return out


def _target(work: Path, ref: str, other: str, pieces: int) -> tuple[list[np.ndarray | None], np.ndarray]:
    """The counterpart of each of the reference's ``pieces`` pieces (None where it has none), and their union."""
    corr = read_correspondence(work, ref, other)
    samples = read_object_pieces(work, other).samples
    parts: list[np.ndarray | None] = [None] * pieces
    for j, m in enumerate(corr.pieces):
        parts[int(m)] = corr.counterpart(samples, j)
    return parts, np.concatenate([p for p in parts if p is not None])


def _score(source_cloud: np.ndarray, target_cloud: np.ndarray) -> float:
    diagonal = float(np.linalg.norm(np.ptp(target_cloud, axis=0))) or 1.0
    return chamfer(source_cloud / diagonal, target_cloud / diagonal)


def _piece_variant(source: Source, parts: list[np.ndarray | None],
                   network: BasisNetwork | None) -> tuple[np.ndarray, int]:
    if network is None:
        return source.item.samples, 0
    bases = predict_bases(network, source.pieces, torch.device("cpu"))
    offsets, inverted = [], 0
    for piece, b, target in zip(source.pieces, bases, parts, strict=True):
        if target is None:
            offsets.append(np.zeros_like(piece.cage))
            continue
        offset = np.einsum("k,kvd->vd", fit_coefficients(piece, b, piece.frame.to_unit(target)), b)
        offsets.append(offset)
        hull = piece.hull
        inverted += count_inverted(hull.vertices, hull.vertices + piece.hull_weights @ offset, hull.faces)
    return source.deformed_object(offsets), inverted


def _link_variant(source: Source, parts: list[np.ndarray | None], network: BasisNetwork) -> tuple[np.ndarray, int]:
    item, out, inverted = source.item, source.item.samples.copy(), 0
    rng = np.random.default_rng(0)
    for li in range(len(item.links)):
        ids = [i for i in np.flatnonzero(item.piece_link == li) if parts[i] is not None]
        sel = item.sample_link == li
        if not ids or not sel.any():
            continue
        hull = convex_hull(np.concatenate([item.pieces[i].vertices for i in ids]), 0.0)
        piece = prepare_piece(hull, 4096, rng)
        [b] = predict_bases(network, [piece], torch.device("cpu"))
        target = np.concatenate([parts[i] for i in ids])
        offset = np.einsum("k,kvd->vd", fit_coefficients(piece, b, piece.frame.to_unit(target)), b)
        w = mean_value_coordinates(piece.frame.to_unit(out[sel]), piece.cage, piece.faces)
        out[sel] = piece.frame.to_metres(piece.frame.to_unit(out[sel]) + w @ offset)
        inverted += count_inverted(piece.hull.vertices, piece.hull.vertices + piece.hull_weights @ offset,
                                   piece.hull.faces)
    return out, inverted


def _category(data: Path, category: str, root: Path, config: TrainConfig) -> dict:
    work = root / category
    summary = ingest(data, category, work)
    group = max(summary.groups, key=lambda g: len(g.members))
    shots = sorted(group.members)[: SHOTS[category]]
    decompose(work)
    t0 = time.perf_counter()
    record = fine_tune(work, members=shots, config=config, device="cpu", out=root / f"{category}-bases.pt")
    finetune_s = time.perf_counter() - t0
    finetuned, _ = load_checkpoint(root / f"{category}-bases.pt")
    pretrained, _ = load_checkpoint(PRETRAINED)
    torch.manual_seed(config.seed)
    scratch = BasisNetwork(NetworkConfig())
    t0 = time.perf_counter()
    scratch_pairs = subsample(category_pairs(work, shots), 200, config.seed)  # what fine_tune takes
    train(scratch, prepare_pairs([(p.hull, p.target) for p in scratch_pairs], scratch.config.points, config.seed),
          replace(config, freeze_encoder=False), torch.device("cpu"))  # a random encoder must learn
    scratch_s = time.perf_counter() - t0
    networks = {"c_scratch": scratch, "d_pretrained": pretrained, "e_finetuned": finetuned}
    scores: dict[str, list[float]] = {v: [] for v in VARIANTS}
    inverted = dict.fromkeys(VARIANTS, 0)
    for ref in shots:
        source = Source(work, ref, config.seed)
        for other in shots:
            if other == ref:
                continue
            parts, cloud = _target(work, ref, other, len(source.pieces))
            scores["a_none"].append(_score(source.item.samples, cloud))
            moved, bad = _link_variant(source, parts, finetuned)
            scores["b_link_cage"].append(_score(moved, cloud))
            inverted["b_link_cage"] += bad
            for name, network in networks.items():
                moved, bad = _piece_variant(source, parts, network)
                scores[name].append(_score(moved, cloud))
                inverted[name] += bad
    return {"shots": shots, "ordered_pairs": len(scores["a_none"]),
            "mean_chamfer": {v: float(np.mean(s)) for v, s in scores.items()},
            "inverted_triangles": inverted, "finetune_s": round(finetune_s, 1), "scratch_train_s": round(scratch_s, 1),
            "finetune_pairs": record["pairs"], "finetune_epochs": config.epochs,
            "e_beats": {"a": bool(np.mean(scores["e_finetuned"]) < np.mean(scores["a_none"])),
                        "b": bool(np.mean(scores["e_finetuned"]) < np.mean(scores["b_link_cage"])),
                        "c": bool(np.mean(scores["e_finetuned"]) < np.mean(scores["c_scratch"]))}}


def main() -> None:
    cli = parser(__doc__)
    cli.add_argument("--seed", type=int, default=FINE_TUNE.seed,
                     help="seed of the pairs drawn, the batches, the initial weights and the benchmark's samples")
    args = cli.parse_args()
    torch.set_num_threads(max(1, torch.get_num_threads()))
    config = replace(FINE_TUNE, seed=args.seed)
    _, pretrained_record = load_checkpoint(PRETRAINED)
    result = {"benchmark": "deformation: source deformed onto target, coefficients solved per piece", "seed": args.seed,
              "machine": machine(torch_threads=torch.get_num_threads()),
              "pretrained": {k: pretrained_record.get(k) for k in ("corpus", "seconds", "final_chamfer", "command")},
              "categories": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for category in SHOTS:
            result["categories"][category] = _category(args.data, category, Path(tmp), config)
    result["peak_rss_mb"] = peak_rss_mb()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
