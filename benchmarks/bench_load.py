"""What validating and converting cost as an object grows: chains of 10, 40 and 200 joints, and a 2M-face mesh.

Each case is written as a PartNet-Mobility folder and run in a process of
its own, as a user would run ``artiaug validate`` and ``artiaug convert``, so
its peak memory is its own: seconds and peak resident memory (MiB) for
``convert --collision hull`` and for ``validate`` of what it wrote. The chain
is a snake of boxes, each turning +-0.3 rad on the end of the one before, about
z and -z in turn, so that with every joint at one limit it zigzags instead of
coiling onto itself: no two boxes touch, and what is measured is the
validator's cost, not that of measuring ever more contacts. Each converted
chain is validated once more with every joint damping set to 0, which tells
whether a failing drive is the damping's doing. The mesh is an icosphere
with faces split until it has at least 2M, on an arm beside a box, converted
with one hull per visual and with convex pieces (CoACD, on the link decimated
to 100k faces first).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from harness import machine

BOX = "\n".join(["v 0 -0.5 -0.5", "v 1 -0.5 -0.5", "v 1 0.5 -0.5", "v 0 0.5 -0.5",
                 "v 0 -0.5 0.5", "v 1 -0.5 0.5", "v 1 0.5 0.5", "v 0 0.5 0.5",
                 "f 1 4 3 2", "f 5 6 7 8", "f 1 2 6 5", "f 2 3 7 6", "f 3 4 8 7", "f 4 1 5 8"]) + "\n"

LINK = ('<link name="{name}"><visual><origin xyz="{x} 0 0"/><geometry><mesh filename="textured_objs/{mesh}" '
        'scale="{sx} {sy} {sz}"/></geometry></visual></link>')
JOINT = ('<joint name="joint_{k}" type="revolute"><origin xyz="{x} 0 0"/><axis xyz="0 0 {z}"/>'
         '<parent link="{parent}"/><child link="{child}"/><limit lower="-0.3" upper="0.3" effort="1" velocity="1"/>'
         '</joint>')


def _folder(folder: Path, links: list[str], joints: list[str]) -> Path:
    (folder / "textured_objs").mkdir(parents=True)
    (folder / "textured_objs" / "box.obj").write_text(BOX)
    urdf = '<?xml version="1.0"?>\n<robot name="load">' + "".join(links) + "".join(joints) + "</robot>\n"
    (folder / "mobility.urdf").write_text(urdf)
    (folder / "meta.json").write_text(json.dumps({"model_cat": "Load", "anno_id": folder.name}))
    return folder


def chain(folder: Path, joints: int) -> Path:
    """A snake of ``joints`` + 1 boxes 0.08 m long and 0.02 m across, 0.1 m apart, each hinged 0.01 m before the
    next box, so that no two touch over the whole range."""
    links = [LINK.format(name=f"link_{k}", x=0.01, mesh="box.obj", sx=0.08, sy=0.02, sz=0.02)
             for k in range(joints + 1)]
    hinges = [JOINT.format(k=k, x=0.1, z=(-1) ** k, parent=f"link_{k}", child=f"link_{k + 1}")
              for k in range(joints)]
    return _folder(folder, links, hinges)


def dense(folder: Path, faces: int) -> tuple[Path, int]:
    """A box base and, hinged on it, an arm carrying a sphere of at least ``faces`` faces; returns the folder
    and the sphere's face count."""
    import numpy as np
    import trimesh

    level = 0
    while 20 * 4 ** (level + 1) <= faces:
        level += 1
    sphere = trimesh.creation.icosphere(subdivisions=level, radius=0.05)
    short = faces - len(sphere.faces)
    if short > 0:  # split enough of its faces in four to make up the count
        vertices, split = trimesh.remesh.subdivide(sphere.vertices, sphere.faces, face_index=np.arange(-(-short // 3)))
        sphere = trimesh.Trimesh(vertices, split, process=False)
    links = [LINK.format(name="base", x=0, mesh="box.obj", sx=0.2, sy=0.2, sz=0.1),
             LINK.format(name="lid", x=0.06, mesh="dense.obj", sx=1, sy=1, sz=1)]
    _folder(folder, links, [JOINT.format(k=0, x=0.3, z=1, parent="base", child="lid")])
    sphere.export(folder / "textured_objs" / "dense.obj")
    return folder, len(sphere.faces)


def _timed(command: list[str], log: Path) -> dict:
    """Run ``command`` (its output to ``log``): its exit status, seconds and peak resident memory (MiB)."""
    start = time.perf_counter()
    with log.open("w") as sink:
        child = subprocess.Popen(command, stdout=sink, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(child.pid, 0)
    seconds = time.perf_counter() - start
    rc = os.waitstatus_to_exitcode(status)
    return {"rc": rc, "seconds": round(seconds, 2), "peak_mib": round(usage.ru_maxrss / 1024, 1),
            **({"tail": log.read_text()[-600:]} if rc not in (0, 1) else {})}


def run_case(name: str, folder: Path, undamped: bool = False, pieces: bool = False) -> dict:
    """``convert --collision hull`` then ``validate`` of ``folder``, each in a fresh process; with
    ``undamped``, also ``validate`` of the converted folder with every joint damping set to 0; with
    ``pieces``, also ``convert`` with its default convex pieces (CoACD), and ``validate`` of that."""
    artiaug = str(Path(sys.executable).with_name("artiaug"))
    out = folder.parent / f"{name}-converted"
    converted = _timed([artiaug, "convert", str(folder), str(out), "--collision", "hull"],
                       folder.parent / f"{name}-convert.log")
    validated = _timed([artiaug, "validate", str(out), "--report", str(folder.parent / f"{name}.json")],
                       folder.parent / f"{name}-validate.log")
    result = {"case": name, "convert": converted, "validate": validated}
    if pieces:
        cut = folder.parent / f"{name}-pieces"
        result["convert_pieces"] = _timed([artiaug, "convert", str(folder), str(cut)],
                                          folder.parent / f"{name}-convert-pieces.log")
        result["validate_pieces"] = _timed([artiaug, "validate", str(cut)], folder.parent / f"{name}-pieces.log")
    if undamped:
        bare = folder.parent / f"{name}-undamped"
        shutil.copytree(out, bare)
        urdf = bare / "mobility.urdf"
        urdf.write_text(re.sub(r'<dynamics damping="[^"]*"', '<dynamics damping="0"', urdf.read_text()))
        result["validate_undamped"] = _timed([artiaug, "validate", str(bare)], folder.parent / f"{name}-bare.log")
    return result


def main() -> None:
    cli = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    cli.add_argument("--out", type=Path, required=True, help="JSON file to write")
    cli.add_argument("--chains", default="10,40,200", help="joint counts of the chains")
    cli.add_argument("--faces", type=int, default=2_000_000, help="faces of the dense mesh (0: none)")
    args = cli.parse_args()
    results = []
    with tempfile.TemporaryDirectory(prefix="artiaug-load-") as tmp:
        for joints in (int(j) for j in args.chains.split(",") if j):
            results.append({"joints": joints, **run_case(f"chain-{joints}", chain(Path(tmp) / f"chain-{joints}",
                                                                                  joints), undamped=True)})
        if args.faces:
            folder, faces = dense(Path(tmp) / "dense", args.faces)
            results.append({"faces": faces, **run_case("dense", folder, pieces=True)})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"benchmark": __doc__.splitlines()[0], "machine": machine(), "cases": results},
                                   indent=2) + "\n")


if __name__ == "__main__":
    main()
