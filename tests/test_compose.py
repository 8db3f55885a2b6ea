import numpy as np
import pytest

from artiaug.compose import (
    attach,
    blend_weights,
    compose,
    hinge_turns,
    layout,
    piece_field,
    scaling_displacements,
    wire_like,
)
from artiaug.decompose.convex import link_mesh
from artiaug.deform.cage import fit_cage
from artiaug.demo import make_demo_asset
from artiaug.demo.texture import write_texture
from artiaug.ingest import parts
from artiaug.io.dataset import load_object
from artiaug.simready import Hull, convex_hull, is_flat
from artiaug.transforms import apply, axis_angle, invert, translation
from tests.conftest import BOX_OBJ, HINGE_URDF, one_piece_per_visual, write_hinge


def _pieces(asset, split: bool = True) -> tuple[list[Hull], list[str]]:
    """Convex pieces per link: each link cut in two along its longest axis (so fields must blend)."""
    pieces, owner = [], []
    for name in asset.links:
        mesh = link_mesh(asset, name)
        if not len(mesh.faces):
            continue
        v = mesh.vertices
        axis = int(np.argmax(np.ptp(v, axis=0)))
        cut = np.median(v[:, axis])
        halves = [v[v[:, axis] <= cut], v[v[:, axis] >= cut]] if split else [v]
        for half in halves:
            if len(half) >= 4:
                pieces.append(convex_hull(half, 1e-3))
                owner.append(name)
    return pieces, owner


@pytest.fixture(scope="module", params=["Scissors", "StorageFurniture"])
def demo(request, tmp_path_factory: pytest.TempPathFactory):
    rng = np.random.default_rng(3)
    texture = write_texture(tmp_path_factory.mktemp("tex") / "t.png", rng)
    asset = make_demo_asset(request.param, rng, texture)
    pieces, owner = _pieces(asset)
    lay = layout(asset, pieces, owner)
    cages = []
    for hull in pieces:  # cages in metres, like the sync artefact's
        centre, scale = hull.vertices.mean(axis=0), float(np.ptp(hull.vertices, axis=0).max())
        cage = fit_cage(Hull((hull.vertices - centre) / scale, hull.faces))
        cages.append(cage.vertices * scale + centre)
    cages = np.stack(cages)
    return asset, lay, cages, piece_field(lay, cages, cage.faces)


def _vertices(asset) -> np.ndarray:
    return np.concatenate([v.mesh.vertices for link in asset.links.values() for v in link.visuals])


def test_zero_deformation_gives_back_the_object(demo):
    asset, lay, _, _ = demo
    again, pieces = compose(lay, [np.zeros_like(p.points) for p in lay.parts])
    np.testing.assert_allclose(_vertices(again), _vertices(asset))
    for a, b in zip(asset.joints, again.joints, strict=True):
        np.testing.assert_allclose(a.origin, b.origin, atol=1e-12)
        assert (a.lower, a.upper) == (b.lower, b.upper)
    assert len(pieces) == len(lay.pieces)


def test_blend_is_a_partition_of_unity_led_by_the_holding_piece(demo):
    _, lay, _, _ = demo
    for pp in lay.parts:
        ids = sorted(pp.piece_rows)
        w = blend_weights(pp.points, [lay.pieces[m] for m in ids], 0.01)
        np.testing.assert_allclose(w.sum(axis=1), 1.0)
        for j, m in enumerate(ids):
            inside = pp.piece_rows[m]
            assert (w[inside, j] > 0).all()


def test_a_linear_cage_deformation_moves_every_point_exactly_no_seams(demo):
    _, lay, cages, field = demo
    a = np.array([[1.2, 0.1, 0.0], [-0.05, 0.9, 0.1], [0.0, 0.2, 1.1]])
    t = np.array([0.01, -0.02, 0.03])
    offsets = cages @ a.T + t - cages  # every cage follows x -> A x + t
    for pp, disp in zip(lay.parts, field.displacements(offsets), strict=True):
        # linear precision of the coordinates and partition of unity of the blend: exact everywhere,
        # including where two pieces' fields meet
        np.testing.assert_allclose(pp.points + disp, pp.points @ a.T + t, atol=1e-9)


def test_child_parts_stay_attached_at_their_pivot(demo):
    asset, lay, _, _ = demo
    rng = np.random.default_rng(0)
    shifts = [rng.normal(scale=0.01, size=3) for _ in lay.parts]
    moved, _ = compose(lay, [np.broadcast_to(s, p.points.shape) for s, p in zip(shifts, lay.parts, strict=True)])
    before, after = asset.link_transforms(), moved.link_transforms()
    for joint in asset.movable_joints():
        # the child's frame (on its axis) moved as the root part did: attached, axis direction kept
        np.testing.assert_allclose(after[joint.child][:3, 3] - before[joint.child][:3, 3], shifts[0], atol=1e-12)
        np.testing.assert_allclose(after[joint.child][:3, :3], before[joint.child][:3, :3])
    np.testing.assert_allclose(_vertices(moved), _vertices(asset) + shifts[0], atol=1e-12)


