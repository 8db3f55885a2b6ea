"""Benchmark: do wire handles keep their form? The pieces' field alone against one affine map per wire.

On an augment work folder (``bench_categories.py``'s Bucket one by default), every
reference with a wire-like part (:func:`artiaug.compose.wire_like`) draws the same
codes twice: with ``[augment] wire`` off (the wire moves with the fields of the
many small pieces along it) and on (one affine map, its ends blended into the
ears' field). For each draw, of the wire part: its distortion (what no affine map
explains: waves, kinks; a share of the part's diagonal), its joint gap (how much
farther its nearest point lies from the hinge axis than in the reference, a share
of the object's diagonal) and whether its proportions (size against its parent,
arch height over width) lie within the range of the reference's and its
reconstructions of the shots, widened by 10% (:class:`artiaug.fidelity.WireRange`).
Draws are taken as drawn (no redraw), so both settings see the same codes. With
``--figure``, a PNG: per reference shown, the reference and its first draws, wire
off above, on below, framed alike.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
from harness import machine, parser, quantiles

from artiaug.compose import compose, parent_part
from artiaug.fidelity import asset_wire_form, joint_gaps, part_distortion
from artiaug.render import framing, render, write_png
from artiaug.settings import load_settings
from artiaug.stages import seeded_rng
from artiaug.stages.sample import reference_state

SEED = 1
"""The draws' seed: one that played no part in any choice."""


def main() -> None:
    cli = parser(__doc__)
    cli.add_argument("--work", type=Path, default=Path("work/bench-categories/Bucket/work"),
                     help="an augment work folder (decomposed, fine-tuned and synchronized)")
    cli.add_argument("--category", default="Bucket")
    cli.add_argument("--draws", type=int, default=40, help="codes drawn per reference")
    cli.add_argument("--figure", type=Path, help="PNG to write")
    cli.add_argument("--shown", type=int, default=2, help="references in the figure")
    cli.add_argument("--columns", type=int, default=5, help="draws per row of the figure")
    args = cli.parse_args()
    base = load_settings(args.category, args.work.parent / "defaults.toml"
                         if (args.work.parent / "defaults.toml").is_file() else None)
    result: dict = {"benchmark": __doc__.splitlines()[0], "machine": machine(), "work": str(args.work),
                    "draws": args.draws, "seed": SEED, "references": {}}
    rows = []
    for ref in sorted(p.name for p in (args.work / "references").iterdir()):
        states = {wire: reference_state(args.work, ref, args.data / ref, "synchronized", replace(base, wire=wire))
                  for wire in (False, True)}
        lay = states[True].lay
        wires = [c for c, pp in enumerate(lay.parts) if pp.wire and parent_part(lay, c) is not None]
        if not wires:
            continue
        c = wires[0]
        part, up = lay.parts[c].part, lay.parts[parent_part(lay, c)].part  # type: ignore[index]
        allowed = states[True].gen.wires[c]
        rng = seeded_rng(SEED, "bench_wire", ref)
        codes = [states[True].gen.draw(rng).params for _ in range(args.draws)]
        record, pictures = {}, {}
        for wire, st in states.items():
            measures: dict[str, list] = {"distortion": [], "gap": [], "within": []}
            assets = []
            for theta in codes:
                limits = st.gen.reference.joint_limits(theta) if st.gen.reference is not None else {}
                asset, _ = compose(st.lay, st.gen.displace(theta), st.thickness, limits=limits, unturn=base.unturn)
                measures["distortion"].append(part_distortion(st.lay.asset, asset)[part.top])
                measures["gap"].append(joint_gaps(st.lay.asset, asset).get(str(part.joint), 0.0))
                measures["within"].append(allowed.holds(asset_wire_form(asset, part.links, up.links)))
                assets.append(asset)
            record["on" if wire else "off"] = {"distortion": quantiles(measures["distortion"]),
                                               "gap": quantiles(measures["gap"]),
                                               "within_range": round(float(np.mean(measures["within"])), 3)}
            pictures[wire] = assets[:args.columns]
        result["references"][ref] = {"wire": part.top, **record}
        if args.figure and len(rows) < 2 * args.shown:
            frame = framing(lay.asset, *pictures[False], *pictures[True], azimuth=0.0, elevation=-10.0)
            for wire in (False, True):
                tiles = [render(a, 200, 0.0, -10.0, frame) for a in [lay.asset, *pictures[wire]]]
                rows.append(np.concatenate(tiles, axis=1))
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")
    if args.figure and rows:
        write_png(np.concatenate(rows, axis=0), args.figure)


if __name__ == "__main__":
    main()
