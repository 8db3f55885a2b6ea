"""Benchmark: what correction does to the samples that matter to the distribution metrics.

Reads an ``evaluate`` output folder (its ``evaluation.json`` and the sample
folders of ``uncorrected`` and ``ours``). For every seed and every test object,
the uncorrected draw nearest to it (the one MMD counts) is followed into
``ours``, where the same code was drawn: whether it passed as drawn, how far
correction moved it (the record's Chamfer, a share of the diagonal, and the
squared Chamfer between the two normalised clouds, the metrics' own
distance), and its distance to that test object before and after. Records
the per-object rows and, per seed, the share of nearest draws that needed
correction and the median cloud distance a correction moved a sample.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from harness import machine, parser

from artiaug.metrics import chamfer, chamfer_matrix
from artiaug.stages.evaluate import clouds


def main() -> None:
    cli = parser(__doc__)
    cli.add_argument("evaluation", type=Path, help="an evaluate --out folder")
    args = cli.parse_args()
    summary = json.loads((args.evaluation / "evaluation.json").read_text())["summary"]
    test_ids = summary["test"]
    test = clouds([args.data / t for t in test_ids], 0)
    result: dict = {"benchmark": __doc__.splitlines()[0], "machine": machine(cpus=os.cpu_count()),
                    "category": summary["category"], "seeds": {}}
    for seed in summary["seeds"]:
        drawn = json.loads((args.evaluation / "uncorrected" / f"seed{seed}" / "report.json").read_text())["samples"]
        ours = {r["name"]: r for r in json.loads(
            (args.evaluation / "ours" / f"seed{seed}" / "report.json").read_text())["samples"]}
        made = clouds([Path(r["path"]) for r in drawn], seed)
        nearest = chamfer_matrix(made, test).argmin(axis=0)
        rows, moved = [], []
        for t, (test_id, i) in enumerate(zip(test_ids, nearest, strict=True)):
            record = drawn[int(i)]
            after = ours.get(record["name"])
            row = {"test": test_id, "draw": record["name"], "passed_as_drawn": record["passed"],
                   "distance_drawn": round(float(chamfer(made[int(i)], test[t])), 7)}
            if after is not None and after["passed"]:
                [corrected] = clouds([Path(after["path"])], seed)
                row.update(corrected=bool(after["correction"].get("taken")),
                           correction_chamfer=round(float(after["correction"].get("chamfer", 0.0)), 5),
                           moved=round(float(chamfer(made[int(i)], corrected)), 7),
                           distance_ours=round(float(chamfer(corrected, test[t])), 7))
                if row["corrected"]:
                    moved.append(row["moved"])
            rows.append(row)
        result["seeds"][str(seed)] = {
            "rows": rows,
            "nearest_needing_correction": round(sum(not r["passed_as_drawn"] for r in rows) / len(rows), 4),
            "moved_median": round(float(np.median(moved)), 7) if moved else None}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