def _cabinet(tmp_path, walls: bool = True):
    """A demo drawer cabinet and its layout, one convex piece per visual (each a box: shelves, sides,
    drawer walls); without ``walls``, only the drawers have pieces (so nothing bounds them)."""
    rng = np.random.default_rng(4)
    asset = make_demo_asset("StorageFurniture", rng, write_texture(tmp_path / "t.png", rng))
    pieces, owner = one_piece_per_visual(asset)
    if not walls:
        drawers = {j.child for j in asset.joints if j.type == "prismatic"}
        kept = [m for m, o in enumerate(owner) if o in drawers]
        pieces, owner = [pieces[m] for m in kept], [owner[m] for m in kept]
    return asset, layout(asset, pieces, owner)


def _box(asset, link: str) -> np.ndarray:
    """(2, 3) lower and upper corner of a link's visuals, metres."""
    v = np.concatenate([visual.mesh.vertices for visual in asset.links[link].visuals])
    return np.stack([v.min(0), v.max(0)])


def test_a_sliding_part_follows_its_parent_where_it_sits_not_at_its_joint_origin(tmp_path):
    """A drawer's joint origin lies at the cabinet's origin, far below the upper drawers, where a drawer's
    own field extrapolates: a drawer that shrinks about its own centre inside an undeformed cabinet
    (whose walls have no pieces, so no slot holds it) stays centred where it was (attached at its
    anchor), and its frame moves with it, not by the extrapolation."""
    asset, lay = _cabinet(tmp_path, walls=False)
    assert not lay.parts[0].slots
    displacements = []
    for pp in lay.parts:
        if pp.part.top not in pp.anchor_rows:  # the cabinet itself: undeformed
            displacements.append(np.zeros_like(pp.points))
            continue
        centre = pp.points[pp.anchor_rows[pp.part.top]]
        assert np.linalg.norm(centre - lay.frames[pp.part.top][:3, 3]) > 0.1  # far from its joint origin
        displacements.append((pp.points - centre) * -0.2)
    moved, _ = compose(lay, displacements)
    sliding = [j for j in asset.joints if j.type == "prismatic"]
    assert len(sliding) >= 2
    before, after = asset.link_transforms(), moved.link_transforms()
    for joint in sliding:
        old, new = _box(asset, joint.child), _box(moved, joint.child)
        np.testing.assert_allclose(new.mean(0), old.mean(0), atol=1e-9)
        np.testing.assert_allclose(np.ptp(new, axis=0), 0.8 * np.ptp(old, axis=0), rtol=1e-9)
        np.testing.assert_allclose(after[joint.child][:3, 3], before[joint.child][:3, 3], atol=1e-9)


