"""Convex pieces (CoACD, refitted), their cache and artefacts, and correspondence by transfer."""

import re
from pathlib import Path

import numpy as np
import pytest
import trimesh

from artiaug.decompose.convex import (
    DecomposeConfig,
    LinkMesh,
    cache_key,
    clip_triangles,
    convex_parts,
    decimated,
    decompose_mesh,
    fidelity,
    link_mesh,
    outer_mask,
    plane_equations,
    refit_points,
    sample_outer_surface,
    sample_surface,
)
from artiaug.decompose.correspond import Box, best_mirror, majority, own_piece, part_label, transfer
from artiaug.demo import make_demo_asset
from artiaug.demo.texture import write_texture
from artiaug.ingest import Group, parts
from artiaug.io.dataset import load_object
from artiaug.io.pieces import (
    ObjectPieces,
    PairCorrespondence,
    read_correspondence,
    read_object_pieces,
    write_correspondence,
    write_object_pieces,
)
from artiaug.io.workfolder import read_json
from artiaug.simready import Hull
from artiaug.stages.convert import body_links, convert
from artiaug.stages.decompose import _pose, link_pieces
from artiaug.stages.sync import member_limits
from artiaug.validate.run import geom_contacts, load_mujoco, movable_joints, validate_asset

# A U in the xy plane (bar along x at the bottom, prongs up to y = 0.2, 4 cm deep in z),
# and a 6 cm box sliding down the U's opening along -y: its bottom face is at y = 0.14 - q.
U_OPENING_FLOOR = 0.04
BOX_BOTTOM_AT_REST = 0.14


