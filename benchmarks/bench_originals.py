"""Benchmark: the shared PartNet-Mobility objects converted with convex pieces, validated as they are
and with their limits trimmed to where contact begins (``make bench``).

For every object: the rest penetration of each body pair (without a reference,
so reported, not failed), which checks fail, whether the driven dynamics reach
every limit, and, converted again with ``--trim-limits``, whether it then
passes and how much of each trimmed range it gave up. The summary counts the
objects with rest penetration beyond the tolerance and beyond larger depths,
the pass rates before and after trimming, and the median and worst range given up.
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
    config = ValidateConfig()
    folders, _ = find_objects(args.data, None)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for folder in folders:
            t0 = time.perf_counter()
            plain = convert(folder, Path(tmp) / folder.name, validate_config=config)
            report = validate_asset(plain, config)
            trimmed = convert(folder, Path(tmp) / f"{folder.name}-trimmed", validate_config=config, trim=True)
            again = validate_asset(trimmed, config)
            record = json.loads((trimmed / "meta.json").read_text())["artiaug"].get("trimmed", {})
            rows.append({
                "id": folder.name, "category": read_meta(folder).get("model_cat", ""),
                "seconds": round(time.perf_counter() - t0, 2),
                "passed": report.passed, "failed_checks": [c.name for c in report.checks if not c.passed],
                "dynamics": report.check("dynamics").detail,
                "rest_deepest": round(max(report.rest_contacts.values(), default=0.0), 5),
                "rest_contacts": {k: round(v, 5) for k, v in report.rest_contacts.items()},
                "apd": round(report.apd, 6),
                "trimmed_passed": again.passed,
                "trimmed_failed_checks": [c.name for c in again.checks if not c.passed],
                "trimmed": {name: round(r["given_up"], 4) for name, r in record.items()},
            })
    given_up = [v for r in rows for v in r["trimmed"].values()]
    deepest = [r["rest_deepest"] for r in rows]
    result = {
        "benchmark": "convert (convex pieces, refined) + validate without a reference; again with --trim-limits",
        "machine": machine(),
        "objects": len(rows),
        "tolerance": config.tolerance,
        "passed": sum(r["passed"] for r in rows),
        "dynamics_passed": sum("dynamics" not in r["failed_checks"] for r in rows),
        "passed_after_trimming": sum(r["trimmed_passed"] for r in rows),
        "rest_penetration_objects": {f">{d:g}": sum(x > d for x in deepest) for d in (config.tolerance, 0.02, 0.05)},
        "rest_deepest_median": round(statistics.median(deepest), 5),
        "rest_deepest_max": round(max(deepest), 5),
        "joints_trimmed": len(given_up),
        "range_given_up_median": round(statistics.median(given_up), 4) if given_up else 0.0,
        "range_given_up_max": round(max(given_up), 4) if given_up else 0.0,
        "failing": [f"{r['id']} {r['category']}: {', '.join(r['failed_checks'])}" for r in rows if not r["passed"]],
        "failing_after_trimming": [f"{r['id']} {r['category']}: {', '.join(r['trimmed_failed_checks'])}"
                                   for r in rows if not r["trimmed_passed"]],
        "peak_rss_mb": peak_rss_mb(),
        "per_object": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
