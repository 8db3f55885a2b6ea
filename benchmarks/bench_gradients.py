"""Benchmark: how exact the correction's depth gradients are on real samples.

For the first draws of each Bucket shot (the category whose samples correction
works hardest on), every contact the correction would act on is measured three
ways: MuJoCo's reported depth, the overlap of the two pieces' support points
along MuJoCo's own normal (which the analytic gradient differentiates), and the
central finite difference of MuJoCo's depth in each parameter. Records the share
of contacts where MuJoCo's depth falls short of the support overlap by more than
1% (its convex solver stopping before the true depth), and the relative error
of the analytic gradient against the finite differences, for contacts where the
two depths agree and where they do not.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from harness import machine, parser

from artiaug.compose import compose
from artiaug.correct import depth_gradients
from artiaug.settings import load_settings
from artiaug.stages import seeded_rng
from artiaug.stages.ingest import ingest, split
from artiaug.stages.sample import reference_state
from artiaug.stages.sync import sync
from artiaug.stages.train import fit_shots
from artiaug.validate.memory import piece_model
from artiaug.validate.run import excesses


def _key(e) -> tuple:
    return e.contact.geoms, round(e.value, 6), e.context, e.joint, e.start


def _depths(state, limits: dict, theta: np.ndarray, settings) -> tuple[object, list]:
    """The piece model of ``state``'s sample at ``theta`` and every contact beyond its allowance."""
    lay, corrector = state.lay, state.corrector
    asset, pieces = compose(lay, state.gen.displace(theta), state.thickness, limits=limits, visuals=False,
                            unturn=settings.unturn)
    pm = piece_model(asset, pieces, lay.piece_link)
    return pm, excesses(pm.model, settings.validate, corrector.reference, margin=0.0)


def main() -> None:
    import mujoco

    cli = parser(__doc__)
    cli.add_argument("--category", default="Bucket")
    cli.add_argument("--draws", type=int, default=3, help="first draws per shot")
    cli.add_argument("--work", type=Path, default=Path("work/bench-correct"))
    args = cli.parse_args()
    settings = load_settings(args.category)
    work = args.work / args.category / "work"
    ingested = ingest(args.data, args.category, work)
    shots, _ = split(ingested, settings.shots)
    fit_shots(work, ingested, shots, settings, "cpu")
    sync(work, shots, settings.sync, seed=settings.seed, blend=settings.blend, device="cpu")
    folders = ingested.folders
    agree, short = [], []
    shortfall = []
    for ref_id in shots:
        state = reference_state(work, ref_id, folders[ref_id], "synchronized", settings)
        corrector = state.correct(settings)
        lay, gen = state.lay, state.gen
        for index in range(args.draws):
            drawn, _, _ = gen.draw_valid(seeded_rng(settings.seed, "synchronized", ref_id, index), settings.max_redraws)
            limits = dict(drawn.limits) or {j.name: (j.lower, j.upper) for j in lay.asset.joints if j.limited}

            pm, found = _depths(state, limits, drawn.params, settings)
            if not found:
                continue
            grads = depth_gradients(pm, lay, corrector.kinematics, drawn.params, found)
            numeric = np.zeros_like(grads)
            for k in range(len(drawn.params)):
                step = np.zeros_like(drawn.params)
                step[k] = 1e-3
                up = {_key(e): e.contact.depth for e in _depths(state, limits, drawn.params + step, settings)[1]}
                down = {_key(e): e.contact.depth for e in _depths(state, limits, drawn.params - step, settings)[1]}
                for i, e in enumerate(found):
                    numeric[i, k] = (up.get(_key(e), np.nan) - down.get(_key(e), np.nan)) / 2e-3
            model, data = pm.model, mujoco.MjData(pm.model)
            for i, e in enumerate(found):
                data.qpos[:] = e.qpos
                mujoco.mj_kinematics(model, data)
                overlap = 0.0
                for side, g in ((1.0, e.contact.geoms[0]), (-1.0, e.contact.geoms[1])):
                    mesh = model.geom_dataid[g]
                    start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
                    world = model.mesh_vert[start:start + count] @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
                    overlap += float((side * world @ e.contact.normal).max())
                if not np.isfinite(numeric[i]).all() or not np.abs(numeric[i]).sum():
                    continue
                error = float(np.linalg.norm(grads[i] - numeric[i]) / np.linalg.norm(numeric[i]))
                gap = (overlap - e.contact.depth) / max(overlap, 1e-12)
                shortfall.append(gap)
                (agree if gap <= 0.01 else short).append(error)

    def spread(values: list[float]) -> dict:
        return {"count": len(values), "median": round(float(np.median(values)), 4) if values else None,
                "p90": round(float(np.percentile(values, 90)), 4) if values else None}

    result = {"benchmark": __doc__.splitlines()[0], "machine": machine(cpus=os.cpu_count()),
              "category": args.category, "shots": shots, "draws_per_shot": args.draws,
              "contacts": len(shortfall),
              "share_mujoco_depth_short_of_support_overlap": round(len(short) / max(len(shortfall), 1), 4),
              "gradient_relative_error_where_depths_agree": spread(agree),
              "gradient_relative_error_where_mujoco_falls_short": spread(short)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