def test_a_drawer_keeps_its_fit_in_a_slot_the_cabinet_squeezed_unevenly(tmp_path):
    """The cabinet's field squeezes it unevenly in depth and height (x -> x - 0.2 x^2, z -> z - 0.3 z^2),
    so its shelves, back and front edges move by other amounts than the field at each drawer's
    centre. Each drawer (boxed in by its shelves, the sides and the back, open at the front), given a
    shrink, a tilt and a wobble of its own, is mapped along its axis and across it as its slot is: its
    gaps to the moved walls scale with the slot (no drawer sinks into a shelf), its front stays flush
    with the cabinet's, it stands level, it keeps its wobble, and its frame moves with it."""
    asset, lay = _cabinet(tmp_path)
    cabinet = lay.parts[0]
    squeeze = np.zeros_like(cabinet.points)
    squeeze[:, 0] = -0.2 * cabinet.points[:, 0] ** 2
    squeeze[:, 2] = -0.3 * cabinet.points[:, 2] ** 2
    displacements = [squeeze]
    for pp in lay.parts[1:]:
        own = (pp.points - pp.points[pp.anchor_rows[pp.part.top]]) * -0.1
        own[:, 2] += 1e-3 * np.sin(40 * pp.points[:, 0]) + 0.05 * pp.points[:, 0]  # a wobble, kept; a tilt
        displacements.append(own)
    moved, _ = compose(lay, displacements)
    front = max(v.mesh.vertices[:, 0].max() for name in cabinet.part.links for v in asset.links[name].visuals)
    new_front = max(v.mesh.vertices[:, 0].max() for name in cabinet.part.links for v in moved.links[name].visuals)
    for joint in (j for j in asset.joints if j.type == "prismatic"):
        c = lay.part_of(joint.child)
        part = lay.parts[c]
        rows = np.concatenate([np.arange(r.start, r.stop) for r in part.piece_rows.values()])
        slots = {int(np.argmax(np.abs(s.direction))): s for s in cabinet.slots[joint.child]}
        assert sorted(slots) == [0, 1, 2]  # its axis (x) and both directions across it
        for axis, bend in ((0, 0.2), (2, 0.3)):
            low, high = (cabinet.points[list(w), axis].mean() for w in (slots[axis].lower, slots[axis].upper))
            new_low, new_high = low - bend * low**2, high - bend * high**2
            rate = (new_high - new_low) / (high - low)
            own = displacements[c][:, axis]
            design = np.column_stack([np.ones(len(part.points)), part.points])
            fit = np.linalg.lstsq(design[rows], own[rows], rcond=None)[0]
            rest = own - design @ fit
            expected = new_low + (part.points[:, axis] - low) * rate + rest
            for k, visual in enumerate(moved.links[joint.child].visuals):
                np.testing.assert_allclose(visual.mesh.vertices[:, axis],
                                           expected[part.visual_rows[(joint.child, k)]], atol=1e-9)
        low, high = (cabinet.points[list(w), 2].mean() for w in (slots[2].lower, slots[2].upper))
        old, new = _box(asset, joint.child), _box(moved, joint.child)
        assert low < old[0, 2] and old[1, 2] < high  # it sits inside its slot at rest, and still does
        assert low - 0.3 * low**2 < new[0, 2] and new[1, 2] < high - 0.3 * high**2
        bottom = np.concatenate([v.mesh.vertices for v in moved.links[joint.child].visuals])
        back, ahead = bottom[bottom[:, 0] < bottom[:, 0].mean()], bottom[bottom[:, 0] > bottom[:, 0].mean()]
        assert abs(back[:, 2].min() - ahead[:, 2].min()) < 3e-3  # level: the tilt (2 cm over its depth) is gone
        panel = [v.mesh.vertices[:, 0].max() for v in asset.links[joint.child].visuals if v.name == "drawer_front"]
        moved_panel = [v.mesh.vertices[:, 0].max() for v in moved.links[joint.child].visuals
                       if v.name == "drawer_front"]
        assert panel[0] == pytest.approx(front) and moved_panel[0] == pytest.approx(new_front, abs=1e-9)
        carried = attach(lay, displacements)[c][part.anchor_rows[joint.child]]
        np.testing.assert_allclose(moved.link_transforms()[joint.child][:3, 3],
                                   lay.frames[joint.child][:3, 3] + carried, atol=1e-9)


def test_scaling_moves_joints_and_scales_prismatic_travel(demo):
    asset, lay, _, _ = demo
    factors = {name: np.array([1.2, 0.9, 1.1]) for name in asset.links}
    moved, pieces = compose(lay, scaling_displacements(lay, factors))
    for a, b in zip(asset.joints, moved.joints, strict=True):
        if a.type == "prismatic":
            axis = np.abs(asset.link_transforms()[a.child][:3, :3] @ a.axis)
            expected = float(axis @ factors[a.child])  # the drawer's extent along its (axis-aligned) travel
            assert b.upper - b.lower == pytest.approx((a.upper - a.lower) * expected, rel=1e-6)
        else:
            assert (a.lower, a.upper) == (b.lower, b.upper)
    body = next(n for n in lay.parts[0].part.links if asset.links[n].visuals)  # a link of the root part
    verts = np.concatenate([v.mesh.vertices for v in asset.links[body].visuals])
    centre = (verts.min(0) + verts.max(0)) / 2
    new = np.concatenate([v.mesh.vertices for v in moved.links[body].visuals])
    np.testing.assert_allclose(new, centre + (verts - centre) * factors[body], atol=1e-12)
    assert all(np.isfinite(p.vertices).all() for p in pieces)


def test_normals_follow_the_deformed_surface(demo):
    asset, lay, cages, field = demo
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    moved, _ = compose(lay, field.displacements(cages @ rot.T - cages))
    link = next(n for n in asset.links if asset.links[n].visuals)
    old, new = asset.links[link].visuals[0].mesh, moved.links[link].visuals[0].mesh
    if len(old.normals):
        np.testing.assert_allclose(np.linalg.norm(new.normals, axis=1), 1.0, atol=1e-9)
        np.testing.assert_array_equal(new.uvs, old.uvs)
        np.testing.assert_array_equal(new.faces, old.faces)


def test_layout_rows_cover_visuals_pieces_and_origins(demo):
    asset, lay, _, _ = demo
    total_visual = sum(len(v.mesh.vertices) for link in asset.links.values() for v in link.visuals)
    assert sum(s.stop - s.start for p in lay.parts for s in p.visual_rows.values()) == total_visual
    assert sorted(m for p in lay.parts for m in p.piece_rows) == list(range(len(lay.pieces)))
    for p in lay.parts:
        for link, row in p.origin_rows.items():
            np.testing.assert_array_equal(p.points[row], lay.frames[link][:3, 3])


