"""Integration on the shared PartNet-Mobility sample: every object ingests, converts, loads and articulates."""

from pathlib import Path

import pytest

from artiaug.io.dataset import find_objects, load_object
from artiaug.io.urdf import read_urdf
from artiaug.pipeline import convert, ingest, validate
from artiaug.validate import ValidateConfig
from tests.conftest import assert_same_shape_and_joints


@pytest.fixture(scope="module")
def converted(shared_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Path]]:
    out = tmp_path_factory.mktemp("converted")
    folders, skipped = find_objects(shared_dataset, None)
    assert not skipped
    return {f.name: (f, convert(f, out / f.name)) for f in folders}


def test_every_shared_object_ingests_by_category(shared_dataset: Path, tmp_path: Path):
    expected = {"Scissors": 4, "Laptop": 20, "Bucket": 12, "StorageFurniture": 5, "Refrigerator": 7, "Faucet": 6,
                "Microwave": 4, "TrashCan": 2, "Oven": 1}
    for category, count in expected.items():
        summary = ingest(shared_dataset, category, tmp_path / category)
        assert len(summary.objects) == count and not summary.skipped
        assert sum(len(g.members) for g in summary.groups) == count
    scissors = ingest(shared_dataset, "Scissors", tmp_path / "s")
    [group] = scissors.groups
    assert group.signature == "(revolute())" and group.part_keys == ["/", "/revolute:leg"]


def test_convert_preserves_geometry_and_joints(converted: dict[str, tuple[Path, Path]]):
    assert len(converted) == 61
    for source, out in converted.values():
        assert_same_shape_and_joints(load_object(source), read_urdf(out / "mobility.urdf"))


def test_converted_textures_are_copied_and_referenced(converted: dict[str, tuple[Path, Path]]):
    _, out = converted["10449"]
    mtls = [p.read_text() for p in (out / "textured_objs").glob("*.mtl")]
    references = {line.split()[-1] for text in mtls for line in text.splitlines() if line.startswith("map_Kd")}
    assert references, "10449 is textured"
    for ref in references:
        assert (out / "textured_objs" / ref).resolve().is_file()


def test_every_converted_object_loads_and_articulates(converted: dict[str, tuple[Path, Path]]):
    reports = validate([out for _, out in converted.values()], ValidateConfig(steps=16))
    for r in reports:
        for name in ("load_mujoco", "load_pybullet", "dynamics"):
            check = r.check(name)
            assert check is not None and check.passed, f"{r.path}: {name}: {check and check.detail}"
    passed = sum(r.passed for r in reports)
    assert passed >= 45, f"only {passed}/61 pass the sweep with hull collision"
