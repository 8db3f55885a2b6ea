"""Shared fixtures: the shared PartNet-Mobility sample (skipped when absent) and tiny inline objects."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from artiaug.asset import Asset
from artiaug.io.export import part_name
from artiaug.simready import Hull, SimReadyConfig, back_sheet_offset, convex_hull, needs_back_sheet

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATASET = Path(os.environ.get("ARTIAUG_SHARED_DATASET", ROOT.parent / "shared" / "partnet_mobility" / "dataset"))

BOX_OBJ = """mtllib box.mtl
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 0 0 1
v 1 0 1
v 1 1 1
v 0 1 1
vt 0 0
vt 1 0
vt 1 1
vt 0 1
usemtl paint
f 1/1 4/4 3/3 2/2
f 5/1 6/2 7/3 8/4
f 1/1 2/2 6/3 5/4
usemtl raw
f 2 3 7 6
f 3 4 8 7
f 4 1 5 8
"""

BOX_MTL = """newmtl paint
Kd 0.8 0.2 0.2
map_Kd ../images/tex.png
newmtl raw
Kd 0.5 0.5 0.5
"""

HINGE_URDF = """<?xml version="1.0"?>
<robot name="hinge">
  <link name="base"/>
  <link name="body">
    <visual name="frame-1"><origin xyz="0 0 0"/><geometry><mesh filename="textured_objs/box.obj" scale="0.1 0.1 0.1"/></geometry></visual>
  </link>
  <link name="lid">
    <visual name="lid-2"><origin xyz="-0.1 0.001 0"/><geometry><mesh filename="textured_objs/box.obj" scale="0.1 0.02 0.1"/></geometry></visual>
  </link>
  <joint name="fix" type="fixed"><parent link="base"/><child link="body"/><origin rpy="1.5707963267948966 0 0"/></joint>
  <joint name="hinge" type="revolute">
    <origin xyz="0.1 0.1 0"/><axis xyz="0 0 1"/><parent link="body"/><child link="lid"/>
    <limit lower="-1.5" upper="0" effort="1" velocity="1"/>
  </joint>
</robot>
"""


def one_piece_per_visual(asset: Asset) -> tuple[list[Hull], list[str]]:
    """The convex hull of every visual of ``asset`` as a piece, and the link each belongs to."""
    pieces, owner = [], []
    for name, link in asset.links.items():
        for visual in link.visuals:
            pieces.append(convex_hull(visual.mesh.vertices, 1e-3))
            owner.append(name)
    return pieces, owner


def write_hinge(folder: Path, urdf: str = HINGE_URDF) -> Path:
    """A two-box hinge object in PartNet-Mobility layout, textured; returns the folder."""
    from PIL import Image

    (folder / "textured_objs").mkdir(parents=True, exist_ok=True)
    (folder / "images").mkdir(exist_ok=True)
    (folder / "textured_objs" / "box.obj").write_text(BOX_OBJ)
    (folder / "textured_objs" / "box.mtl").write_text(BOX_MTL)
    Image.new("RGB", (4, 4), (200, 40, 40)).save(folder / "images" / "tex.png")
    (folder / "mobility.urdf").write_text(urdf)
    (folder / "meta.json").write_text('{"model_cat": "Box", "anno_id": "1"}')
    (folder / "semantics.txt").write_text("body free base_body\nlid hinge lid\n")
    return folder


def assert_same_shape_and_joints(original: Asset, again: Asset) -> None:
    """``again`` (read back from an export) keeps every visual vertex within 1e-6 of the diagonal,
    every face where it was (the back faces of a flat double-sided visual excepted, which sit the
    back sheet's offset behind: see :func:`artiaug.simready.with_back_sheet`), every part name, and
    every joint of ``original``."""
    label = original.object_id or original.name
    diag = original.bbox_diagonal()
    config = SimReadyConfig()
    for name, link in original.links.items():
        for v0, v1 in zip(link.visuals, again.links[name].visuals, strict=True):
            n, f = len(v0.mesh.vertices), len(v0.mesh.faces)
            error = np.abs(v1.mesh.vertices[:n] - v0.mesh.vertices).max()
            assert error <= 1e-6 * diag, f"{label} {name}: vertex moved by {error}"
            assert part_name(v1.name) == v0.name
            moved = np.abs(v1.mesh.vertices[v1.mesh.faces[:f]] - v0.mesh.vertices[v0.mesh.faces]).max(axis=(1, 2))
            if moved.max(initial=0.0) > 1e-6 * diag:
                offset = back_sheet_offset(v0.mesh, diag, config)
                assert needs_back_sheet(v0.mesh, 1e-9 * diag), f"{label} {name}: a face moved on a visual with volume"
                assert moved.max() <= 1.001 * offset, f"{label} {name}: a face moved by {moved.max()}"
    for j0 in original.joints:
        j1 = again.joint(j0.name)
        assert (j1.type, j1.parent, j1.child) == (j0.type, j0.parent, j0.child)
        assert np.allclose(j1.origin, j0.origin, atol=1e-12), f"{label} {j0.name}"
        assert (j1.lower, j1.upper) == (j0.lower, j0.upper)
        if j0.movable:
            assert np.allclose(j1.axis, j0.axis)


@pytest.fixture
def hinge_dir(tmp_path: Path) -> Path:
    return write_hinge(tmp_path / "hinge")


@pytest.fixture(scope="session")
def shared_dataset() -> Path:
    if not SHARED_DATASET.is_dir():
        pytest.skip(f"shared PartNet-Mobility sample not found at {SHARED_DATASET} "
                    "(set ARTIAUG_SHARED_DATASET to its dataset/ folder)")
    return SHARED_DATASET


@pytest.fixture(scope="session", autouse=True)
def piece_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Every test session decomposes into its own empty cache, never the user's."""
    path = tmp_path_factory.mktemp("piece-cache")
    os.environ["ARTIAUG_CACHE"] = str(path)
    return path
