"""The README's correction table, from ``tests/benchmarks/results/correct.json``.

``python tests/benchmarks/tables.py`` rewrites it in ``README.md``, between its two marker comments.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
README = Path(__file__).resolve().parents[2] / "README.md"
BEGIN, END = "<!-- correction table: tests/benchmarks/tables.py -->", "<!-- end of correction table -->"


def correction_table(path: Path = RESULTS / "correct.json") -> str:
    data = json.loads(path.read_text())
    asked = data["per_shape"]
    rows = ["| category (settings) | method | attempts | accepted | first try | after correction "
            "| APD x10^2 (accepted) | correction s: median of all; median / p95 of corrected "
            "| deformation kept by correction, median (min) | Chamfer moved, median (share of diagonal) "
            "| range over the reference's, median (min) | drawn range kept, median (min) |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for category, entry in data["categories"].items():
        tuned = "tuned" if entry["settings_file"] else "defaults"
        if entry.get("data") == "demo":
            tuned += ", demo objects"
        for method in ("ours", "scaling"):
            if method not in entry:
                continue
            m = entry[method]
            spent, every = m["correct_s_corrected"], m["correct_s_all"]
            kept, share, moved = m["range_kept"], m["correction_retreat_scale"], m["correction_chamfer"]
            drawn = m.get("drawn_range_kept", {})
            rows.append(f"| {category} ({tuned}) | {method} | {m['attempts']} "
                        f"| {m['accepted']} of {asked * len(entry['shots'])} | {m['first_try_validity']:.1%} "
                        f"| **{m['validity_after_correction']:.1%}** | {m['apd_x100_accepted_mean']:.4f} "
                        f"| {every.get('median', 0):.2f}; {spent.get('median', 0):.2f} / {spent.get('p95', 0):.2f} "
                        f"| {share.get('median', 1):.2f} ({share.get('min', 1):.2f}) | {moved.get('median', 0):.3f} "
                        f"| {kept.get('median', 0):.2f} ({kept.get('min', 0):.2f}) "
                        f"| {drawn.get('median', 0):.2f} ({drawn.get('min', 0):.2f}) |")
    return "\n".join(rows)


def main() -> None:
    text = README.read_text(encoding="utf-8")
    if BEGIN not in text or END not in text:
        sys.exit(f"{README}: no {BEGIN} ... {END} markers")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    README.write_text(f"{head}{BEGIN}\n{correction_table()}\n{END}{tail}", encoding="utf-8")


if __name__ == "__main__":
    main()
