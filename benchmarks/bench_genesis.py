"""Benchmark: the Genesis load check (``validate --genesis``) on every shared object and on samples.

Needs Genesis (``make bench-genesis`` installs it, with artiaug, into ``.venv-genesis``). Every shared
object is converted as ``convert`` does by default (convex pieces, refined; the piece cache makes a
second run fast), then loaded in Genesis on its CPU backend with a fixed base: movable joints
against the file (names, types, limits), each joint set to its lower, middle and upper value with
200 steps at each, every link position finite. Then the same check on every accepted sample of the
``augment`` output folders given (``--samples``). Records per asset the outcome, the check's detail
and its seconds (the first asset of a process also pays Genesis's kernel compilation, cached on
disk after it).
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from harness import machine, parser, peak_rss_mb

from artiaug.io.dataset import URDF_NAME, find_objects, load_object
from artiaug.io.workfolder import REJECTED_DIR
from artiaug.stages.convert import convert
from artiaug.validate.genesis_check import load_genesis


def _checked(urdf: Path) -> dict:
    start = time.perf_counter()
    check = load_genesis(urdf)
    return {"passed": check.passed, "detail": check.detail, "seconds": round(time.perf_counter() - start, 2)}


def _summary(rows: dict[str, dict]) -> dict:
    seconds = [r["seconds"] for r in rows.values()]
    return {"passed": sum(r["passed"] for r in rows.values()), "of": len(rows),
            "failures": {k: r["detail"] for k, r in rows.items() if not r["passed"]},
            "seconds_median": round(float(np.median(seconds)), 2) if seconds else None,
            "seconds_max": round(float(np.max(seconds)), 2) if seconds else None}


def main() -> None:
    cli = parser(__doc__)
    cli.add_argument("--samples", type=Path, nargs="*", default=[], help="augment output folders")
    args = cli.parse_args()
    folders, _ = find_objects(args.data, None)
    originals: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="artiaug-genesis-") as tmp:
        for folder in folders:
            out = convert(folder, Path(tmp) / folder.name)
            originals[folder.name] = {"category": load_object(folder).category, **_checked(out / URDF_NAME)}
    samples: dict[str, dict] = {}
    for root in args.samples:
        for urdf in sorted(root.glob(f"*/{URDF_NAME}")):
            if urdf.parent.name != REJECTED_DIR:
                samples[f"{root.name}/{urdf.parent.name}"] = _checked(urdf)
    result = {
        "benchmark": "validate --genesis: the shared objects converted by default, and accepted samples",
        "machine": machine(cpus=os.cpu_count(), genesis=importlib.metadata.version("genesis-world")),
        "originals": _summary(originals),
        "samples": _summary(samples),
        "peak_rss_mb": peak_rss_mb(),
        "per_original": originals,
        "per_sample": samples,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
