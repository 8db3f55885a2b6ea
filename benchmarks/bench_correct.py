"""Benchmark: what correction delivers, per category, for our samples and for random per-part scaling.

For each category: ingest the shared objects, decompose and fine-tune on the
shots, synchronize, then sample ``--per-shape`` accepted samples per shot in
each mode with the same validator (rest and seat checks against the reference,
sweep, driven dynamics, PyBullet), the same joint-limit treatment and the same
attempt cap. Records attempts, first-try validity and validity after
correction (of attempts), rejections by check, correction time per sample
(median and 95th percentile, over all attempts and over the corrected ones),
the Chamfer distance each correction moved its sample, APD, the width of each
accepted sample's joint ranges over its reference's (``range_kept``: sampled
limits differ from the reference's by design), the share of its own drawn
range that trimming and settling left it (``drawn_range_kept``), and the
worst part distortion and joint gap of each accepted sample
(:mod:`artiaug.fidelity`), and how far apart the bodies that touch at rest in
its reference are in it (the seats: how many draws lift a part off, how many
accepted samples are apart beyond :data:`APART`); and the APD of the shots
themselves, validated as sampling validates against them, and the share of
each shot's own joint ranges trimmed where its parts collide. Categories
without a settings file run on the defaults: nothing was tuned on them; the
``--demo`` categories (Eyeglasses) run on the built-in demo objects.
"""

from __future__ import annotations

import json
import os
import time
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
from harness import machine, parser, peak_rss_mb

from artiaug.io.workfolder import REFERENCE_DIR
from artiaug.settings import load_settings, with_setting
from artiaug.stages.ingest import demo_data, ingest, split
from artiaug.stages.sample import rejection_reasons, sample
from artiaug.stages.sync import sync
from artiaug.stages.train import fit_shots
from artiaug.validate import validate_asset

MODES = {"ours": "synchronized", "scaling": "scaling"}
APART = 1e-3
"""Two bodies touching at rest in the reference count as apart in a sample beyond this share of its diagonal."""


def _spread(values: list[float]) -> dict[str, float]:
    if not values:
        return {}
    return {"median": round(float(np.median(values)), 4), "p95": round(float(np.percentile(values, 95)), 4),
            "min": round(float(np.min(values)), 4), "max": round(float(np.max(values)), 4)}


def _method(records: list) -> dict:
    attempts = len(records)
    accepted = [r for r in records if r.passed]
    corrected = [r for r in records if r.corrected]
    kept = [v for r in accepted for v in r.range_kept.values()]
    # what trimming and settling gave up of each accepted sample's own drawn range
    drawn = [1.0 - r.trimmed.get(j, 0.0) for r in accepted for j in r.range_kept]
    return {
        "attempts": attempts,
        "accepted": len(accepted),
        "first_try_validity": round(sum(r.first_try for r in records) / max(attempts, 1), 4),
        "validity_after_correction": round(len(accepted) / max(attempts, 1), 4),
        "accepted_after_trimming": sum(bool(r.trimmed) for r in accepted),
        "rejected_by": rejection_reasons(records),
        "correct_s_all": _spread([r.seconds_correct for r in records]),
        "correct_s_corrected": _spread([r.seconds_correct for r in corrected]),
        "correction_chamfer": _spread([r.correction.get("chamfer", 0.0) for r in corrected if r.passed]),
        "correction_steps": _spread([r.correction.get("iterations", 0) for r in corrected]),
        "polished": sum(bool(r.correction.get("polish")) for r in records),
        "correction_retreat_scale": _spread([r.correction.get("scale", 1.0) for r in corrected if r.passed]),
        "apd_x100_accepted_mean": round(100 * float(np.mean([r.apd for r in accepted])), 5) if accepted else None,
        "apd_x100_first_draws_mean": round(100 * float(np.nanmean([r.apd for r in records if r.first_try])), 5)
        if any(r.first_try for r in records) else None,
        "range_kept": _spread(kept),
        "range_kept_below_095": sum(v < 0.95 for v in kept),
        "drawn_range_kept": _spread(drawn),
        "drawn_range_kept_below_095": sum(v < 0.95 for v in drawn),
        "part_distortion_worst": _spread([max(r.distortion.values(), default=0.0) for r in accepted]),
        "joint_gap_worst": _spread([max(r.gaps.values(), default=0.0) for r in accepted]),
        # parts lifted off what they rest on in the reference: as drawn, and in what is delivered
        "first_try_failed_seat": sum("seat" in r.first_failed for r in records),
        "seat_gap_worst": _spread([max(r.seats.values(), default=0.0) for r in accepted]),
        "accepted_apart": sum(max(r.seats.values(), default=0.0) > APART for r in accepted),
    }


