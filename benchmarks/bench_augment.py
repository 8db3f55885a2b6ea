"""Benchmark of ``augment`` on the shared Scissors (``make bench``).

The whole run from a cold work folder and an empty piece cache (CoACD runs on
every link): the four shared Scissors as shots, 40 accepted samples each. Records
the time of each stage and in all (goal: under 10 minutes), the per-sample time
of sampling + composing + exporting (median, goal under 0.3 s), of validation
and of correction (median and 95th percentile, goal under 0.5 s median), the
attempts, first-try passes and passes after correction, why the others were
rejected, the worst part distortion and joint gap of each accepted sample
(:mod:`artiaug.fidelity`), of each wire-like part (a bucket's handle) its distortion,
gap and whether its proportions lie in its shots' range, the appearance of each
accepted sample against its reference (the largest change of a link's mean colour
over three views, of 255, and any texture of the reference the sample lacks:
``bench_sample_appearance.py``'s check), and the peak memory of the process; then, where SAPIEN is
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
from harness import appearance, machine, parser, peak_rss_mb, quantiles

from artiaug.settings import load_settings
from artiaug.stages.augment import augment
from artiaug.validate.mjcf_check import load_mjcf
from artiaug.validate.sapien_check import load_sapien

COLOUR_TOLERANCE = 10.0
"""Largest change of a link's mean colour (of 255) counted as looking like the reference."""


def _appearance(data: Path, run: Path, samples: list[dict]) -> dict:
    """The appearance check of every accepted sample in ``samples`` (``harness.appearance``): the distribution
    of the colour change, the share within :data:`COLOUR_TOLERANCE`, the samples beyond it and those missing
    a texture."""
    raw, missing = appearance(data, run, samples)
    change = {name: round(value, 2) for name, value in raw.items()}
    return {"colour_change": quantiles(list(change.values())),
            "within_tolerance": round(float(np.mean([v <= COLOUR_TOLERANCE for v in change.values()])), 3),
            "beyond_tolerance": {k: v for k, v in change.items() if v > COLOUR_TOLERANCE},
            "texture_missing": missing}


def _wires(samples: list[dict]) -> dict:
    """Over the wire-like parts of every accepted sample: distortion, gap and the share whose proportions
    lie in the shots' range (empty where there are none)."""
    wires = [w for s in samples if s["passed"] for w in s.get("wires", {}).values()]
    if not wires:
        return {}
    return {"parts": len(wires), "distortion": quantiles([w["distortion"] for w in wires]),
            "gap": quantiles([w["gap"] for w in wires]),
            "within_range": round(float(np.mean([w["within"] for w in wires])), 3)}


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
        appearance = _appearance(args.data, Path(tmp) / "out", samples)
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
        "fidelity_accepted": {key: quantiles([max(s[key].values(), default=0.0) for s in samples if s["passed"]])
                              for key in ("distortion", "gaps")},
        "wires_accepted": _wires(samples),
        "appearance_accepted": appearance,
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
