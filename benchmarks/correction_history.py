"""How correction's energy falls, step by step, on fresh draws of one reference of a work folder.

Reads a work folder that ``augment`` (or ``bench_categories.py``) fine-tuned
and synchronized, draws ``--draws`` codes of reference ``--reference`` (seeds
0, 1, ... of their own, not the sampling run's) as sampling draws them (a draw
that flips a triangle is drawn again, then shrunk) and corrects each as sampling
would, recording its energy after every Gauss-Newton step, the retreat's
share, and the deepest excess before and after (shares of the diagonal). For
each draw it also measures, without correcting, the deepest excess of the
shares 1/4, 1/2, 3/4 and 1 of its code (the segment a retreat searches, from
the reference to the draw): how soon contact begins on the way out.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from artiaug.compose import compose
from artiaug.settings import Settings, load_settings
from artiaug.stages.sample import ReferenceState, reference_state
from artiaug.validate.memory import piece_model
from artiaug.validate.run import excesses

SHARES = (0.25, 0.5, 0.75, 1.0)


def deepest_excess(state: ReferenceState, settings: Settings, theta: np.ndarray,
                   limits: dict[str, tuple[float, float]]) -> float:
    """The deepest excess of the sample of code ``theta`` (P,) with these joint ``limits``, as a share of the
    reference's diagonal, measured as correction measures it."""
    asset, pieces = compose(state.lay, state.gen.displace(theta), state.thickness, limits=limits, visuals=False,
                            unturn=settings.unturn)
    found = excesses(piece_model(asset, pieces, state.lay.piece_link).model, settings.validate, state.memory)
    return max((e.new for e in found), default=0.0) / state.lay.asset.bbox_diagonal()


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
        drawn, _, _ = state.gen.draw_valid(np.random.default_rng(seed), settings.max_redraws)
        limits = drawn.limits or own
        fixed = corrector.correct(drawn.params, limits)
        along = {f"{share:g}": deepest_excess(state, settings, share * drawn.params,
                                              {n: (o[0] + share * (limits[n][0] - o[0]),
                                                   o[1] + share * (limits[n][1] - o[1])) for n, o in own.items()})
                 for share in SHARES}
        result["draws"].append({"seed": seed, "energy": fixed.history, "iterations": fixed.iterations,
                                "scale": fixed.scale, "excess_before": fixed.excess[0],
                                "excess_after": fixed.excess[1], "clear": fixed.clear,
                                "excess_by_share": along})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