def test_a_hinged_child_follows_its_parent_at_the_hinge_and_keeps_its_own_field_elsewhere(demo):
    """Near a revolute joint's axis and its parent, the child moves with the parent's field (a handle's ends
    in their ears); elsewhere it keeps its own deformation, translated to stay on its pivot."""
    asset, lay, cages, _ = demo
    faces = fit_cage(Hull(lay.pieces[0].vertices, lay.pieces[0].faces)).faces
    field = piece_field(lay, cages, faces, hinge=0.05)
    revolute = [p for p in lay.parts if p.part.joint and asset.joint(p.part.joint).type == "revolute"]
    assert len(field.hinges) == len(revolute)
    if not revolute:
        return
    h = field.hinges[0]
    child, parent = lay.parts[h.child], lay.parts[h.parent]
    assert h.share[h.child_pivot] == 0.0 and 0.0 <= h.share.min() and h.share.max() <= 1.0
    assert h.share.max() > 0.5  # the points at the pivot screw
    a = np.array([[1.1, 0.05, 0.0], [0.0, 0.95, 0.1], [0.02, 0.0, 1.05]])
    t = np.array([0.01, 0.0, -0.02])
    disp = field.displacements(cages @ a.T + t - cages)  # every cage on one affine map: exact, no seam
    np.testing.assert_allclose(child.points + disp[h.child], child.points @ a.T + t, atol=1e-9)
    on_parent = np.zeros_like(cages)  # only the parent's cages move: the child follows it at the hinge only
    for m in parent.piece_rows:
        on_parent[m] = cages[m] @ a.T + t - cages[m]
    moved = compose(lay, field.displacements(on_parent))[0]
    pivot = parent.points[h.parent_pivot]
    expected = (h.share[:, None] * (child.points @ a.T + t - child.points)
                + (1 - h.share)[:, None] * (pivot @ a.T + t - pivot))
    (link, k), rows = next(iter(child.visual_rows.items()))
    np.testing.assert_allclose(moved.links[link].visuals[k].mesh.vertices - child.points[rows], expected[rows],
                               atol=1e-9)


def test_a_hinge_axis_runs_through_where_the_parent_took_its_two_ends(tmp_path):
    """A lid hinged along its edge: a shear of the body moves one end of the hinge more than the
    other, and the sample's axis follows the sheared hinge line, so the lid stays seated along it,
    even where the body's field takes the pivot off that line (a handle's pivot between its ears, in
    the empty middle of a bucket, where the field extrapolates); with ``axis_span`` 0 the axis keeps
    its direction."""
    asset = load_object(write_hinge(tmp_path / "hinge"))
    pieces, owner = one_piece_per_visual(asset)
    frames = asset.link_transforms()
    joint = asset.joint("hinge")
    axis = frames["lid"][:3, :3] @ joint.axis
    shear = 0.5 * np.outer(np.cross(axis, [1.0, 0.0, 0.0]), axis)  # moves points sideways by their height along it
    for span, expected in ((0.25, (np.eye(3) + shear) @ axis), (0.0, axis)):
        lay = layout(asset, pieces, owner, axis_span=span)
        body = lay.part_of("body")
        assert bool(lay.parts[body].axis_rows) == (span > 0)
        moved = [pp.points @ shear.T if p == body else np.zeros_like(pp.points) for p, pp in enumerate(lay.parts)]
        moved[body][lay.parts[body].origin_rows["lid"]] += 0.01 * np.cross(axis, [1.0, 0.0, 0.0])  # off the line
        again, _ = compose(lay, moved)
        turned = again.link_transforms()["lid"][:3, :3] @ again.joint("hinge").axis
        np.testing.assert_allclose(turned / np.linalg.norm(turned), expected / np.linalg.norm(expected), atol=1e-9)
        if span:  # both axis points, where the body's field took them, lie on the sample's axis
            pivot = again.link_transforms()["lid"][:3, 3]
            ends = lay.parts[body].points[list(lay.parts[body].axis_rows["hinge"])] @ (np.eye(3) + shear).T
            off = ends - pivot
            assert np.linalg.norm(np.cross(off, turned / np.linalg.norm(turned)), axis=1).max() < 1e-9


