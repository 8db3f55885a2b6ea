"""Signatures, grouping and part matching."""

from pathlib import Path

import numpy as np

from artiaug.asset import Asset, Joint, Link, SurfaceMesh, Visual
from artiaug.ingest import build_groups, match_parts, parts, signature
from artiaug.io.dataset import load_object
from artiaug.transforms import translation
from tests.conftest import HINGE_URDF, write_hinge

HELPER = HINGE_URDF.replace(
    '<link name="lid">',
    '<link name="lid_helper"/>\n  <link name="lid">',
).replace(
    '<joint name="hinge" type="revolute">',
    '<joint name="slide" type="prismatic"><parent link="body"/><child link="lid_helper"/><axis xyz="1 0 0"/>'
    '<limit lower="0" upper="0.05"/></joint>\n  <joint name="hinge" type="revolute">',
).replace('<parent link="body"/><child link="lid"/>', '<parent link="lid_helper"/><child link="lid"/>')


def _box(centre: np.ndarray) -> SurfaceMesh:
    import trimesh

    tm = trimesh.creation.box(extents=[0.1, 0.1, 0.1], transform=translation(centre))
    return SurfaceMesh(tm.vertices, tm.faces)


def _cabinet(drawers: list[float], labels: list[str]) -> Asset:
    links = {"base": Link("base", [Visual("body", _box(np.array([0.0, 0, 0.5])))])}
    joints = []
    for k, (z, label) in enumerate(zip(drawers, labels, strict=True)):
        links[f"d{k}"] = Link(f"d{k}", [Visual("drawer", _box(np.array([0.0, 0, z])))], label=label)
        joints.append(Joint(f"j{k}", "prismatic", "base", f"d{k}", np.eye(4), lower=0, upper=0.3))
    return Asset("cab", links, joints)


def test_helper_link_makes_a_two_joint_chain(tmp_path: Path):
    asset = load_object(write_hinge(tmp_path / "h", HELPER))
    assert [j.type for j in asset.movable_joints()] == ["prismatic", "revolute"]
    assert signature(asset) == "(prismatic(revolute()))"
    tree = parts(asset)
    assert [p.top for p in tree] == ["base", "lid_helper", "lid"]
    assert tree[0].links == ["base", "body"]


def test_look_alike_siblings_are_matched_by_position():
    a = _cabinet([0.2, 0.5, 0.8], ["drawer"] * 3)
    b = _cabinet([0.85, 0.15, 0.45], ["drawer"] * 3)  # listed in another order
    mapping = match_parts(a, b)
    tree_b = parts(b)
    assert [tree_b[mapping[k]].top for k in (1, 2, 3)] == ["d1", "d2", "d0"]


def test_labels_win_over_position():
    a = _cabinet([0.2, 0.8], ["drawer", "door"])
    b = _cabinet([0.2, 0.8], ["door", "drawer"])
    tree_b = parts(b)
    mapping = match_parts(a, b)
    assert tree_b[mapping[1]].label == "drawer" and tree_b[mapping[2]].label == "door"


def test_groups_on_shared_refrigerators(shared_dataset: Path):
    from artiaug.io.dataset import find_objects

    folders, _ = find_objects(shared_dataset, "Refrigerator")
    groups = build_groups([load_object(f) for f in folders])
    assert sorted(len(g.members) for g in groups) == [2, 5]
    two_doors = next(g for g in groups if len(g.members) == 2)
    assert two_doors.part_keys == ["/", "/revolute:door", "/revolute:door"]
    for tops in two_doors.matches.values():
        assert len(set(tops)) == 3