def _box(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> trimesh.Trimesh:
    return trimesh.creation.box(bounds=np.array([lo, hi]))


def _write_obj(mesh: trimesh.Trimesh, path: Path) -> None:
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    path.write_text("\n".join(lines) + "\n")


def write_u_and_box(folder: Path, bottom: float = BOX_BOTTOM_AT_REST, travel: float = 0.13) -> Path:
    """The U is one visual mesh (three overlapping boxes, as PartNet-Mobility meshes often are).

    The box's bottom face is at y = ``bottom`` at rest, and it slides ``travel`` metres down.
    """
    (folder / "textured_objs").mkdir(parents=True)
    u = trimesh.util.concatenate([_box((-0.1, 0.0, -0.02), (0.1, U_OPENING_FLOOR, 0.02)),
                                  _box((-0.1, 0.0, -0.02), (-0.08, 0.2, 0.02)),
                                  _box((0.08, 0.0, -0.02), (0.1, 0.2, 0.02))])
    _write_obj(u, folder / "textured_objs" / "u.obj")
    _write_obj(_box((-0.03, bottom, -0.015), (0.03, bottom + 0.06, 0.015)),
               folder / "textured_objs" / "box.obj")
    (folder / "mobility.urdf").write_text("""<?xml version="1.0"?>
<robot name="u_and_box">
  <link name="base"/>
  <link name="u"><visual name="frame-1"><geometry><mesh filename="textured_objs/u.obj"/></geometry></visual></link>
  <link name="slider">
    <visual name="block-2"><geometry><mesh filename="textured_objs/box.obj"/></geometry></visual>
  </link>
  <joint name="fix" type="fixed"><parent link="base"/><child link="u"/></joint>
  <joint name="slide" type="prismatic"><parent link="u"/><child link="slider"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="{travel}" effort="1" velocity="1"/></joint>
</robot>
""".replace("{travel}", f"{travel:g}"))
    (folder / "meta.json").write_text('{"model_cat": "Test", "anno_id": "u"}')
    return folder


def _contact_depths(folder: Path, values: np.ndarray) -> np.ndarray:
    """Deepest contact between the U and the box at each slider value, metres (0: no contact)."""
    import mujoco

    model = load_mujoco(folder / "mobility.urdf")
    data = mujoco.MjData(model)
    [joint] = movable_joints(model)
    out = []
    for q in values:
        qpos = model.qpos0.copy()
        qpos[joint.qpos] = q
        out.append(max((c.depth for c in geom_contacts(model, data, qpos).values()), default=0.0))
    return np.array(out)


def test_pieces_see_the_u_opening_where_the_hull_does_not(tmp_path: Path):
    folder = write_u_and_box(tmp_path / "u")
    values = np.linspace(0.0, 0.13, 27)
    hull = _contact_depths(convert(folder, tmp_path / "hull", collision="hull"), values)
    pieces = _contact_depths(convert(folder, tmp_path / "pieces", collision="pieces"), values)
    assert (hull > 0).all(), "the U's convex hull fills its opening"
    bottom = BOX_BOTTOM_AT_REST - values
    # CoACD may leave a concavity of up to threshold x size filled (here a few mm above the floor)
    apart, touching = bottom > U_OPENING_FLOOR + 0.01, bottom < U_OPENING_FLOOR - 0.001
    assert apart.sum() >= 15 and touching.sum() >= 5
    assert (pieces[apart] == 0).all(), f"contact where the meshes are apart: {pieces[apart]}"
    expected = U_OPENING_FLOOR - bottom[touching]
    assert (pieces[touching] >= expected - 0.001).all(), f"too shallow: {pieces[touching]} vs {expected}"
    assert (pieces[touching] <= expected + 0.05 * 0.2).all(), f"too deep: {pieces[touching]} vs {expected}"
    assert (np.diff(pieces[touching]) > 0).all()


def test_convert_decomposes_colliding_links_again_finer(tmp_path: Path):
    # the box starts above the prongs and stops 1 cm above the floor
    folder = write_u_and_box(tmp_path / "u", bottom=0.21, travel=0.16)
    one_piece = DecomposeConfig(max_convex_hull=1)  # the U as one hull, which fills its opening
    coarse = convert(folder, tmp_path / "coarse", decompose_config=one_piece, refine=None)
    report = validate_asset(coarse)
    assert not report.passed and report.failures, "one hull per link: the box runs into the U's hull"
    refined = convert(folder, tmp_path / "refined", decompose_config=one_piece, refine=DecomposeConfig())
    assert validate_asset(refined).passed
    record = read_json(refined / "meta.json")["artiaug"]["refined"]
    assert record["links"] == ["slider", "u"] and record["failures"], "both links of the failing pair"


def test_body_links_follow_fixed_joints(tmp_path: Path):
    asset = load_object(write_u_and_box(tmp_path / "u"))
    assert body_links(asset, "world") == ["base", "u"]
    assert body_links(asset, "slider") == ["slider"]


def test_clipping_a_large_triangle_to_a_box_gives_the_cross_section():
    cube = trimesh.creation.box(extents=(2, 2, 2))
    planes = plane_equations(Hull(np.asarray(cube.vertices), np.asarray(cube.faces)))
    big = np.array([[[-10.0, -10, 0], [10, -10, 0], [0, 10, 0]]])
    corners = np.unique(np.round(clip_triangles(big, planes), 9), axis=0)
    np.testing.assert_allclose(corners, [[-1, -1, 0], [-1, 1, 0], [1, -1, 0], [1, 1, 0]], atol=1e-12)
    inside = np.array([[[0.0, 0, 0], [0.5, 0, 0], [0, 0.5, 0.5]]])
    np.testing.assert_array_equal(clip_triangles(inside, planes), inside[0])
    assert len(clip_triangles(big + np.array([0, 0, 5]), planes)) == 0
    # one corner cut off: the triangle becomes a quadrilateral
    corner = np.array([[[0.0, 0, 0], [1.5, 0, 0], [0, 0.5, 0]]])
    assert len(clip_triangles(corner, planes)) == 4


def test_pieces_are_closed_convex_and_faithful(tmp_path: Path):
    asset = load_object(write_u_and_box(tmp_path / "u"))
    mesh = link_mesh(asset, "u")
    pieces = decompose_mesh(mesh, DecomposeConfig(), asset.bbox_diagonal())
    assert 3 <= len(pieces) <= DecomposeConfig().max_convex_hull
    for p in pieces:
        tm = trimesh.Trimesh(p.vertices, p.faces, process=False)
        assert tm.is_watertight and tm.volume > 0
        assert (np.abs(tm.vertices @ plane_equations(p)[:, :3].T - plane_equations(p)[:, 3]).min(axis=1)
                < 1e-9).all(), "every vertex lies on a face plane"
    fit = fidelity(mesh, pieces)
    assert fit.mean < 0.01 and fit.to_link_p95 < 0.02, fit


def _link(*surfaces: trimesh.Trimesh) -> LinkMesh:
    """One link whose visuals are ``surfaces``, welded as :func:`link_mesh` welds them."""
    asset_faces, offset, owner, verts = [], 0, [], []
    for i, s in enumerate(surfaces):
        verts.append(np.asarray(s.vertices))
        asset_faces.append(np.asarray(s.faces) + offset)
        owner.append(np.full(len(s.faces), i))
        offset += len(s.vertices)
    unique, inverse = np.unique(np.round(np.concatenate(verts), 12), axis=0, return_inverse=True)
    return LinkMesh(unique, inverse.reshape(-1)[np.concatenate(asset_faces)], np.concatenate(owner),
                    (None,) * len(surfaces))


def _board(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> trimesh.Trimesh:
    return trimesh.creation.box(bounds=np.array([lo, hi]))


def test_link_of_convex_parts_gets_them_as_pieces(monkeypatch: pytest.MonkeyPatch):
    # an open drawer of five boards, each its own visual, touching along their edges: welded, their union
    # is one concave surface, which CoACD would remesh and cut into slivers
    boards = [_board((0, 0, 0), (0.4, 0.3, 0.01)), _board((0, 0, 0.01), (0.01, 0.3, 0.15)),
              _board((0.39, 0, 0.01), (0.4, 0.3, 0.15)), _board((0.01, 0, 0.01), (0.39, 0.01, 0.15)),
              _board((0.01, 0.29, 0.01), (0.39, 0.3, 0.15))]
    mesh = _link(*boards)
    assert len(mesh.vertices) < sum(len(b.vertices) for b in boards), "the boards share welded corners"

    def no_coacd(*args, **kwargs):
        raise AssertionError("CoACD run on a link of convex parts")

    monkeypatch.setattr("coacd.run_coacd", no_coacd)
    config = DecomposeConfig()
    pieces = decompose_mesh(mesh, config, diagonal=0.5)
    volumes = sorted(trimesh.Trimesh(p.vertices, p.faces).volume for p in pieces)
    np.testing.assert_allclose(volumes, sorted(b.volume for b in boards), rtol=1e-9)
    assert convex_parts(mesh, len(boards) - 1) is None, "more parts than max_pieces: CoACD merges them"
    assert cache_key(mesh, config, 0.5) != cache_key(mesh, DecomposeConfig(max_convex_hull=4), 0.5)


def test_link_with_a_concave_part_goes_to_coacd():
    open_box = trimesh.creation.box(extents=(0.3, 0.3, 0.3))
    open_box.update_faces(open_box.face_normals[:, 2] < 0.5)  # the lid removed: open, so not convex
    assert convex_parts(_link(_board((1, 0, 0), (1.1, 0.1, 0.1)), open_box), 16) is None
    assert convex_parts(_link(_board((1, 0, 0), (1.1, 0.1, 0.1))), 16) is not None


def test_coacd_arguments_pass_through_by_their_coacd_names(monkeypatch: pytest.MonkeyPatch, tmp_path: Path):
    import coacd

    from artiaug.errors import ArtiaugError
    from artiaug.settings import load_settings

    seen: dict = {}

    def spy(mesh, **kwargs):
        seen.update(kwargs)
        return []

    settings = tmp_path / "s.toml"
    settings.write_text('[decompose]\nmax_convex_hull = 5\nmcts_max_depth = 4\n'
                        '[decompose.coacd]\npreprocess_mode = "off"\ndecimate = true\nmax_ch_vertex = 64\n')
    config = load_settings("Box", settings).decompose  # checked against CoACD's own signature
    monkeypatch.setattr(coacd, "run_coacd", spy)
    open_box = trimesh.creation.box(extents=(0.3, 0.3, 0.3))
    open_box.update_faces(open_box.face_normals[:, 2] < 0.5)
    decompose_mesh(_link(open_box), config, diagonal=0.5)
    assert seen == {"threshold": 0.05, "max_convex_hull": 5, "preprocess_resolution": 30, "mcts_iterations": 60,
                    "mcts_max_depth": 4, "mcts_nodes": 20, "resolution": 2000, "seed": 0,
                    "preprocess_mode": "off", "decimate": True, "max_ch_vertex": 64}
    plain = DecomposeConfig(max_convex_hull=5, mcts_max_depth=4)
    assert cache_key(_link(open_box), config, 0.5) != cache_key(_link(open_box), plain, 0.5)
    monkeypatch.undo()
    for table, needle in (('nonsense = 1', "no argument 'nonsense'"), ('threshold = 0.1', "set it as [decompose]"),
                          ('max_ch_vertex = "many"', "not a int"), ('extrude_margin = nan', "not a float")):
        settings.write_text(f"[decompose.coacd]\n{table}\n")
        with pytest.raises(ArtiaugError, match=re.escape(needle)) as caught:
            load_settings("Box", settings)
        assert "s.toml" in str(caught.value)


def test_flat_link_gives_pieces_with_volume():
    square = trimesh.creation.box(extents=(0.3, 0.2, 1e-9))
    config = DecomposeConfig()
    pieces = decompose_mesh(_link(square), config, diagonal=0.36)
    assert pieces
    for p in pieces:
        tm = trimesh.Trimesh(p.vertices, p.faces, process=False)
        assert tm.volume > 0.3 * 0.2 * config.min_thickness * 0.36 * 0.5


def test_link_pieces_are_cached_by_content(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv("ARTIAUG_CACHE", str(tmp_path / "cache"))
    asset = load_object(write_u_and_box(tmp_path / "u"))
    first = link_pieces([asset], DecomposeConfig(), jobs=1)
    again = link_pieces([asset], DecomposeConfig(), jobs=1)
    assert [lp.link for lp in first] == ["u", "slider"] and not any(lp.cached for lp in first)
    assert all(lp.cached for lp in again)
    for a, b in zip(first, again, strict=True):
        assert all(np.array_equal(p.vertices, q.vertices) for p, q in zip(a.pieces, b.pieces, strict=True))
    finer = link_pieces([asset], DecomposeConfig(threshold=0.03), jobs=1)
    assert not any(lp.cached for lp in finer), "other settings are another cache entry"


def test_artefacts_round_trip(tmp_path: Path):
    cube = trimesh.creation.box()
    hull = Hull(np.asarray(cube.vertices), np.asarray(cube.faces))
    item = ObjectPieces("7", ["a", "b"], [hull, hull, hull], np.array([0, 0, 1]), np.random.rand(5, 3),
                        np.array([0, 0, 1, 1, 1]), np.array(["blade", "", "handle", "handle", "x"]))
    write_object_pieces(tmp_path, item)
    back = read_object_pieces(tmp_path, "7")
    assert back.links == ["a", "b"] and len(back.link_pieces("a")) == 2 and len(back.link_pieces("b")) == 1
    assert np.array_equal(back.samples, item.samples) and list(back.sample_labels) == list(item.sample_labels)
    mirror = np.diag([-1.0, 1, 1, 1])
    mirror[0, 3] = 1.0  # reflection about x = 0.5
    pair = PairCorrespondence("7", "8", np.array([0, 2]), [np.array([1, 4]), np.array([0])], np.array([2, 0]),
                              np.stack([mirror, np.eye(4)]))
    write_correspondence(tmp_path, pair)
    again = read_correspondence(tmp_path, "7", "8")
    assert [list(i) for i in again.indices] == [[1, 4], [0]] and list(again.primary) == [2, 0]
    samples = np.array([[0.0, 0, 0], [0.2, 1, 2], [0, 0, 0], [0, 0, 0], [0.9, 0, 0]])
    assert np.allclose(again.counterpart(samples, 0), [[0.8, 1, 2], [0.1, 0, 0]])


def _l_shape(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Points of an L (long arm along +x, short arm along +y), labelled 0 (long) and 1 (short)."""
    long_arm = np.column_stack([rng.uniform(0, 1, n), rng.uniform(0, 0.1, n), rng.uniform(0, 0.1, n)])
    short_arm = np.column_stack([rng.uniform(0, 0.1, n // 2), rng.uniform(0.1, 0.5, n // 2),
                                 rng.uniform(0, 0.1, n // 2)])
    return np.concatenate([long_arm, short_arm]), np.repeat([0, 1], [n, n // 2])


def test_transfer_follows_the_shape_through_a_mirror_and_a_stretch():
    rng = np.random.default_rng(3)
    ref, ref_label = _l_shape(rng, 2000)
    other, other_label = _l_shape(rng, 1500)
    other = other * [-1.7, 1.2, 0.8]  # mirrored in x, stretched: a different object of the category
    ref_n, other_n = Box.around(ref).normalise(ref), Box.around(other).normalise(other)
    mirror = best_mirror(ref_n, other_n)
    assert list(mirror) == [-1, 1, 1]
    result = transfer(ref_n, ref_label, 2, other_n * mirror)
    for m in (0, 1):
        assert (other_label[result.indices[m]] == m).mean() > 0.95
    assert not result.flagged


def test_transfer_tops_up_a_piece_with_no_counterpart():
    rng = np.random.default_rng(0)
    ref = rng.uniform(-1, 1, (500, 3))
    labels = (ref[:, 0] > 0.95).astype(np.int64)  # a sliver piece
    target = rng.uniform(-1, 1, (400, 3)) * [0.6, 1, 1]  # nothing near the sliver
    result = transfer(ref, labels, 2, target, min_points=16)
    assert result.primary[1] == 0 and result.flagged == [1]
    assert len(result.indices[1]) == 16 and (target[result.indices[1], 0] > 0.4).all()


def test_a_piece_buried_inside_its_part_still_gets_a_counterpart():
    """A piece with no outer surface (a button modelled inside the casing) has no reference sample on it:
    its hull's vertices stand for it, so its counterpart is the other part's surface nearest to it."""
    rng = np.random.default_rng(1)
    ref = rng.uniform(-1, 1, (500, 3))
    labels = np.zeros(len(ref), dtype=np.int64)  # every sample on piece 0; piece 1 has none
    button = rng.uniform(0.2, 0.3, (8, 3))
    target = rng.uniform(-1, 1, (400, 3))
    bare = transfer(ref, labels, 2, target, min_points=16)
    assert len(bare.indices[1]) == 0  # without anchors nothing stands for it
    result = transfer(ref, labels, 2, target, min_points=16, anchors=[ref[:8], button])
    assert result.primary[1] == 0 and result.flagged == [1] and len(result.indices[1]) == 16
    near = np.linalg.norm(target[result.indices[1]] - 0.25, axis=1)
    assert near.max() < np.sort(np.linalg.norm(target - 0.25, axis=1))[40]


def test_own_piece_and_labels():
    cube = trimesh.creation.box(bounds=[[0, 0, 0], [1, 1, 1]])
    left = Hull(np.asarray(cube.vertices), np.asarray(cube.faces))
    right = Hull(np.asarray(cube.vertices) + np.array([1.0, 0.0, 0.0]), np.asarray(cube.faces))
    points = np.array([[0.0, 0.5, 0.5], [2.0, 0.5, 0.5], [0.5, 0.0, 0.5]])
    assert list(own_piece(points, [left, right])) == [0, 1, 0]
    assert part_label("blade-5") == "blade" and part_label("other_leaf-16.2") == "other_leaf"
    assert majority(np.array(["a", "", "b", "b"]), np.array([0, 1, 2, 3])) == "b"
    assert majority(np.array(["", ""]), np.array([0, 1])) is None


def test_outer_samples_leave_out_a_panel_buried_in_its_frame():
    frame = _box((0, 0, 0), (0.3, 0.2, 0.02))
    panel = _box((0.02, 0.02, 0.005), (0.28, 0.18, 0.015))  # wholly inside the frame
    mesh = trimesh.util.concatenate([frame, panel])
    vertices, faces = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    rng = np.random.default_rng(0)
    everywhere, face = sample_surface(vertices, faces, 4000, rng)
    on_panel = face >= len(frame.faces)
    assert 0.3 < on_panel.mean() < 0.5  # the panel holds a third of the area
    assert not outer_mask(vertices, faces, everywhere[on_panel]).any()
    assert outer_mask(vertices, faces, everywhere[~on_panel]).all()
    points, face = sample_outer_surface(vertices, faces, 2000, rng)
    assert points.shape == (2000, 3) and (face < len(frame.faces)).all()


def test_outer_samples_reach_the_inside_of_an_open_box():
    walls = [_box((0, 0, 0), (0.2, 0.2, 0.01)), _box((0, 0, 0), (0.01, 0.2, 0.2)), _box((0.19, 0, 0), (0.2, 0.2, 0.2)),
             _box((0, 0, 0), (0.2, 0.01, 0.2)), _box((0, 0.19, 0), (0.2, 0.2, 0.2))]  # no lid
    mesh = trimesh.util.concatenate(walls)
    vertices, faces = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    points, _ = sample_outer_surface(vertices, faces, 3000, np.random.default_rng(1))
    inside_floor = (np.abs(points[:, 2] - 0.01) < 1e-9) & (np.abs(points[:, :2] - 0.1) < 0.08).all(axis=1)
    assert inside_floor.sum() > 50  # the floor is seen through the opening


def test_outer_samples_give_laptop_lids_the_same_frame_share(shared_dataset: Path):
    """11854's screen panel is a closed slab set into the lid frame; 10098's is not. On the
    whole surface their lids differ by more than 20 points of frame share, on the outer one by few."""
    share = {}
    for oid in ("10098", "11854"):
        asset = load_object(shared_dataset / oid)
        lid = next(p for p in parts(asset) if any("screen" in (v.name or "") for n in p.links
                                                    for v in asset.links[n].visuals))
        mesh = link_mesh(asset, lid.top)
        labels = np.array([part_label(n) or "" for n in mesh.visual_names])
        for name, draw in (("whole", sample_surface), ("outer", sample_outer_surface)):
            _, face = draw(mesh.vertices, mesh.faces, 3000, np.random.default_rng(0))
            share[oid, name] = float((labels[mesh.face_visual[face]] == "screen_frame").mean())
    assert abs(share["10098", "whole"] - share["11854", "whole"]) > 0.2
    assert abs(share["10098", "outer"] - share["11854", "outer"]) < 0.05


def test_a_part_stored_at_another_angle_is_posed_back_and_its_limits_counted_from_there(tmp_path):
    """Objects store parts at their own rest angles (one laptop shut, another open): the other object's
    part is compared where it matches the reference's rest, and its limits are counted from there."""
    rng = np.random.default_rng(4)
    asset = make_demo_asset("Eyeglasses", rng, write_texture(tmp_path / "t.png", rng))
    other = asset.reposed("joint_0", 0.6)  # the same glasses stored with one leg folded by 0.6 rad
    assert np.allclose(other.link_transforms({"joint_0": 0.2})["link_0"],
                       asset.link_transforms({"joint_0": 0.8})["link_0"])
    joint = asset.joint("joint_0")
    assert (other.joint("joint_0").lower, other.joint("joint_0").upper) == (joint.lower - 0.6, joint.upper - 0.6)

    def samples(a, links):
        return np.concatenate([sample_surface(link_mesh(a, n).vertices, link_mesh(a, n).faces, 1500,
                                              np.random.default_rng(1))[0] for n in links if a.links[n].visuals])

    tree = parts(asset)
    root_links, leg = tree[0].links, next(p for p in tree if p.top == "link_0")
    ref_box, other_box = Box.around(samples(asset, root_links)), Box.around(samples(other, root_links))
    found = _pose(ref_box.normalise(samples(asset, leg.links)), other, samples(other, leg.links), "link_0", {},
                  other_box, np.ones(3))
    assert found == pytest.approx(-0.6, abs=0.05)
    untouched = _pose(ref_box.normalise(samples(asset, ["link_1"])), other, samples(other, ["link_1"]), "link_1",
                      {}, other_box, np.ones(3))
    assert untouched == 0.0  # the other leg is stored as the reference's is
    group = Group("", ["a", "b"], "a", [], {"a": [p.top for p in tree], "b": [p.top for p in tree]})
    names, limits = member_limits({"a": asset, "b": other}, group, "a", ["a", "b"], {},
                                  {"b": {"link_0": found}})
    k = names.index("joint_0")
    assert limits[1, k] == pytest.approx(limits[0, k], abs=0.05)  # the same range, from the same rest


def test_a_link_denser_than_the_face_budget_is_decimated_close_to_its_surface():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.1)  # 20480 faces
    vertices, faces = decimated(sphere.vertices, sphere.faces, most=2000)
    assert 1900 <= len(faces) <= 2000
    radius = np.linalg.norm(vertices, axis=1)
    assert np.abs(radius - 0.1).max() < 0.002  # within 2% of the radius
    same = decimated(sphere.vertices, sphere.faces, most=len(sphere.faces))
    assert same[0] is sphere.vertices and same[1] is sphere.faces


def test_refitting_keeps_the_triangles_inside_a_piece_whole_with_the_corners_clipping_gives():
    """A piece of a sphere cut by a plane: the triangles inside it, many on its boundary, are kept without
    clipping, and the refitted points are the very ones clipping every triangle gives."""
    from artiaug.simready import convex_hull

    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.1)
    vertices, faces = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    piece = convex_hull(vertices[vertices[:, 0] < 0.03], 0.0)
    margin = 2e-4
    planes = np.unique(np.round(plane_equations(piece), 9), axis=0)
    planes[:, 3] += margin
    clipped = np.unique(clip_triangles(vertices[faces], planes), axis=0)
    refitted = refit_points(vertices, faces, piece, margin)
    np.testing.assert_array_equal(refitted, clipped)
    assert 0.5 * len(vertices) < len(refitted) < len(vertices) + 200