def test_a_hinge_axis_with_an_end_out_in_the_air_keeps_its_pivot(tmp_path):
    """A lever far longer along its hinge than its base (a faucet's lever, its top out in the air, where the
    base's field only extrapolates): its axis follows the two moved ends in direction only, and its joint
    origin stays where its pivot was seated."""
    asset = load_object(write_hinge(tmp_path / "lever", HINGE_URDF.replace('scale="0.1 0.02 0.1"',
                                                                          'scale="0.1 0.02 0.6"')))
    pieces, owner = one_piece_per_visual(asset)
    lay = layout(asset, pieces, owner, axis_span=0.25)
    body = lay.part_of("body")
    assert "hinge" in lay.parts[body].axis_rows and "hinge" not in lay.parts[body].seated
    axis = asset.link_transforms()["lid"][:3, :3] @ asset.joint("hinge").axis
    moved = [np.zeros_like(pp.points) for pp in lay.parts]
    step = 0.01 * np.cross(axis, [1.0, 0.0, 0.0])
    moved[body][lay.parts[body].origin_rows["lid"]] += step  # the pivot off the line through the ends
    again, _ = compose(lay, moved)
    np.testing.assert_allclose(again.link_transforms()["lid"][:3, 3], asset.link_transforms()["lid"][:3, 3] + step,
                               atol=1e-12)


def test_a_child_turned_about_its_hinge_is_turned_back_to_its_rest_angle(tmp_path):
    """A field that turns the lid 0.4 rad about its hinge (and the body a little less) gives a sample
    that, at joint value q, shows the lid as the reference shows it at q + 0.4 - 0.1. Turned back,
    the sample stores the lid at the reference's angle to the body, and keeps the limits, which
    then bound the same orientations of the lid as in the reference."""
    asset = load_object(write_hinge(tmp_path / "hinge"))
    pieces, owner = one_piece_per_visual(asset)
    lay = layout(asset, pieces, owner)
    frames = asset.link_transforms()
    joint = asset.joint("hinge")
    axis, pivot = frames["lid"][:3, :3] @ joint.axis, frames["lid"][:3, 3]

    def turn(angle: float) -> np.ndarray:
        return translation(pivot) @ axis_angle(axis, angle) @ translation(-pivot)

    lid, body = lay.part_of("lid"), lay.part_of("body")
    motion = {lid: turn(0.4), body: turn(0.1)}
    moved = [apply(motion[p], pp.points) - pp.points for p, pp in enumerate(lay.parts)]
    assert hinge_turns(lay, moved) == pytest.approx({"hinge": 0.3}, abs=1e-9)
    plain, _ = compose(lay, moved)
    back, back_pieces = compose(lay, moved, unturn=True)
    assert (back.joint("hinge").lower, back.joint("hinge").upper) == (joint.lower, joint.upper)

    def posed_lid(a, q: float) -> np.ndarray:
        move = a.link_transforms({"hinge": q})["lid"] @ invert(a.link_transforms()["lid"])
        return apply(move, a.links["lid"].visuals[0].mesh.vertices)

    for q in (joint.lower, -0.7, 0.0):  # the lid, seen from the (turned) body, as in the reference at the same q
        np.testing.assert_allclose(apply(invert(motion[body]), posed_lid(back, q)), posed_lid(asset, q), atol=1e-9)
        assert not np.allclose(apply(invert(motion[body]), posed_lid(plain, q)), posed_lid(asset, q), atol=1e-3)
    m = owner.index("lid")
    np.testing.assert_allclose(back_pieces[m].vertices.mean(axis=0),
                               apply(motion[body], pieces[m].vertices).mean(axis=0), atol=1e-9)


QUAD_OBJ = """mtllib box.mtl
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
usemtl paint
f 1 2 3
f 1 3 4
usemtl raw
f 1 4 2
f 2 4 3
"""
"""A screen drawn as both sides of one quad, each triangulated along a different diagonal."""


def test_a_planar_visual_stays_planar_so_its_back_cannot_poke_through_its_front(tmp_path):
    """Bent by a field that is not affine, the two sides of a double-sided quad, triangulated along
    different diagonals, would part and show the back's material in front; the sample's quad stays
    on one plane, and an affine motion still moves it exactly."""
    folder = write_hinge(tmp_path / "hinge")
    (folder / "textured_objs" / "quad.obj").write_text(QUAD_OBJ)
    screen = ('<visual name="screen-3"><origin xyz="0 0 0.11"/><geometry>'
              '<mesh filename="textured_objs/quad.obj" scale="0.1 0.1 0.1"/></geometry></visual>')
    (folder / "mobility.urdf").write_text(HINGE_URDF.replace('<link name="body">\n', '<link name="body">\n    '
                                                             + screen + "\n"))
    asset = load_object(folder)
    pieces, owner = one_piece_per_visual(asset)
    lay = layout(asset, pieces, owner)
    body = lay.part_of("body")
    quad = next(k for k, v in enumerate(asset.links["body"].visuals) if len(v.mesh.vertices) == 4)
    rest = asset.links["body"].visuals[quad].mesh.vertices
    assert is_flat(rest, 1e-12)
    pp = lay.parts[body]
    lift = np.zeros_like(pp.points)
    normal = np.cross(rest[1] - rest[0], rest[2] - rest[0])
    lift[pp.visual_rows[("body", quad)].start + 2] = 0.02 * normal / np.linalg.norm(normal)  # one corner: a fold
    bent, _ = compose(lay, [lift if p == body else np.zeros_like(q.points) for p, q in enumerate(lay.parts)])
    assert is_flat(bent.links["body"].visuals[quad].mesh.vertices, 1e-12)
    shear = np.array([[1.0, 0.2, 0.0], [0.0, 1.1, 0.0], [0.1, 0.0, 0.9]]) - np.eye(3)
    moved, _ = compose(lay, [q.points @ shear.T for q in lay.parts])
    np.testing.assert_allclose(moved.links["body"].visuals[quad].mesh.vertices, rest @ (np.eye(3) + shear).T,
                               atol=1e-12)