def main() -> None:
    cli = parser(__doc__)
    cli.add_argument("--categories", default="Scissors,Laptop,Bucket,Faucet,Refrigerator")
    cli.add_argument("--per-shape", type=int, default=8)
    cli.add_argument("--seed", type=int, default=0)
    cli.add_argument("--work", type=Path, default=Path("work/bench-correct"),
                     help="work folders (kept, so a rerun reuses the decomposition and the fine-tuning)")
    cli.add_argument("--demo", default="Eyeglasses",
                     help="categories run on the built-in demo objects (none of them has a settings file)")
    cli.add_argument("--methods", default=",".join(MODES), help="of " + ", ".join(MODES))
    cli.add_argument("--update", action="store_true",
                     help="keep the other categories of an existing --out file (same per-shape and seed)")
    cli.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                     help="override a setting, of [augment] (hinge=0) or of a table (correct.margin=0.25, "
                          "validate.seat=false), written as in a settings file, for a measurement of it")
    args = cli.parse_args()
    pairs = [item.split("=", 1) for item in args.set]
    overrides = {name: tomllib.loads(f"v = {value}")["v"] for name, value in pairs}
    result: dict = {"benchmark": __doc__.splitlines()[0], "machine": machine(cpus=os.cpu_count()),
                    "per_shape": args.per_shape, "seed": args.seed, "overrides": overrides, "categories": {}}
    if args.update and args.out.is_file():
        previous = json.loads(args.out.read_text())
        if (previous.get("per_shape"), previous.get("seed"), previous.get("overrides", {})) == (
                args.per_shape, args.seed, overrides):
            result["categories"] = previous["categories"]
    demo = [c for c in args.demo.split(",") if c]
    for category in [*(c for c in args.categories.split(",") if c), *demo]:
        settings = replace(load_settings(category), per_shape=args.per_shape, seed=args.seed)
        for name, value in pairs:
            settings = with_setting(settings, name, value, element="--set")
        work = args.work / category
        start = time.perf_counter()
        data = args.data
        if category in demo:
            data = work / "demo-data"
            demo_data(data, category, force=True)
        ingested = ingest(data, category, work / "work")
        shots, _ = split(ingested, settings.shots)
        fit_shots(work / "work", ingested, shots, settings, "cpu")
        sync(work / "work", shots, settings.sync, seed=settings.seed, blend=settings.blend, device="cpu")
        prepared = time.perf_counter() - start
        folders = ingested.folders
        entry: dict = {"settings_file": settings.source, "data": "demo" if category in demo else "shared",
                       "shots": shots, "prepare_s": round(prepared, 1)}
        for method in args.methods.split(","):
            mode = MODES[method]
            t = time.perf_counter()
            records = sample(work / "work", {s: folders[s] for s in shots}, work / method, settings, mode)
            entry[method] = {**_method(records), "seconds": round(time.perf_counter() - t, 1)}
        # the shots themselves, as sampling validates against them (joint ranges trimmed where their own parts
        # collide): the APD that keeping a reference's contacts as they are comes to
        references = [f for f in sorted((work / "work" / REFERENCE_DIR).iterdir()) if f.name in shots]
        own = [validate_asset(f, settings.validate, reference=f).apd for f in references]
        entry["apd_x100_references_mean"] = round(100 * float(np.mean(own)), 5)
        # what each shot's own range gave up where its own parts collide: every sample of it starts there
        entry["references_given_up"] = {
            f.name: {j: round(r["given_up"], 4)
                     for j, r in json.loads((f / "meta.json").read_text())["artiaug"]["trimmed"].items()}
            for f in references}
        result["categories"][category] = entry
        result["peak_rss_mb"] = peak_rss_mb()
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
