"""Benchmark: do converted objects look like their sources?

Every shared object is converted (convex-hull collision: the visual meshes are
written the same whatever the collision mode), then the source and the
converted folder are rendered at rest from the three views of
:data:`artiaug.render.VIEWS` with the same camera, framed on the source.
Records per object the mean absolute pixel difference (of 255) of each view,
and the distribution of the worst view over the objects.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np
from harness import machine, parser

from artiaug.io.dataset import find_objects, load_object
from artiaug.render import VIEWS, appearance_difference
from artiaug.stages.convert import convert

LIMIT = 3.0
"""Of 255: the largest mean absolute pixel difference the appearance test accepts."""


def main() -> None:
    args = parser(__doc__).parse_args()
    folders, _ = find_objects(args.data, None)
    per_object: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="artiaug-appearance-") as tmp:
        for folder in folders:
            out = convert(folder, Path(tmp) / folder.name, collision="hull")
            source = load_object(folder)
            views = appearance_difference(source, load_object(out))
            per_object[folder.name] = {"category": source.category, "views": [round(v, 3) for v in views],
                                       "worst": round(max(views), 3)}
    worst = np.array([r["worst"] for r in per_object.values()])
    result = {"benchmark": __doc__.splitlines()[0], "machine": machine(cpus=os.cpu_count()),
              "views": [list(v) for v in VIEWS], "limit": LIMIT, "objects": len(per_object),
              "within_limit": int((worst < LIMIT).sum()), "worst_median": round(float(np.median(worst)), 3),
              "worst_p95": round(float(np.percentile(worst, 95)), 3), "worst_max": round(float(worst.max()), 3),
              "worst_objects": sorted(per_object, key=lambda k: -per_object[k]["worst"])[:5],
              "per_object": per_object}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
