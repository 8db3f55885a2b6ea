"""Benchmark: MJCF export of every shared object (``convert --format urdf,mjcf``).

Each shared object is converted twice with convex-hull collision (the MJCF is written the same
whatever the collision mode), without and with ``model.xml``. Records per object whether
``model.xml`` compiles to the object its URDF compiles to (the ``load_mjcf`` check of
:mod:`artiaug.validate.mjcf_check`), the mean absolute pixel difference (of 255) between the MJCF
model and the converted asset rendered at rest from the three views of :data:`artiaug.render.VIEWS`
with the same camera, and what the MJCF adds: seconds of conversion and bytes on disk.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from harness import machine, parser

from artiaug import render
from artiaug.io.dataset import find_objects, load_object
from artiaug.io.mjcf import MJCF_NAME
from artiaug.stages.convert import convert
from artiaug.validate.mjcf_check import load_mjcf

LIMIT = 3.0
"""Of 255: the largest mean absolute pixel difference the converted-appearance test accepts."""


def _bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def main() -> None:
    args = parser(__doc__).parse_args()
    folders, _ = find_objects(args.data, None)
    per_object: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="artiaug-mjcf-") as tmp:
        for folder in folders:
            start = time.perf_counter()
            plain = convert(folder, Path(tmp) / "plain" / folder.name, collision="hull")
            middle = time.perf_counter()
            both = convert(folder, Path(tmp) / "both" / folder.name, collision="hull", mjcf=True)
            end = time.perf_counter()
            check = load_mjcf(both)
            per_object[folder.name] = {
                "category": load_object(folder).category, "same_as_urdf": check.passed, "detail": check.detail,
                "appearance": round(max(render.model_difference(load_object(both), both / MJCF_NAME)), 3),
                "extra_s": round((end - middle) - (middle - start), 2),
                "extra_bytes": _bytes(both) - _bytes(plain)}
    rows = list(per_object.values())
    appearance = np.array([r["appearance"] for r in rows])
    extra = np.array([r["extra_s"] for r in rows])
    result = {
        "benchmark": "MJCF export of every shared object: model.xml against mobility.urdf",
        "machine": machine(cpus=os.cpu_count()),
        "objects": len(rows),
        "same_as_urdf": sum(r["same_as_urdf"] for r in rows),
        "appearance_within_limit": int((appearance < LIMIT).sum()),
        "appearance": {"median": round(float(np.median(appearance)), 3), "max": round(float(appearance.max()), 3)},
        "extra_s": {"median": round(float(np.median(extra)), 2), "max": round(float(extra.max()), 2)},
        "extra_bytes_median": int(np.median([r["extra_bytes"] for r in rows])),
        "per_object": per_object,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
