"""Figure: what the form check rejects, beside what it accepts, from a ``bench_correct.py`` output.

For each reference of one method's output folder with a sample rejected by the
form check (``form`` in its record): the reference, its first rejected sample
and its first accepted one, each from the side and from the front, framed
alike (the rejected sample's reason is in ``report.json``). Writes one PNG.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from artiaug.io.dataset import load_object
from artiaug.io.workfolder import REJECTED_DIR
from artiaug.render import framing, render, write_png

VIEWS = ((90.0, -20.0), (0.0, -10.0))
"""(azimuth, elevation) degrees of the two views of each object."""


def main() -> None:
    cli = argparse.ArgumentParser(description=__doc__)
    cli.add_argument("samples", type=Path, help="a bench_correct.py method folder, e.g. work/bench-correct/Bucket/ours")
    cli.add_argument("--references", type=Path, required=True, help="the work folder's references/ folder")
    cli.add_argument("--out", type=Path, required=True, help="PNG to write")
    cli.add_argument("--size", type=int, default=220, help="pixels per view")
    cli.add_argument("--rows", type=int, default=3, help="references shown at most")
    args = cli.parse_args()
    records = json.loads((args.samples / "report.json").read_text())["samples"]
    rows = []
    for ref in dict.fromkeys(r["reference"] for r in records):
        mine = [r for r in records if r["reference"] == ref]
        rejected = next((r for r in mine if "form" in r["failed"]), None)
        accepted = next((r for r in mine if r["passed"]), None)
        if rejected is None or accepted is None:
            continue
        assets = [load_object(args.references / ref), load_object(args.samples / REJECTED_DIR / rejected["name"]),
                  load_object(args.samples / accepted["name"])]
        tiles = []
        for azimuth, elevation in VIEWS:
            frame = framing(*assets, azimuth=azimuth, elevation=elevation)
            tiles.extend(render(a, size=args.size, azimuth=azimuth, elevation=elevation, frame=frame) for a in assets)
        rows.append(np.concatenate(tiles, axis=1))
        if len(rows) == args.rows:
            break
    if not rows:
        raise SystemExit(f"{args.samples}: no reference has both a sample rejected by the form check and an "
                         "accepted one (run bench_correct.py with --set form=true)")
    write_png(np.concatenate(rows, axis=0), args.out)


if __name__ == "__main__":
    main()
