"""A corpus of broken inputs: each must give an ArtiaugError naming file, element and fix, and write nothing."""

from pathlib import Path

import pytest

from artiaug.asset import Asset, Joint, Link
from artiaug.errors import ArtiaugError, DatasetError, MeshError, UrdfError
from artiaug.ingest import build_groups
from artiaug.stages.convert import convert
from artiaug.stages.ingest import ingest
from tests.conftest import HINGE_URDF, write_hinge

MESH = '<mesh filename="textured_objs/box.obj" scale="0.1 0.1 0.1"/>'

CASES = {
    "malformed_xml": (HINGE_URDF.replace("</robot>", ""), UrdfError, "malformed XML", "line"),
    "xml_entity": ('<?xml version="1.0"?>\n<!DOCTYPE robot [<!ENTITY x SYSTEM "file:///etc/passwd">]>\n'
                   + HINGE_URDF.split("\n", 1)[1].replace('name="hinge"', 'name="&x;"', 1),
                   UrdfError, "DOCTYPE", "<!DOCTYPE>"),
    "external_dtd": ('<?xml version="1.0"?>\n<!DOCTYPE robot SYSTEM "http://example.invalid/robot.dtd">\n'
                     + HINGE_URDF.split("\n", 1)[1], UrdfError, "DOCTYPE", "<!DOCTYPE>"),
    "mesh_escapes_folder": (HINGE_URDF.replace(MESH, '<mesh filename="../../x.obj"/>', 1), MeshError,
                            "leaves the object folder", "link 'body' <visual> 0"),
    "mesh_absolute": (HINGE_URDF.replace(MESH, '<mesh filename="/etc/x.obj"/>', 1), MeshError, "absolute path",
                      "link 'body' <visual> 0"),
    "mesh_missing": (HINGE_URDF.replace(MESH, '<mesh filename="textured_objs/none.obj"/>', 1), MeshError,
                     "does not exist", "link 'body' <visual> 0"),
    "unknown_link": (HINGE_URDF.replace('<child link="lid"/>', '<child link="nolink"/>'), UrdfError,
                     "'nolink' is not defined", "joint 'hinge'"),
    "two_parents": (HINGE_URDF.replace("</robot>", '<joint name="extra" type="fixed"><parent link="base"/>'
                                                   '<child link="lid"/></joint></robot>'), UrdfError,
                    "two parents", "joint 'extra'"),
    "cycle": (HINGE_URDF.replace('<joint name="fix" type="fixed"><parent link="base"/><child link="body"/>',
                                 '<joint name="fix" type="fixed"><parent link="lid"/><child link="body"/>')
              .replace('<link name="base"/>', ""), UrdfError, "cycle", "<robot>"),
    "lower_above_upper": (HINGE_URDF.replace('lower="-1.5" upper="0"', 'lower="1" upper="0"'), UrdfError,
                          "above upper", "joint 'hinge' <limit>"),
    "nan_origin": (HINGE_URDF.replace('<origin xyz="0.1 0.1 0"/>', '<origin xyz="nan 0.1 0"/>'), UrdfError,
                   "NaN", "joint 'hinge' <origin xyz>"),
    "unknown_joint_type": (HINGE_URDF.replace('type="revolute"', 'type="planar"'), UrdfError, "not supported",
                           "joint 'hinge'"),
}


def _assert_clear(exc: ArtiaugError, folder: Path, needle: str, element: str) -> None:
    text = str(exc)
    assert needle in text
    assert element in text, text
    assert exc.fix, "the message must say what to do"
    assert exc.path is not None and str(folder) in str(exc.path.resolve())


@pytest.mark.parametrize("case", sorted(CASES))
def test_broken_urdf(case: str, tmp_path: Path):
    urdf, kind, needle, element = CASES[case]
    folder = write_hinge(tmp_path / "obj", urdf)
    out = tmp_path / "out"
    with pytest.raises(kind) as info:
        convert(folder, out)
    _assert_clear(info.value, folder.resolve(), needle, element)
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["obj"], "nothing half-written beside the output"
    assert "root:" not in str(info.value)  # the entity was not expanded into the message


@pytest.mark.parametrize(("content", "needle"), [("", "no vertices or no faces"),
                                                 ("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n", "NaN"),
                                                 ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "does not exist")])
def test_broken_obj(content: str, needle: str, tmp_path: Path):
    folder = write_hinge(tmp_path / "obj")
    (folder / "textured_objs" / "box.obj").write_text(content)
    out = tmp_path / "out"
    with pytest.raises(MeshError) as info:
        convert(folder, out)
    assert needle in str(info.value)
    assert "box.obj" in str(info.value) and info.value.fix
    assert not out.exists()


def test_category_with_no_objects(tmp_path: Path):
    write_hinge(tmp_path / "data" / "1")
    with pytest.raises(DatasetError) as info:
        ingest(tmp_path / "data", "Scissors", tmp_path / "work")
    assert "Scissors" in str(info.value) and "model_cat" in str(info.value)
    assert not (tmp_path / "work").exists()


def test_single_object_of_another_category(tmp_path: Path):
    folder = write_hinge(tmp_path / "1")
    with pytest.raises(DatasetError, match="not a 'Scissors'"):
        ingest(folder, "Scissors", tmp_path / "work")


def test_broken_object_is_skipped_with_reason(tmp_path: Path):
    write_hinge(tmp_path / "data" / "1")
    write_hinge(tmp_path / "data" / "2", HINGE_URDF.replace("</robot>", ""))
    summary = ingest(tmp_path / "data", "Box", tmp_path / "work")
    assert [o.object_id for o in summary.objects] == ["1"]
    assert len(summary.skipped) == 1 and "malformed XML" in summary.skipped[0].reason
    assert (tmp_path / "work" / "ingest.json").is_file()


def test_mixed_kinematic_structures_are_grouped_not_crashed_on(tmp_path: Path):
    write_hinge(tmp_path / "data" / "1")
    write_hinge(tmp_path / "data" / "2", HINGE_URDF.replace('type="revolute"', 'type="prismatic"')
                .replace('<axis xyz="0 1 0"/>', '<axis xyz="1 0 0"/>').replace('lower="-1.5"', 'lower="-0.05"'))
    write_hinge(tmp_path / "data" / "3")
    summary = ingest(tmp_path / "data", "Box", tmp_path / "work")
    assert sorted(len(g.members) for g in summary.groups) == [1, 2]
    assert {g.signature for g in summary.groups} == {"(revolute())", "(prismatic())"}


def test_assets_with_different_structures_cannot_be_matched():
    import numpy as np

    a = Asset("a", {"r": Link("r"), "c": Link("c")}, [Joint("j", "revolute", "r", "c", np.eye(4), lower=-1)])
    b = Asset("b", {"r": Link("r"), "c": Link("c")}, [Joint("j", "prismatic", "r", "c", np.eye(4), lower=-1)])
    assert len(build_groups([a, b])) == 2