def _pail(folder):
    """A box pail with a wire handle: a tube of radius 3 mm along a half circle of radius 0.1 m over the
    rim, hinged about the line through its two ends; returns the folder (PartNet-Mobility layout)."""
    (folder / "textured_objs").mkdir(parents=True)
    body = "".join(line for line in BOX_OBJ.splitlines(keepends=True) if not line.startswith(("mtllib", "usemtl")))
    (folder / "textured_objs" / "body.obj").write_text(body)
    angles, sides = np.linspace(0.0, np.pi, 41), np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
    rings = []
    for t in angles:  # the arc in the x-z plane, its centre the handle's origin, on the hinge axis (x)
        centre, tangent = 0.1 * np.array([np.cos(t), 0.0, np.sin(t)]), np.array([-np.sin(t), 0.0, np.cos(t)])
        normal, binormal = np.cross(tangent, [0.0, 1.0, 0.0]), np.array([0.0, 1.0, 0.0])
        rings.append(centre + 0.003 * (np.outer(np.cos(sides), normal) + np.outer(np.sin(sides), binormal)))
    vertices = np.concatenate(rings)
    faces = [(r * 8 + s, r * 8 + (s + 1) % 8, (r + 1) * 8 + (s + 1) % 8, (r + 1) * 8 + s)
             for r in range(len(angles) - 1) for s in range(8)]
    (folder / "textured_objs" / "handle.obj").write_text(
        "".join(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in vertices)
        + "".join("f " + " ".join(str(i + 1) for i in quad) + "\n" for quad in faces))
    (folder / "mobility.urdf").write_text("""<?xml version="1.0"?>
<robot name="pail">
  <link name="base"/>
  <link name="body">
    <visual><geometry><mesh filename="textured_objs/body.obj" scale="0.1 0.1 0.125"/></geometry></visual>
  </link>
  <link name="handle"><visual><geometry><mesh filename="textured_objs/handle.obj"/></geometry></visual></link>
  <joint name="fix" type="fixed"><parent link="base"/><child link="body"/></joint>
  <joint name="swing" type="revolute">
    <origin xyz="0 0 0.125"/><axis xyz="1 0 0"/><parent link="body"/><child link="handle"/>
    <limit lower="-1.5" upper="1.5" effort="1" velocity="1"/>
  </joint>
</robot>
""")
    (folder / "meta.json").write_text('{"model_cat": "Bucket", "anno_id": "1"}')
    (folder / "semantics.txt").write_text("body free body\nhandle hinge handle\n")
    return folder


def _pail_field(tmp_path, wire: bool):
    """The pail's layout, cages and field: the body one piece, the handle six, cut along its arc."""
    asset = load_object(_pail(tmp_path / f"pail-{wire}"))
    handle = asset.links["handle"].visuals[0].mesh.vertices
    angle = np.arctan2(handle[:, 2] - 0.125, handle[:, 0])
    pieces = [convex_hull(asset.links["body"].visuals[0].mesh.vertices, 1e-3)]
    pieces += [convex_hull(handle[(angle >= a - 1e-9) & (angle <= b + 1e-9)], 1e-3)
               for a, b in zip(np.linspace(0, np.pi, 7)[:-1], np.linspace(0, np.pi, 7)[1:], strict=True)]
    lay = layout(asset, pieces, ["body"] + ["handle"] * 6, axis_span=0.25)
    cages = np.stack([fit_cage(h).vertices for h in pieces])
    return lay, cages, piece_field(lay, cages, fit_cage(pieces[0]).faces, hinge=0.05, wire=wire)


