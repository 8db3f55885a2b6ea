from pathlib import Path

import numpy as np
import pytest

from artiaug.errors import MeshError
from artiaug.io.obj import read_obj, write_obj
from tests.conftest import write_hinge


def test_read_obj_triangulates_and_keeps_uvs_and_materials(tmp_path: Path):
    folder = write_hinge(tmp_path / "o")
    mesh = read_obj(folder / "textured_objs" / "box.obj", folder)
    assert mesh.vertices.shape == (8, 3)
    assert mesh.faces.shape == (12, 3)
    assert [m.name for m in mesh.materials] == ["paint", "raw"]
    assert (mesh.face_materials[:6] == 0).all() and (mesh.face_materials[6:] == 1).all()
    assert (mesh.face_uvs[:6] >= 0).all() and (mesh.face_uvs[6:] == -1).all()
    assert mesh.materials[0].textures[0][1] == (folder / "images" / "tex.png").resolve()


def test_obj_round_trip_keeps_topology_uvs_and_materials(tmp_path: Path):
    folder = write_hinge(tmp_path / "o")
    mesh = read_obj(folder / "textured_objs" / "box.obj", folder)
    out = tmp_path / "out"
    out.mkdir()
    tex = mesh.materials[0].textures[0][1]
    write_obj(mesh, out / "m.obj", mtl_name="m.mtl", texture_names={tex: "tex.png"})
    (out / "tex.png").write_bytes(tex.read_bytes())
    again = read_obj(out / "m.obj", out)
    assert np.array_equal(again.faces, mesh.faces)
    assert np.allclose(again.vertices, mesh.vertices)
    assert [m.name for m in again.materials] == ["paint", "raw"]
    assert np.array_equal(again.face_materials, mesh.face_materials)
    # faces without UVs got a placeholder so simulators keep the others
    assert (again.face_uvs >= 0).all()
    assert np.allclose(again.uvs[again.face_uvs[:6]], mesh.uvs[mesh.face_uvs[:6]])
    assert "map_Kd tex.png" in (out / "m.mtl").read_text()


def test_negative_indices(tmp_path: Path):
    p = tmp_path / "n.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf -4 -3 -2\nf -4 -2 -1\n")
    mesh = read_obj(p, tmp_path)
    assert mesh.faces.tolist() == [[0, 1, 2], [0, 2, 3]]


def test_negative_indices_count_back_from_their_own_line_and_tabs_separate(tmp_path: Path):
    path = tmp_path / "two.obj"
    path.write_text("v\t0 0 0\nv 1 0 0\nv 0 1 0\nf\t-3 -2 -1\nv 0 0 1\nv 1 0 1\nv 0 1 1\nf -3 -2 -1\n")
    mesh = read_obj(path, tmp_path)
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [3, 4, 5]])
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n")  # 0 is no OBJ index
    with pytest.raises(MeshError, match="does not exist"):
        read_obj(path, tmp_path)



def test_triangles_read_as_one_block_and_other_faces_one_by_one_keep_the_file_order(tmp_path: Path):
    path = tmp_path / "mixed.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 0 1\nvn 0 0 1\nusemtl a\n"
                    "f 1/1/1 2/2/1 3/3/1\n"            # a triangle like the first: the block
                    "f 1/1/1 3/3/1 4/1/1 2/2/1\n"      # a quad: one by one, two triangles
                    "usemtl b\nf -4/-3/-1 -2/-1/-1 -1/-2/-1\n"  # counting back: one by one
                    "f 2/2/1  3/3/1\t4/1/1\n")         # the block again, any whitespace between corners
    mesh = read_obj(path, tmp_path)
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3], [0, 3, 1], [0, 2, 3], [1, 2, 3]])
    np.testing.assert_array_equal(mesh.face_uvs, [[0, 1, 2], [0, 2, 0], [0, 0, 1], [0, 2, 1], [1, 2, 0]])
    np.testing.assert_array_equal(mesh.face_normals, np.zeros((5, 3)))
    np.testing.assert_array_equal(mesh.face_materials, [0, 0, 0, 1, 1])


@pytest.mark.parametrize(("faces", "message"), [
    ("f 1/1 2/1 3/1\nf 1/1 2/0 3/1\n", "texture coordinate 0, which does not exist"),
    ("f 1/1 2/1 3/1\nf 1/1 2/1 3/2\n", "texture coordinate 2, which does not exist"),
    ("f 1/1 2/1 3/1\nf /1 2/1 3/1\n", "no vertex index"),
    ("f 1 2 3\nf 1 2\n", "at least three vertices"),
])
def test_a_bad_face_index_is_refused_in_a_block_or_alone(tmp_path: Path, faces: str, message: str):
    path = tmp_path / "bad.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\n" + faces)
    with pytest.raises(MeshError, match=message):
        read_obj(path, tmp_path)


def test_a_texture_name_with_spaces_or_options_is_found_and_one_that_is_not_an_image_dropped(tmp_path: Path,
                                                                                                caplog):
    from PIL import Image

    Image.new("RGB", (4, 4)).save(tmp_path / "my texture.png")
    (tmp_path / "fake.png").write_text("not an image")
    (tmp_path / "m.mtl").write_text("newmtl a\nmap_Kd -s 1 1 1 my texture.png\nnewmtl b\nmap_Kd fake.png\n")
    (tmp_path / "m.obj").write_text("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl a\nf 1 2 3\nusemtl b\nf 1 3 2\n")
    mesh = read_obj(tmp_path / "m.obj", tmp_path)
    textures = {m.name: [p.name for _, p in m.textures] for m in mesh.materials}
    assert textures == {"a": ["my texture.png"], "b": []}
    assert "not an image" in caplog.text
