"""Figure: where two bodies touch at rest in a reference, and the same place in samples made from it.

Each object is pictured, side by side, framed on its visual vertices within
``--radius`` of its diagonal of where the given two bodies come nearest at
rest: a part lifted off what it rests on (the ``seat`` check) shows as the
gap it leaves. Writes one PNG.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from artiaug.io.dataset import URDF_NAME, load_object
from artiaug.render import framing_points, render, write_png
from artiaug.validate.run import load_mujoco


def seat_point(folder: Path, bodies: tuple[str, str]) -> np.ndarray:
    """(3,) where the two named bodies of ``folder`` come nearest at rest (the middle of their nearest
    collision geoms' nearest points, or of their deepest overlap), metres."""
    import mujoco  # deferred: artiaug.render picks MuJoCo's GL backend before mujoco is first imported

    model = load_mujoco(folder / URDF_NAME)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    geoms = [[g for g in range(model.ngeom) if (model.geom_contype[g] or model.geom_conaffinity[g])
              and (model.body(int(model.geom_bodyid[g])).name or "world") == name] for name in bodies]
    fromto, best = np.zeros(6), None
    for a in geoms[0]:
        for b in geoms[1]:
            distance = mujoco.mj_geomDistance(model, data, a, b, 1.0, fromto)
            if best is None or distance < best[0]:
                best = (distance, (fromto[:3] + fromto[3:]) / 2)
    if best is None:
        raise SystemExit(f"{folder}: no collision geoms on {bodies[0]} and {bodies[1]}")
    return best[1]


def main() -> None:
    cli = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    cli.add_argument("reference", type=Path, help="the reference's folder")
    cli.add_argument("samples", type=Path, nargs="+", help="sample folders made from it")
    cli.add_argument("--pair", default="link_0|world", help="the two bodies, a|b")
    cli.add_argument("--out", type=Path, required=True, help="PNG to write")
    cli.add_argument("--size", type=int, default=360, help="pixels per picture")
    cli.add_argument("--azimuth", type=float, default=90.0)
    cli.add_argument("--elevation", type=float, default=5.0)
    cli.add_argument("--radius", type=float, default=0.08, help="share of the diagonal framed about the contact")
    args = cli.parse_args()
    pictures = []
    for folder in [args.reference, *args.samples]:
        asset = load_object(folder)
        point = seat_point(folder, tuple(args.pair.split("|", 1)))
        vertices = asset.all_vertices()
        near = vertices[np.linalg.norm(vertices - point, axis=1) < args.radius * asset.bbox_diagonal()]
        pictures.append(render(asset, args.size, args.azimuth, args.elevation,
                               framing_points(near, args.azimuth, args.elevation)))
    write_png(np.concatenate(pictures, axis=1), args.out)


if __name__ == "__main__":
    main()
