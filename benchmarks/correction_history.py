"""How correction's energy falls, step by step, on fresh draws of one reference of a work folder.

Reads a work folder that ``augment`` (or ``bench_categories.py``) fine-tuned
and synchronized, draws ``--draws`` codes of reference ``--reference`` (seeds
0, 1, ... of their own, not the sampling run's) and corrects each as sampling
would, recording its energy after every Gauss-Newton step, the retreat's
share, and the deepest excess before and after (shares of the diagonal).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from artiaug.settings import load_settings
from artiaug.stages.sample import reference_state


def main() -> None:
    cli = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    cli.add_argument("--work", type=Path, required=True, help="work folder (fine-tuned and synchronized)")
    cli.add_argument("--object", type=Path, required=True, help="the reference's object folder")
    cli.add_argument("--settings", type=Path, default=None, help="settings file (default: the category's)")
    cli.add_argument("--draws", type=int, default=3)
    cli.add_argument("--out", type=Path, required=True, help="JSON file to write")
    args = cli.parse_args()
    meta = json.loads((args.object / "meta.json").read_text())
    settings = replace(load_settings(meta.get("model_cat", ""), args.settings), seed=0)
    state = reference_state(args.work, args.object.name, args.object, "synchronized", settings)
    corrector = state.correct(settings)
    own = {j.name: (j.lower, j.upper) for j in corrector.lay.asset.joints if j.limited}
    result: dict = {"benchmark": __doc__.splitlines()[0], "reference": args.object.name,
                    "params": state.gen.params, "draws": []}
    for seed in range(args.draws):
        drawn = state.gen.draw(np.random.default_rng(seed))
        fixed = corrector.correct(drawn.params, drawn.limits or own)
        result["draws"].append({"seed": seed, "energy": fixed.history, "iterations": fixed.iterations,
                                "scale": fixed.scale, "excess_before": fixed.excess[0],
                                "excess_after": fixed.excess[1], "clear": fixed.clear})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
