"""Benchmark: do accepted samples look like their references?

For each ``augment`` output folder given, every accepted sample and its
reference are rendered at rest from the three views of
:data:`artiaug.render.VIEWS`; per link, the mean colour of the pixels that show
it is compared (the largest channel difference, of 255), and every material of
the reference with a texture must have a texture in the sample. Records per
run the distribution over samples of the worst link's colour difference and
the samples with a texture missing.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np
from harness import appearance, machine


def main() -> None:
    cli = argparse.ArgumentParser(description=__doc__)
    cli.add_argument("--out", type=Path, required=True, help="JSON file to write")
    cli.add_argument("runs", type=Path, nargs="+", help="augment output folders (each with its report.json)")
    args = cli.parse_args()
    result: dict = {"benchmark": __doc__.splitlines()[0], "machine": machine(cpus=os.cpu_count()), "runs": {}}
    for run in args.runs:
        report = json.loads((run / "report.json").read_text())
        data = Path(json.loads((run / "settings.json").read_text())["data"])  # resolved when it ran
        change, missing = appearance(data, run, report["samples"])
        worst = list(change.values())
        values = np.array(worst) if worst else np.zeros(1)
        result["runs"][run.name if run.name != "out" else run.parent.name] = {
            "accepted": len(worst), "colour_difference_median": round(float(np.median(values)), 2),
            "colour_difference_p95": round(float(np.percentile(values, 95)), 2),
            "colour_difference_max": round(float(values.max()), 2), "texture_missing": missing}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
