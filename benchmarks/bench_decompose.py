"""Benchmark of the decompose stage on the shared PartNet-Mobility sample (``make bench``).

Writes one JSON file with:

- timing: cold (empty cache) and cached ``decompose`` of the 4 Scissors, all links;
- fidelity: per link of all 61 objects, the two-sided surface distance between
  the union of pieces and the link mesh (mean, 95th percentile, fraction of the
  link's bounding-box diagonal) and the number of pieces, with medians;
- validity: every object converted with piece and with hull collision, loaded
  in MuJoCo and PyBullet and swept, contacts measured per mesh pair and per
  body pair; pass rates and failures; which links ``convert`` decomposed again
  finer because the default pieces collided, and the conversion time;
- Scissors: worst new penetration over the sweep and where, with the default
  pieces (refined where they collide), fine pieces everywhere and CoACD's pieces
  without refitting (neither refined), and hulls;
- correspondence: Laptop, Bucket and Scissors, every ordered pair, counterpart
  sizes and the part-name agreement rate;
- Laptop against the CoACD threshold: pieces, Laptop-link fidelity and
  part-name agreement, for whole links decomposed into one piece and for the
  pieces of links cut into several.

The timing runs in an empty temporary cache; everything else uses the user's
piece cache (``$ARTIAUG_CACHE`` or ``~/.cache/artiaug``), so that only the first
run pays for decomposing all 61 objects (32 minutes on 2 cores).
"""

from __future__ import annotations

import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from harness import machine, parser, peak_rss_mb

from artiaug.decompose.convex import DecomposeConfig, fidelity, link_mesh
from artiaug.io.dataset import find_objects, load_object
from artiaug.io.pieces import read_correspondence, read_object_pieces
from artiaug.stages.convert import FINE_PIECES, convert
from artiaug.stages.decompose import decompose, link_pieces
from artiaug.stages.ingest import ingest
from artiaug.validate import ValidateConfig, validate_asset

FINE = DecomposeConfig(threshold=0.02, max_convex_hull=48, preprocess_resolution=50, mcts_iterations=150,
                       mcts_max_depth=3)
UNREFITTED = DecomposeConfig(refit=False)


def _where(report) -> dict:
    w = report.worst
    if w is None:
        return {"worst_new_penetration": 0.0, "at": ""}
    return {"worst_new_penetration": round(w.fraction, 5),
            "at": f"{w.body_a}|{w.body_b} {w.joint}={w.value:.3f} ({w.context})"}


def _timing(data: Path, work: Path) -> dict:
    ingest(data, "Scissors", work)
    previous = os.environ.get("ARTIAUG_CACHE")
    os.environ["ARTIAUG_CACHE"] = str(work / "cache")
    try:
        t0 = time.perf_counter()
        cold = decompose(work)
        t1 = time.perf_counter()
        decompose(work)
        t2 = time.perf_counter()
    finally:
        if previous is None:
            del os.environ["ARTIAUG_CACHE"]
        else:
            os.environ["ARTIAUG_CACHE"] = previous
    return {"objects": len({lp.object_id for lp in cold.links}), "links": len(cold.links),
            "cold_s": round(t1 - t0, 2), "cold_pieces_s": round(cold.seconds_pieces, 2),
            "cached_s": round(t2 - t1, 2), "cpus": os.cpu_count()}


def _fidelity(folders: list[Path]) -> tuple[list[dict], dict]:
    assets = [load_object(f) for f in folders]
    t0 = time.perf_counter()
    found = link_pieces(assets, DecomposeConfig())
    seconds = time.perf_counter() - t0
    by_id = {a.object_id: a for a in assets}
    rows = []
    for lp in found:
        fit = fidelity(link_mesh(by_id[lp.object_id], lp.link), lp.pieces)
        rows.append({"id": lp.object_id, "category": by_id[lp.object_id].category, "link": lp.link,
                     "faces": lp.faces, "pieces": fit.pieces, "mean": round(fit.mean, 5), "p95": round(fit.p95, 5),
                     "missed_p95": round(fit.to_pieces_p95, 5), "added_p95": round(fit.to_link_p95, 5),
                     "coacd_s": round(lp.seconds, 2)})
    medians = {k: round(statistics.median(r[k] for r in rows), 5) for k in ("mean", "p95", "pieces")}
    medians["links"] = len(rows)
    medians["decompose_all_s"] = round(seconds, 1)
    return rows, medians


def _validity(folders: list[Path], out: Path) -> tuple[list[dict], dict]:
    rows = []
    modes = [f"{c}/{m}" for c in ("pieces", "hull") for m in ("geoms", "bodies")]
    for folder in folders:
        row = {"id": folder.name}
        for collision in ("pieces", "hull"):
            t0 = time.perf_counter()
            exported = convert(folder, out / collision / folder.name, collision=collision)
            row[f"{collision}_convert_s"] = round(time.perf_counter() - t0, 1)
            if collision == "pieces":
                row["refined"] = json.loads((exported / "meta.json").read_text())["artiaug"].get("refined", {})
            for contacts in ("geoms", "bodies"):
                report = validate_asset(exported, ValidateConfig(contacts=contacts))
                row[f"{collision}/{contacts}"] = {
                    "passed": report.passed, "failed_checks": [c.name for c in report.checks if not c.passed],
                    **_where(report)}
        rows.append(row)
    summary: dict = {"refined_objects": sorted(r["id"] for r in rows if r["refined"])}
    for mode in modes:
        summary[mode] = {
            "passed": sum(r[mode]["passed"] for r in rows),
            "load_mujoco": sum("load_mujoco" not in r[mode]["failed_checks"] for r in rows),
            "load_pybullet": sum("load_pybullet" not in r[mode]["failed_checks"] for r in rows),
            "dynamics": sum("dynamics" not in r[mode]["failed_checks"] for r in rows),
            "failing": [f"{r['id']}: {r[mode]['at']} {r[mode]['worst_new_penetration']:.2%}"
                        for r in rows if not r[mode]["passed"]]}
    return rows, summary


