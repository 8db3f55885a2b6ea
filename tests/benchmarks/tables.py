"""Print the README's correction table from ``tests/benchmarks/results/correct.json`` (markdown)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def correction_table(path: Path = RESULTS / "correct.json") -> str:
    data = json.loads(path.read_text())
    rows = ["| category (settings) | method | attempts | first try | after correction | APD x10^2 (accepted) "
            "| correction s, median / p95 (corrected) | range kept, median (min) |",
            "|---|---|---|---|---|---|---|---|"]
    for category, entry in data["categories"].items():
        tuned = "tuned" if entry["settings_file"] else "defaults"
        for method in ("ours", "scaling"):
            m = entry[method]
            spent = m["correct_s_corrected"]
            kept = m["range_kept"]
            rows.append(f"| {category} ({tuned}) | {method} | {m['attempts']} | {m['first_try_validity']:.1%} "
                        f"| **{m['validity_after_correction']:.1%}** | {m['apd_x100_accepted_mean']:.4f} "
                        f"| {spent.get('median', 0):.2f} / {spent.get('p95', 0):.2f} "
                        f"| {kept.get('median', 0):.2f} ({kept.get('min', 0):.2f}) |")
    return "\n".join(rows)


if __name__ == "__main__":
    sys.stdout.write(correction_table() + "\n")
