"""Benchmark of ``augment`` on the shared Scissors (``make bench``).

The whole run from a cold work folder and an empty piece cache (CoACD runs on
every link): the four shared Scissors as shots, 40 accepted samples each. Records
the time of each stage and in all (goal: under 10 minutes), the per-sample time
of sampling + composing + exporting (median, goal under 0.3 s), of validation
and of correction (median and 95th percentile, goal under 0.5 s median), the
attempts, first-try passes and passes after correction, why the others were
rejected, the worst part distortion and joint gap of each accepted sample
(:mod:`artiaug.fidelity`), and the peak memory of the process; then, where SAPIEN is
installed, how many of all the samples written (rejected ones included) also
load in SAPIEN (``validate --sapien``'s check, after the memory is taken). With
``--format urdf,mjcf``, how many accepted samples' ``model.xml`` compile to what their
URDF does (the ``load_mjcf`` check, part of their validation). And the sweep animations:
how many, and the seconds each took to render and write.
"""

from __future__ import annotations

import importlib.util
import json
import os
import resource
import shutil
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from harness import machine, parser, peak_rss_mb

from artiaug.settings import load_settings
from artiaug.stages.augment import augment
from artiaug.validate.mjcf_check import load_mjcf
from artiaug.validate.sapien_check import load_sapien


def _quantiles(values: list[float]) -> dict[str, float]:
    """Median, 95th percentile and maximum of ``values`` (each sample's worst part distortion or joint
    gap, a share of the part's or the object's diagonal: :mod:`artiaug.fidelity`)."""
    if not values:
        return {}
    return {"median": round(float(np.median(values)), 5), "p95": round(float(np.percentile(values, 95)), 5),
            "max": round(float(np.max(values)), 5)}


def main() -> None:
    cli = parser(__doc__)
    cli.add_argument("--category", default="Scissors")
    cli.add_argument("--sheets", type=Path, help="copy the run's contact sheets into this folder")
    cli.add_argument("--format", default="urdf", choices=("urdf", "urdf,mjcf"), help="what each sample is written as")
    args = cli.parse_args()
    settings = replace(load_settings(args.category), mjcf=args.format == "urdf,mjcf")
    with tempfile.TemporaryDirectory(prefix="artiaug-bench-") as tmp:
        os.environ["ARTIAUG_CACHE"] = str(Path(tmp) / "cache")
        start = time.perf_counter()
        summary = augment(args.data, args.category, Path(tmp) / "out", settings, work=Path(tmp) / "work",
                          device="cpu")
        total = time.perf_counter() - start
        samples = json.loads((Path(tmp) / "out" / "report.json").read_text())["samples"]
        textured = sum(any((Path(s["path"]) / "images").glob("*")) for s in samples if s["passed"])
        if args.sheets:
            args.sheets.mkdir(parents=True, exist_ok=True)
            for sheet in summary.sheets:
                shutil.copy(sheet, args.sheets / f"{args.category.lower()}-{Path(sheet).name}")
        peak = peak_rss_mb(), peak_rss_mb(resource.RUSAGE_CHILDREN)
        sapien: dict | str = "not installed"
        if importlib.util.find_spec("sapien") is not None:
            checks = [load_sapien(Path(s["path"]) / "mobility.urdf") for s in samples]
            sapien = {"loaded": sum(c.passed for c in checks), "of": len(checks),
                      "failures": [c.detail for c in checks if not c.passed]}
        mjcf: dict | str = "not written"
        if settings.mjcf:
            checks = [load_mjcf(Path(s["path"])) for s in samples if s["passed"]]
            mjcf = {"same_as_urdf": sum(c.passed for c in checks), "of": len(checks),
                    "failures": [c.detail for c in checks if not c.passed]}
    make = [s["seconds_compose"] + s["seconds_export"] for s in samples]
    result = {
        "benchmark": f"augment {args.category}: cold work folder and piece cache, "
                     f"{len(summary.shots)} shots x {settings.per_shape} samples",
        "machine": machine(cpus=os.cpu_count()),
        "shots": summary.shots,
        "total_s": round(total, 1),
        "stage_s": {k: round(v, 1) for k, v in summary.stage_seconds.items()},
        "attempted": summary.attempted,
        "passed": summary.passed,
        "first_try": summary.first_try,
        "corrected": summary.corrected,
        "trimmed": summary.trimmed,
        "pass_share": round(summary.passed / max(summary.attempted, 1), 3),
        "first_try_share": round(summary.first_try / max(summary.attempted, 1), 3),
        "rejected_by": summary.reasons,
        "passed_with_textures": textured,
        "fidelity_accepted": {key: _quantiles([max(s[key].values(), default=0.0) for s in samples if s["passed"]])
                              for key in ("distortion", "gaps")},
        "per_sample_s": {"sample_compose_export_median": round(float(np.median(make)), 3),
                         "sample_compose_export_p95": round(float(np.percentile(make, 95)), 3),
                         "validate_median": round(float(np.median([s["seconds_validate"] for s in samples])), 3),
                         "correct_median": round(float(np.median([s["seconds_correct"] for s in samples])), 3),
                         "correct_p95": round(float(np.percentile([s["seconds_correct"] for s in samples], 95)), 3)},
        "per_reference": {ref: {"attempted": sum(s["reference"] == ref for s in samples),
                                "first_try": sum(s["reference"] == ref and s["first_try"] for s in samples),
                                "passed": sum(s["reference"] == ref and s["passed"] for s in samples)}
                          for ref in summary.shots},
        "peak_rss_mb": peak[0],
        "peak_rss_children_mb": peak[1],
        "sapien": sapien,
        "mjcf": mjcf,
        "animations": {"count": len(summary.animations),
                       "seconds_each": round(summary.stage_seconds.get("animations", 0.0)
                                             / max(len(summary.animations), 1), 2)},
        "goals": {"total_under_600_s": total < 600,
                  "sample_compose_export_under_0.3_s": float(np.median(make)) < 0.3,
                  "correct_under_0.5_s": float(np.median([s["seconds_correct"] for s in samples])) < 0.5},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
