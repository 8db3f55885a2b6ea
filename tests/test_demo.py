from pathlib import Path

import numpy as np
import pytest

from artiaug.demo import DEMO_CATEGORIES
from artiaug.io.dataset import find_objects, load_object
from artiaug.stages.convert import validate
from artiaug.stages.ingest import demo_data


@pytest.mark.parametrize("category", sorted(DEMO_CATEGORIES))
def test_demo_objects_are_partnet_layout_and_pass_validate(category: str, tmp_path: Path):
    folders = demo_data(tmp_path / category, category, count=3, seed=1)
    found, _ = find_objects(tmp_path / category, category)
    assert sorted(found) == sorted(f.resolve() for f in folders)
    for folder in folders:
        for name in ("mobility.urdf", "meta.json", "semantics.txt"):
            assert (folder / name).is_file()
        assert list((folder / "textured_objs").glob("*.mtl")) and list((folder / "images").glob("*.png"))
        asset = load_object(folder)
        assert asset.category == category
        assert all(v.mesh.materials[0].textures for link in asset.links.values() for v in link.visuals)
    reports = validate(folders)
    assert all(r.passed for r in reports), [r.summary() for r in reports]


def test_demo_objects_vary_and_are_deterministic(tmp_path: Path):
    a = demo_data(tmp_path / "a", "Scissors", count=3, seed=7)
    b = demo_data(tmp_path / "b", "Scissors", count=3, seed=7)
    sizes = [load_object(f).bbox_diagonal() for f in a]
    assert len(set(np.round(sizes, 6))) == 3
    for fa, fb in zip(a, b, strict=True):
        assert (fa / "mobility.urdf").read_text() == (fb / "mobility.urdf").read_text()


def test_demo_eyeglasses_have_two_revolute_legs(tmp_path: Path):
    [folder] = demo_data(tmp_path, "Eyeglasses", count=1)
    asset = load_object(folder)
    assert [j.type for j in asset.movable_joints()] == ["revolute", "revolute"]


def test_demo_cabinet_drawers_are_prismatic(tmp_path: Path):
    [folder] = demo_data(tmp_path, "StorageFurniture", count=1)
    assert {j.type for j in load_object(folder).movable_joints()} == {"prismatic"}
