from pathlib import Path

import numpy as np
import pytest

from artiaug.io.dataset import load_object
from artiaug.io.urdf import read_urdf
from artiaug.stages.convert import convert
from artiaug.transforms import apply
from tests.conftest import assert_same_shape_and_joints


def test_visuals_are_placed_in_object_frame_at_rest(hinge_dir: Path):
    asset = load_object(hinge_dir)
    assert asset.root == "base"
    assert asset.category == "Box"
    assert asset.links["lid"].label == "lid" and asset.links["lid"].motion == "hinge"
    # body: fixed joint rotates +90 deg about x, scale 0.1: box corner (1,1,1) -> (0.1, -0.1, 0.1)
    body = asset.links["body"].visuals[0].mesh.vertices
    assert np.allclose(body.max(0), [0.1, 0.0, 0.1]) and np.allclose(body.min(0), [0.0, -0.1, 0.0])
    # lid: a slab on top of the body (body-frame y 0.101..0.121 is object-frame z)
    lid = asset.links["lid"].visuals[0].mesh.vertices
    assert np.allclose(lid.min(0), [0.0, -0.1, 0.101]) and np.allclose(lid.max(0), [0.1, 0.0, 0.121])


def test_forward_kinematics_moves_the_child(hinge_dir: Path):
    asset = load_object(hinge_dir)
    frames = asset.link_transforms({"hinge": -np.pi / 2})
    rest = asset.link_transforms()
    assert np.allclose(frames["body"], rest["body"])
    assert not np.allclose(frames["lid"], rest["lid"])
    # the pivot point stays put
    pivot_local = np.array([[0.0, 0.0, 0.0]])
    assert np.allclose(apply(frames["lid"], pivot_local), apply(rest["lid"], pivot_local))


def test_convert_round_trip_preserves_geometry_and_joints(hinge_dir: Path, tmp_path: Path):
    source = load_object(hinge_dir)
    out = convert(hinge_dir, tmp_path / "out")
    assert_same_shape_and_joints(source, read_urdf(out / "mobility.urdf"))
    # textures travel with the asset and stay referenced
    mtl = (out / "textured_objs" / "body-visual-0.mtl").read_text()
    assert "map_Kd ../images/tex.png" in mtl and (out / "images" / "tex.png").is_file()
    urdf = (out / "mobility.urdf").read_text()
    assert 'discardvisual="false"' in urdf and urdf.count("<inertial>") == 3


def test_every_link_gets_a_positive_definite_inertial(hinge_dir: Path, tmp_path: Path):
    from lxml import etree

    out = convert(hinge_dir, tmp_path / "out")
    robot = etree.parse(str(out / "mobility.urdf")).getroot()
    for link in robot.findall("link"):
        i = link.find("inertial/inertia")
        m = np.array([[float(i.get("ixx")), float(i.get("ixy")), float(i.get("ixz"))],
                      [float(i.get("ixy")), float(i.get("iyy")), float(i.get("iyz"))],
                      [float(i.get("ixz")), float(i.get("iyz")), float(i.get("izz"))]])
        assert float(link.find("inertial/mass").get("value")) > 0
        assert np.linalg.eigvalsh(m).min() > 0


def test_convert_refuses_to_overwrite_without_force(hinge_dir: Path, tmp_path: Path):
    from artiaug.errors import ExportError

    out = convert(hinge_dir, tmp_path / "out")
    with pytest.raises(ExportError, match="--force"):
        convert(hinge_dir, out)
    convert(hinge_dir, out, force=True)
    assert (out / "mobility.urdf").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hinge", "out"]