def _scissors(folders: list[Path], out: Path) -> list[dict]:
    rows = []
    for folder in folders:
        row = {"id": folder.name}
        for name, config, refine in (("pieces", DecomposeConfig(), FINE_PIECES), ("fine_pieces", FINE, None),
                                     ("unrefitted_coacd", UNREFITTED, None)):
            report = validate_asset(convert(folder, out / name / folder.name, decompose_config=config,
                                            refine=refine), ValidateConfig())
            row[name] = {"passed": report.passed, **_where(report)}
        report = validate_asset(convert(folder, out / "hull" / folder.name, collision="hull"), ValidateConfig())
        row["hull"] = {"passed": report.passed, **_where(report)}
        rows.append(row)
    return rows


def _correspondence(data: Path, work: Path) -> dict:
    out = {}
    for category in ("Laptop", "Bucket", "Scissors"):
        folder = work / category
        ingest(data, category, folder)
        summary = decompose(folder)
        smallest = min(len(i) for t in summary.transfers
                       for i in read_correspondence(folder, t.reference, t.other).indices)
        out[category] = {
            "objects": len({lp.object_id for lp in summary.links}), "ordered_pairs": len(summary.transfers),
            "pieces_compared": sum(t.labels_compared for t in summary.transfers),
            "label_agreement": round(summary.agreement() or 0.0, 4),
            "disagreements": {f"{mine} as {theirs}": n for (mine, theirs), n in summary.disagreements().most_common()},
            "smallest_counterpart_points": int(smallest),
            "pieces_with_empty_primary": sum(len(t.empty) for t in summary.transfers),
            "pieces_flagged": sum(len(t.flagged) for t in summary.transfers),
            "pieces_transferred": sum(t.pieces for t in summary.transfers),
            "transfer_s": round(summary.seconds_transfer, 2)}
    return out


LAPTOP_THRESHOLDS = (0.05, 0.07, 0.085, 0.1)


def _laptop_thresholds(data: Path, work: Path) -> list[dict]:
    """Laptop's decomposition and part-name agreement at each of ``LAPTOP_THRESHOLDS``.

    Every piece of every laptop is compared (all their visuals are named), so the
    agreement is split by the number of pieces in the reference piece's link.
    """
    rows = []
    for threshold in LAPTOP_THRESHOLDS:
        folder = work / f"laptop-{threshold}"
        ingest(data, "Laptop", folder)
        summary = decompose(folder, DecomposeConfig(threshold=threshold))
        items = {lp.object_id: read_object_pieces(folder, lp.object_id) for lp in summary.links}
        tally = {"single": [0, 0], "several": [0, 0]}  # [compared, agree]
        for t in summary.transfers:
            if t.labels_compared != t.pieces:
                raise RuntimeError(f"{t.reference} -> {t.other}: a Laptop piece was not compared")
            ref = items[t.reference]
            per_link = np.bincount(ref.piece_link, minlength=len(ref.links))
            pieces = read_correspondence(folder, t.reference, t.other).pieces
            missed = {j for j, _, _ in t.disagree}
            for j, piece in enumerate(pieces):
                kind = tally["single" if per_link[ref.piece_link[piece]] == 1 else "several"]
                kind[0] += 1
                kind[1] += j not in missed
        fits = [fidelity(lp.mesh, lp.pieces) for lp in summary.links]
        rows.append({
            "threshold": threshold, "links": len(summary.links), "pieces": sum(len(lp.pieces) for lp in summary.links),
            "single_piece_links": sum(len(lp.pieces) == 1 for lp in summary.links),
            "fidelity_mean_median": round(statistics.median(f.mean for f in fits), 5),
            "fidelity_p95_median": round(statistics.median(f.p95 for f in fits), 5),
            "pieces_compared": sum(t.labels_compared for t in summary.transfers),
            "label_agreement": round(summary.agreement() or 0.0, 4),
            **{f"{k}_compared": c for k, (c, _) in tally.items()},
            **{f"{k}_agreement": round(a / c, 4) if c else None for k, (c, a) in tally.items()}})
    return rows


def main() -> None:
    args = parser(__doc__).parse_args()
    folders, _ = find_objects(args.data, None)
    scissors = [f for f in folders if load_object(f).category == "Scissors"]
    with tempfile.TemporaryDirectory() as tmp:
        result: dict = {
            "benchmark": "decompose: CoACD pieces refitted to the surface, correspondence by transfer",
            "machine": machine(cpus=os.cpu_count()),
            "defaults": DecomposeConfig().__dict__,
            "scissors_timing": _timing(args.data, Path(tmp) / "timing"),
        }
        rows, medians = _fidelity(folders)
        result["fidelity_medians"] = medians
        validity_rows, validity = _validity(folders, Path(tmp) / "validity")
        result["validity"] = validity
        result["scissors_sweep"] = _scissors(scissors, Path(tmp) / "scissors")
        result["correspondence"] = _correspondence(args.data, Path(tmp) / "work")
        result["laptop_thresholds"] = _laptop_thresholds(args.data, Path(tmp) / "thresholds")
        result["peak_rss_mb"] = peak_rss_mb()
        result["fidelity_per_link"] = rows
        result["validity_per_object"] = validity_rows
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