def _moves_affine_cages_exactly(field, lay, cages: np.ndarray, c: int) -> None:
    """Every cage on one affine map moves every point of part ``c`` by that map exactly."""
    a, t = np.array([[1.1, 0.05, 0.0], [0.0, 0.95, 0.1], [0.02, 0.0, 1.05]]), np.array([0.01, 0.0, -0.02])
    exact = field.displacements(cages @ a.T + t - cages)[c]
    np.testing.assert_allclose(lay.parts[c].points + exact, lay.parts[c].points @ a.T + t, atol=1e-9)


def _away_from_hinge(pp, share: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rows of part ``pp`` its parent leads nothing of (hinge ``share`` 0; its pivot left out) and their
    affine design ``[x, y, z, 1]``."""
    free = share == 0
    free[pp.origin_rows[pp.part.top]] = False
    return free, np.c_[pp.points, np.ones(len(pp.points))][free]


def test_a_wire_handle_is_told_from_lids_blades_and_doors(tmp_path):
    pail = load_object(_pail(tmp_path / "pail"))
    hinge = load_object(write_hinge(tmp_path / "hinge"))
    assert wire_like(pail, next(p for p in parts(pail) if p.top == "handle"))
    assert not wire_like(hinge, next(p for p in parts(hinge) if p.top == "lid"))  # a plate
    texture = write_texture(tmp_path / "t.png", np.random.default_rng(0))
    for category in ("Scissors", "StorageFurniture"):  # blades, doors, drawers
        asset = make_demo_asset(category, np.random.default_rng(0), texture)
        assert not any(wire_like(asset, p) for p in parts(asset)[1:]), category


def test_a_wire_handle_keeps_its_form_where_its_pieces_fields_would_wave_it(tmp_path):
    """Six pieces along a wire handle, each cage moved at random: the pieces' field alone waves the wire
    (no affine map explains it); with ``wire`` it moves by one affine map away from its ears, one that
    carries the two ends of its hinge axis where the body's field takes them, follows the body's field
    in the ears as before, and its pivot is where it was; an affine map of every cage still moves every
    point exactly."""
    rng = np.random.default_rng(0)
    waves = rng.normal(scale=0.01, size=(7, 42, 3))
    moved = {}
    for wire in (False, True):
        lay, cages, field = _pail_field(tmp_path, wire)
        c = lay.part_of("handle")
        assert lay.parts[c].wire and not lay.parts[lay.part_of("body")].wire
        assert bool(field.stiff) == wire
        everything = field.displacements(waves)
        moved[wire] = everything[c]
        _moves_affine_cages_exactly(field, lay, cages, c)
    pp, share = lay.parts[c], field.hinges[0].share
    free, design = _away_from_hinge(pp, share)

    def unexplained(d):  # what of the displacement of the rows away from the ears no affine map explains
        return np.abs(d[free] - design @ np.linalg.lstsq(design, d[free], rcond=None)[0]).max()

    assert unexplained(moved[False]) > 1e-3 and unexplained(moved[True]) < 1e-12
    body = lay.parts[lay.part_of("body")]
    ends = list(body.axis_rows["swing"])
    assert field.stiff[c].ends == tuple(ends)
    affine = np.linalg.lstsq(design, moved[True][free], rcond=None)[0]
    np.testing.assert_allclose(np.c_[body.points[ends], np.ones(2)] @ affine, everything[lay.part_of("body")][ends],
                               atol=1e-6 * 0.2)
    deviation = np.linalg.norm(moved[True] - moved[False], axis=1)  # where the ears lead, the field still does
    assert (share > 0.99).sum() >= 2 and deviation[share > 0.99].max() < 0.05 * deviation.max()
    pivot = pp.origin_rows["handle"]
    np.testing.assert_allclose(moved[True][pivot], moved[False][pivot], atol=1e-12)


def test_a_plate_keeps_flat_where_its_pieces_fields_would_bow_it(tmp_path):
    """A thin lid in two pieces, each cage moved at random: the pieces' field alone bows it (across its
    plane no affine map explains it); with ``plate`` its displacement across its plane is affine away
    from its hinge while in its plane it is the field's, and an affine map of every cage still moves
    every point exactly."""
    urdf = HINGE_URDF.replace('scale="0.1 0.02 0.1"', 'scale="0.1 0.003 0.08"')
    asset = load_object(write_hinge(tmp_path / "lid", urdf))
    lid = asset.links["lid"].visuals[0].mesh.vertices
    body = asset.links["body"].visuals[0].mesh.vertices
    across = int(np.argmax(np.ptp(lid, axis=0)))
    cut = np.median(lid[:, across])
    pieces = [convex_hull(body, 1e-3)] + [convex_hull(half, 1e-3) for half in
                                          (lid[lid[:, across] <= cut], lid[lid[:, across] >= cut])]
    lay = layout(asset, pieces, ["body", "lid", "lid"])
    c = lay.part_of("lid")
    normal = lay.parts[c].plate
    assert normal is not None and lay.parts[lay.part_of("body")].plate is None
    assert abs(normal @ (asset.link_transforms()["lid"][:3, :3] @ [0.0, 1.0, 0.0])) > 0.999  # its thin axis
    cages = np.stack([fit_cage(h).vertices for h in pieces])
    waves = np.random.default_rng(0).normal(scale=0.005, size=cages.shape)
    moved = {}
    for plate in (False, True):
        field = piece_field(lay, cages, fit_cage(pieces[0]).faces, hinge=0.05, plate=plate)
        moved[plate] = field.displacements(waves)[c]
        _moves_affine_cages_exactly(field, lay, cages, c)
    pp, share = lay.parts[c], field.hinges[0].share
    free, design = _away_from_hinge(pp, share)

    def bow(d):  # what of the displacement across the plane no affine map explains, away from the hinge
        up = d[free] @ normal
        return np.abs(up - design @ np.linalg.lstsq(design, up, rcond=None)[0]).max()

    assert bow(moved[False]) > 1e-4 and bow(moved[True]) < 1e-12
    in_plane = np.eye(3) - np.outer(normal, normal)
    np.testing.assert_allclose(moved[True] @ in_plane, moved[False] @ in_plane, atol=1e-12)


def test_a_draw_that_puts_a_wire_out_of_proportion_is_drawn_again(tmp_path):
    """Held to the range of proportions its shots span, a handle stretched to twice its arch is rejected
    (the generator draws again), one stretched within the range is not."""
    from artiaug.deform.fit import FlipCheck
    from artiaug.fidelity import WireRange
    from artiaug.stages.sample import Generator

    lay, _, field = _pail_field(tmp_path, True)
    c = lay.part_of("handle")
    checked = [FlipCheck.of(pp.points, np.zeros((0, 3), np.int64)) for pp in lay.parts]
    gen = Generator(None, lay, field, "synchronized", checked=checked)
    up = np.array([0.0, 0.0, 1.0])

    def arched(k: float) -> list[np.ndarray]:  # the handle's arch (z above the hinge) times k
        return [np.outer((k - 1.0) * (pp.points[:, 2] - 0.125), up) if p == c else np.zeros_like(pp.points)
                for p, pp in enumerate(lay.parts)]

    gen.wires[c] = WireRange.of(np.stack([gen.wire_forms(arched(k))[c] for k in (0.9, 1.0, 1.2)]))
    assert not gen.rejects(arched(1.0)) and not gen.rejects(arched(1.1))
    assert gen.rejects(arched(2.0)) and gen.rejects(arched(0.5))


def test_a_lid_follows_its_base_at_the_hinge_as_the_base_was_kept_flat(tmp_path):
    """A thin lid hinged on a thin base, each in pieces moved at random: both are kept flat, and the lid's
    points its base leads (near the hinge) follow the base's flattened field there, not the bow the base's
    pieces gave it, so lid and base meet at the hinge as they did."""
    urdf = HINGE_URDF.replace('scale="0.1 0.02 0.1"', 'scale="0.1 0.003 0.08"').replace(
        'scale="0.1 0.1 0.1"', 'scale="0.1 0.1 0.006"')
    asset = load_object(write_hinge(tmp_path / "flat", urdf))
    pieces, owner = _pieces(asset)
    lay = layout(asset, pieces, owner)
    body, lid = lay.part_of("body"), lay.part_of("lid")
    normal = lay.parts[body].plate
    assert normal is not None and lay.parts[lid].plate is not None
    cages = np.stack([fit_cage(h).vertices for h in pieces])
    waves = np.random.default_rng(1).normal(scale=0.004, size=cages.shape)
    field = piece_field(lay, cages, fit_cage(pieces[0]).faces, hinge=0.1, plate=True)
    moved = field.displacements(waves)
    h = field.hinges[0]
    assert h.parent_field is not None
    rows = np.arange(len(lay.parts[body].points)) != lay.parts[body].origin_rows["base"]  # all but its pivot
    base = lay.parts[body].points[rows]
    design = np.c_[base, np.ones(len(base))]
    flat = np.linalg.lstsq(design, moved[body][rows] @ normal, rcond=None)[0]  # the base's field across it: affine
    np.testing.assert_allclose(design @ flat, moved[body][rows] @ normal, atol=1e-12)
    led = h.share > 0.99
    assert led.sum() >= 2
    at_hinge = np.c_[lay.parts[lid].points[led], np.ones(led.sum())] @ flat
    off = np.abs(moved[lid][led] @ normal - at_hinge)
    bow = np.abs((field.operators[body] @ waves.reshape(-1, 3))[rows] @ normal - design @ flat).max()
    assert off.max() < 0.02 * bow  # within what the rest of its share leaves to its own field
