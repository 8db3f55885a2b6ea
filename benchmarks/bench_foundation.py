"""Benchmark: convert + validate over the shared PartNet-Mobility sample.

Writes per-object seconds, the median, the peak resident memory and the
validation outcome of every object to a JSON file (``make bench``).
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from pathlib import Path

from harness import machine, parser, peak_rss_mb

from artiaug.io.dataset import find_objects, read_meta
from artiaug.stages.convert import convert
from artiaug.validate import ValidateConfig, validate_asset


def main() -> None:
    args = parser(__doc__).parse_args()
    folders, _ = find_objects(args.data, None)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for folder in folders:
            t0 = time.perf_counter()
            out = convert(folder, Path(tmp) / folder.name, collision="hull")
            t1 = time.perf_counter()
            report = validate_asset(out, ValidateConfig())
            t2 = time.perf_counter()
            worst = report.worst
            rows.append({
                "id": folder.name, "category": read_meta(folder).get("model_cat", ""),
                "convert_s": round(t1 - t0, 4), "validate_s": round(t2 - t1, 4), "total_s": round(t2 - t0, 4),
                "passed": report.passed, "failed_checks": [c.name for c in report.checks if not c.passed],
                "worst_new_penetration": round(worst.fraction, 5) if worst else 0.0,
                "worst_at": f"{worst.body_a}|{worst.body_b} {worst.joint}={worst.value:.3f} ({worst.context})"
                if worst else "",
                "rest_contacts": {k: round(v, 5) for k, v in report.rest_contacts.items()},
            })
    totals = [r["total_s"] for r in rows]
    result = {
        "benchmark": "convert + validate (hull collision, 64 sweep steps, 300 dynamics steps)",
        "machine": machine(),
        "objects": len(rows),
        "median_s_per_object": round(statistics.median(totals), 4),
        "median_convert_s": round(statistics.median(r["convert_s"] for r in rows), 4),
        "median_validate_s": round(statistics.median(r["validate_s"] for r in rows), 4),
        "max_s_per_object": round(max(totals), 4),
        "peak_rss_mb": peak_rss_mb(),
        "validate_passed": sum(r["passed"] for r in rows),
        "failing": [f"{r['id']} {r['category']}: {r['worst_at']} {r['worst_new_penetration']:.2%}"
                    for r in rows if not r["passed"]],
        "per_object": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
