"""Carrying a deformation of the convex pieces to a whole articulated object.

A deformation is given per *part* (links welded by fixed joints, see
:func:`artiaug.ingest.parts`) as a displacement of a fixed set of points of that
part: its visual vertices, its convex-piece vertices and the frame origins of
its links and of its child parts. :class:`Layout` fixes those points once per
object; :func:`compose` turns displacements into a new :class:`Asset` and new
convex pieces, with

- visual meshes moved vertex by vertex (topology, UVs and materials kept;
  normals recomputed per smoothing group),
- every child part translated so that its joint pivot lands where the parent's
  field takes it (parts stay attached); a sliding part that sits in a slot of
  its parent keeps its fit in it (:class:`Slot`); a revolute axis keeps its direction,
  or, where the layout holds its two axis points (a handle between its ears),
  runs along where the parent's field took them, and where both sit on the parent,
  through them, the joint's origin on that line,
- prismatic travel scaled with the child part's extent along its axis,
- optionally, a revolute child that the deformation turned about its hinge turned
  back to its reference's rest angle (:func:`hinge_turns`),
- a wire-like part (a bucket's wire handle: :func:`wire_like`) moved by one affine map, the
  one nearest its pieces' field, its ends blended into the field of the ears they sit in: it
  keeps its form, and no wave or kink from the fields of the many small pieces along it;
  a plate-like part (a lid, a door: :func:`plate_normal`) moved across its plane by the affine
  function nearest the field's, so it stays flat and its layers (a screen, the panel behind it)
  stay in their order (:func:`stiff`).

:class:`PieceField` is the method's field: each piece's cage deformation,
blended across the pieces of a part with a smooth partition of unity (no seams
at piece borders). Pure computation; everything in the object frame at rest,
metres.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from artiaug.asset import Asset, Link, SurfaceMesh, Visual
from artiaug.decompose.convex import plane_equations, sample_surface, signed_distance_bound
from artiaug.deform.mvc import mean_value_coordinates
from artiaug.ingest import Part, parts
from artiaug.simready import Hull, convex_hull, is_flat, reposed, thickened


@dataclass
class PartPoints:
    """The points of one part whose displacement defines the part's deformation.

    Attributes:
        part: the part (links, top link, joint).
        points: (N, 3) float64, metres: visual vertices, then piece vertices, then link origins,
            then the ends of the axes of the children's hinges, then the anchors of sliding parts,
            then the walls of the slots its sliding children sit in.
        visual_rows: (link, visual index) -> slice of ``points``.
        piece_rows: piece index -> slice of ``points``.
        origin_rows: link name -> row of its frame origin (the part's links and its children's tops).
        axis_rows: joint name -> the rows of two points on the axis of a child's revolute joint, at
            either end of the child's extent along it (where a handle's ends sit in their ears, a
            lid's hinge edge ends); the part's field carries them, and the sample's axis runs
            along them (see :func:`layout`).
        seated: the joints of ``axis_rows`` both of whose points sit on this part (within
            :data:`AXIS_SEAT` of its pieces: a handle's ears, a lid's hinge edge, not a faucet lever's
            top, out in the air): the sample's axis runs through them, its joint origin on that line.
        planar: (link, visual index) -> (N, 3) ``[u, v, 1]``, the in-plane coordinates of the rest
            vertices of each visual that is planar at rest (see :func:`planar_design`).
        anchor_rows: top link name -> row of the anchor of a prismatic part (the centre of its
            visuals' bounding box at rest), in that part and in its parent part: the point where
            :func:`attach` makes the child follow its parent (see :func:`layout`).
        slots: top link name of a sliding child part -> the slots (:class:`Slot`) of this part that bound it,
            one per direction (its axis, and across it).
        wire: whether the part is wire-like (:func:`wire_like`).
        plate: the part's (3,) unit normal where it is plate-like and not wire-like (:func:`plate_normal`),
            else ``None``.
    """

    part: Part
    points: np.ndarray
    visual_rows: dict[tuple[str, int], slice]
    piece_rows: dict[int, slice]
    origin_rows: dict[str, int]
    axis_rows: dict[str, tuple[int, int]] = field(default_factory=dict)
    planar: dict[tuple[str, int], np.ndarray] = field(default_factory=dict)
    anchor_rows: dict[str, int] = field(default_factory=dict)
    slots: dict[str, list[Slot]] = field(default_factory=dict)
    wire: bool = False
    plate: np.ndarray | None = None
    seated: frozenset[str] = frozenset()


AXIS_SEAT = 0.1
"""An end of a child's hinge axis sits on its parent where it lies within this share of the object's diagonal
of one of the parent's pieces (on the shared objects' shots: at most 0.047 for a bucket's ears, a lid's or
a door's hinge ends, and 0.13 to 0.29 for the top of a faucet's lever, whose field there the parent's
pieces only extrapolate)."""


WIRE_RADIUS = 0.08
""":func:`wire_like` looks at the surface around each point within this share of the part's diagonal."""

WIRE_LINE = 0.1
"""Around a point of a wire the surface runs along one line: the second variance of its neighbourhood's
principal axes is under this share of the first (a tube of radius r over a neighbourhood of radius R
gives about 1.5 (r / R)^2; a plate gives about 1)."""

WIRE_SHARE = 0.5
"""A part is wire-like where at least this share of its surface runs along one line."""

WIRE_PIN = 100.0
"""Weight, over a point of a wire's or plate's own field, of a point fully led by its parent (its hinge
share 1: a handle's ends in their ears) in the fit of the part's affine map (:func:`stiff`)."""

PLATE_RATIO = 0.2
"""A part is plate-like where its visual surface's thinnest principal spread is under this share of its
widest. On the shared objects: laptop lids and bases at 0.03 to 0.16, doors at 0.05 to 0.16, scissor legs
at 0.02 to 0.07, drawers at 0.15 to 0.2, three faucet bodies at 0.14 to 0.19; thicker doors at 0.23 to 0.32
and the bodies of buckets, refrigerators, cabinets and microwaves at 0.33 or more are not plates."""


def wire_like(asset: Asset, part: Part, count: int = 2000) -> bool:
    """Whether ``part``'s visual surface is wire-like: around most of its points (:data:`WIRE_SHARE`)
    it runs along one line (:data:`WIRE_LINE`, :data:`WIRE_RADIUS`): a bucket's wire handle, a wire
    frame, a thin leg; not a lid, a blade or a door. ``count`` points sampled over the surface, the
    same ones for the same meshes."""
    meshes = [v.mesh for name in part.links for v in asset.links[name].visuals if len(v.mesh.faces)]
    if not meshes:
        return False
    rows = np.cumsum([0] + [len(m.vertices) for m in meshes])
    vertices = np.concatenate([m.vertices for m in meshes])
    faces = np.concatenate([m.faces + r for m, r in zip(meshes, rows, strict=False)])
    points, _ = sample_surface(vertices, faces, count, np.random.default_rng(0))
    size = float(np.linalg.norm(np.ptp(points, axis=0)))
    if size <= 0:
        return False
    near = cKDTree(points).query_ball_point(points, WIRE_RADIUS * size)
    lengths = np.array([len(n) for n in near])
    around = sparse.csr_matrix((np.ones(lengths.sum()), np.concatenate(near), np.r_[0, np.cumsum(lengths)]),
                               shape=(count, count))
    mean = around @ points / lengths[:, None]
    second = (around @ np.einsum("ni,nj->nij", points, points).reshape(count, 9)).reshape(count, 3, 3)
    spread = np.linalg.eigvalsh(second / lengths[:, None, None] - np.einsum("ni,nj->nij", mean, mean))
    along_one = spread[:, 1] < WIRE_LINE * np.maximum(spread[:, 2], 1e-300)
    return bool(along_one.mean() >= WIRE_SHARE)


def plate_normal(asset: Asset, part: Part) -> np.ndarray | None:
    """(3,) the unit normal of ``part`` where it is plate-like (its visual surface's thinnest principal
    spread, area-weighted, under :data:`PLATE_RATIO` of its widest: a lid, a door, a blade), else None."""
    tris = [v.mesh.vertices[v.mesh.faces] for name in part.links for v in asset.links[name].visuals]
    if not tris:
        return None
    tri = np.concatenate(tris)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if area.sum() <= 0:
        return None
    centres, weight = tri.mean(axis=1), area / area.sum()
    rel = centres - weight @ centres
    spread, axes = np.linalg.eigh((rel * weight[:, None]).T @ rel)
    if spread[0] >= PLATE_RATIO**2 * spread[2]:
        return None
    return axes[:, 0]


@dataclass
class Stiff:
    """How the displacement of a wire-like or plate-like part is made affine (:func:`stiff`).

    Attributes:
        centre, size: the part's rest points' mean (3,) and bounding-box diagonal (metres), the frame
            of the affine map's coordinates.
        design: (N, 4) ``[1, x, y, z]`` of the part's rest points in that frame.
        fit: (4, N + E) weighted least squares from displacements at those points and at the ``ends``
            to the affine map's coefficients.
        kept: (N,) in [0, 1], how much of the field's own displacement each point keeps: its hinge
            share (a handle's ends in their ears, a lid's hinge edge on its base go on following the
            parent), and 1 at the part's pivot (its top frame origin, on the joint axis, often between
            a handle's ends, away from any of its surface; :func:`attach` seats the part by it).
        normal: ``None`` for a wire, whose every component is made affine; a plate's (3,) unit
            normal, along which alone its displacement is (it keeps flat, its shape in its plane is
            the field's).
        parent: the index of the parent part (``None`` for the root).
        ends: the E rows of the parent's points that the map carries exactly where the parent's
            field does: a wire's two hinge axis ends (:attr:`PartPoints.axis_rows`), or none.
    """

    centre: np.ndarray
    size: float
    design: np.ndarray
    fit: np.ndarray
    kept: np.ndarray
    normal: np.ndarray | None = None
    parent: int | None = None
    ends: tuple[int, ...] = ()

    def _data(self, displacements: np.ndarray) -> np.ndarray:
        """What of (K, W) ``displacements`` is made affine: all of a wire's, a plate's (K, 1) normal component."""
        if self.normal is None:
            return displacements
        assert displacements.shape[1] == 3, "a plate's normal component needs x, y and z"
        return displacements @ self.normal[:, None]

    def _back(self, displacements: np.ndarray, change: np.ndarray) -> np.ndarray:
        """``displacements`` plus ``change`` of what :meth:`_data` takes of them."""
        return displacements + change if self.normal is None else displacements + change @ self.normal[None, :]

    def coefficients(self, displacements: np.ndarray, parent: np.ndarray | None) -> np.ndarray:
        """(4, W') the affine map nearest (N, W) ``displacements`` (metres) as above; ``parent`` the
        parent part's displacements (read where there are ``ends``)."""
        held = parent[list(self.ends)] if self.ends and parent is not None else displacements[:0]
        return self.fit @ np.concatenate([self._data(displacements), self._data(held)])

    def __call__(self, displacements: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
        """(N, W) ``displacements`` made the affine map of ``coefficients`` but where :attr:`kept`."""
        data = self._data(displacements)
        return self._back(displacements, (1.0 - self.kept)[:, None] * (self.design @ coefficients - data))

    def correction(self, points: np.ndarray, raw: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
        """(K, W) what the part's making affine changes at other (K, 3) rest ``points`` (a child's, near
        its hinge) where its own field gives them (K, W) ``raw`` displacements."""
        design = np.c_[np.ones(len(points)), (points - self.centre) / self.size]
        return self._back(np.zeros_like(raw), design @ coefficients - self._data(raw))


def stiff(points: np.ndarray, share: np.ndarray, pivot: int, normal: np.ndarray | None = None,
          parent: int | None = None, ends: tuple[int, ...] = (), end_points: np.ndarray | None = None) -> Stiff:
    """The :class:`Stiff` of a part with (N, 3) rest ``points``, its hinge ``share`` (N,) and its ``pivot``
    row: the affine displacement (or, with a plate's ``normal``, the affine displacement along it)
    nearest the field's in least squares, each point weighted 1 + :data:`WIRE_PIN` x its share (so that
    the map meets the parent's field where the two are blended), the pivot 0, among those that carry
    the ``parent``'s rows ``ends`` (at rest (E, 3) ``end_points``) exactly where its field does, so a
    wire's ends stay on the axis through them wherever the parent takes it.
    """
    at = np.zeros((0, 3)) if end_points is None else end_points
    centre, size = points.mean(axis=0), max(float(np.linalg.norm(np.ptp(points, axis=0))), 1e-12)
    design = np.c_[np.ones(len(points)), (points - centre) / size]
    held = np.c_[np.ones(len(at)), (at - centre) / size]
    weight = 1.0 + WIRE_PIN * share
    weight[pivot] = 0.0
    # the least squares with equality constraints, through its KKT system
    kkt = np.block([[design.T @ (design * weight[:, None]), held.T], [held, np.zeros((len(at), len(at)))]])
    inverse = np.linalg.pinv(kkt, rcond=1e-12)
    fit = np.c_[inverse[:4, :4] @ (design * weight[:, None]).T, inverse[:4, 4:]]
    kept = share.copy()
    kept[pivot] = 1.0
    return Stiff(centre, size, design, fit, kept, normal, parent, tuple(ends))


SLOT_GAP = 0.25
"""A parent part bounds a sliding child along a direction (a :class:`Slot`) where its walls lie on both
sides of the child, each within this share of the child's extent along that direction from the
child's side."""


@dataclass(frozen=True)
class Slot:
    """Two walls of a parent part that bound a sliding child part along one direction: across its
    axis, the parent's pieces met from the child's anchor on either side (a drawer's shelves below
    and above it, its cabinet's sides); along its axis, the piece met behind it (a cabinet's back)
    and, on the open side, the mouth of the slot (the front edges of the pieces that bound it across).

    The parent's field moves the two walls; :func:`attach` gives the child, along ``direction``, the
    affine map that takes the rest walls to the moved ones (the child keeps its fit, its gaps scaled
    with the slot) in place of the affine part of its own displacement along ``direction`` (scale,
    shift and the shear that would tilt it in the slot), whose other part (its change of shape) it
    keeps. A drawer's own field and its cabinet's come from different pieces, and where they disagree
    the drawer would otherwise sink into a shelf or stand out of the cabinet's front.

    Attributes:
        direction: (3,) unit vector, object frame: the joint's axis or one across it.
        lower: rows of the parent part's points that make the wall on the side against ``direction``
            (a wall stands where their mean is); ``upper`` the wall along it.
    """

    direction: np.ndarray
    lower: tuple[int, ...]
    upper: tuple[int, ...]


@dataclass
class Layout:
    """An object, its convex pieces and the points of every part; see :func:`layout`.

    Attributes:
        asset: the object at rest.
        pieces: convex pieces, object frame at rest, metres.
        piece_link: link name of each piece.
        parts: the part tree, root first, parents before children.
        frames: (4, 4) rest pose of every link frame in the object frame.
    """

    asset: Asset
    pieces: list[Hull]
    piece_link: list[str]
    parts: list[PartPoints]
    frames: dict[str, np.ndarray]

    def part_of(self, link: str) -> int:
        return next(i for i, p in enumerate(self.parts) if link in p.part.links)


def layout(asset: Asset, pieces: list[Hull], piece_link: list[str], axis_span: float = 0.0) -> Layout:
    """The :class:`Layout` of ``asset`` with ``pieces`` (each on the link named in ``piece_link``).

    With ``axis_span`` > 0, every revolute child part whose visuals span at least ``axis_span``
    of their bounding-box diagonal along its axis (a bucket handle between its ears, a lid along
    its hinge; not a scissor blade, thin along its screw) gets two axis points at the ends of
    that span, carried by the parent part's field (``axis_rows``): a sample's axis then runs
    along where the parent took them and, where both sit on the parent (``seated``), through
    them, so the child stays seated at both ends however the parent was deformed.

    Each moving part is looked at once for being wire-like (:func:`wire_like`, ``wire``) and any
    part, where it is not, for being plate-like (:func:`plate_normal`, ``plate``).

    A prismatic child part is attached where it sits, not at its joint's origin: its anchor (the
    centre of its visuals at rest) is a point of the child and of its parent (``anchor_rows``).
    A sliding joint's origin can lie anywhere on its axis (PartNet-Mobility often puts it at the
    object's origin, far from a drawer), and a cage field far outside its pieces extrapolates
    without bound; where the part sits, the parent's field is the one that shapes its slot.
    Where the parent's pieces bound the part on both sides across its axis (:data:`SLOT_GAP`), it
    sits in a slot: the walls around it (across its axis and along it) are points of the parent too
    (``slots``), and the part keeps its fit between them (:class:`Slot`).
    """
    frames = asset.link_transforms()
    tree = parts(asset)
    flat = 1e-9 * asset.bbox_diagonal()  # the exporter's own test of a planar visual (make_sim_ready)
    out = []
    for part in tree:
        chunks, visual_rows, piece_rows, origin_rows, axis_rows, planar, row = [], {}, {}, {}, {}, {}, 0
        for name in part.links:
            for k, visual in enumerate(asset.links[name].visuals):
                chunks.append(visual.mesh.vertices)
                visual_rows[(name, k)] = slice(row, row + len(visual.mesh.vertices))
                row += len(visual.mesh.vertices)
                if is_flat(visual.mesh.vertices, flat):
                    planar[(name, k)] = planar_design(visual.mesh.vertices)
        for m, (hull, link) in enumerate(zip(pieces, piece_link, strict=True)):
            if link in part.links:
                chunks.append(hull.vertices)
                piece_rows[m] = slice(row, row + len(hull.vertices))
                row += len(hull.vertices)
        for name in [*part.links, *(tree[c].top for c in part.children)]:
            chunks.append(frames[name][:3, 3][None])
            origin_rows[name] = row
            row += 1
        seated = set()
        for c in part.children:
            ends = _axis_ends(asset, tree[c], frames, axis_span) if axis_span > 0 else None
            if ends is not None:
                chunks.append(ends)
                axis_rows[str(tree[c].joint)] = (row, row + 1)
                row += 2
                if piece_rows and _sits(ends, [pieces[m] for m in piece_rows], AXIS_SEAT * asset.bbox_diagonal()):
                    seated.add(str(tree[c].joint))
        anchor_rows, anchors, slots = {}, {}, {}
        for sliding in [part, *(tree[c] for c in part.children)]:
            anchor = _anchor(asset, sliding)
            if anchor is not None:
                chunks.append(anchor[None])
                anchor_rows[sliding.top], anchors[sliding.top] = row, anchor
                row += 1
        held = {m: pieces[m] for m in piece_rows}
        for child in (tree[c] for c in part.children):
            if child.top not in anchors or not any(link in child.links for link in piece_link):
                continue
            slots[child.top] = []
            for direction, sides in _slot_walls(asset, held, child, anchors[child.top], frames):
                walls = []
                for side in sides:
                    if isinstance(side, np.ndarray):  # a point a ray met: a point of the part
                        chunks.append(side[None])
                        walls.append((row,))
                        row += 1
                    else:  # vertices of the part's pieces
                        walls.append(tuple(piece_rows[m].start + k for m, k in side))
                slots[child.top].append(Slot(direction, *walls))
        wire = part.joint is not None and wire_like(asset, part)
        out.append(PartPoints(part, np.concatenate(chunks), visual_rows, piece_rows, origin_rows, axis_rows,
                              planar, anchor_rows, {t: s for t, s in slots.items() if s}, wire,
                              None if wire else plate_normal(asset, part), frozenset(seated)))
    return Layout(asset, pieces, list(piece_link), out, frames)


def outside(points: np.ndarray, hulls: list[Hull]) -> np.ndarray:
    """(N, H) the distance bound (metres) of each of (N, 3) ``points`` outside each of ``hulls``, 0 inside."""
    return np.stack([np.maximum(signed_distance_bound(points, plane_equations(h)), 0.0) for h in hulls], axis=1)


def _sits(points: np.ndarray, hulls: list[Hull], reach: float) -> bool:
    """Whether every one of (K, 3) ``points`` lies within ``reach`` metres of one of ``hulls``."""
    return bool((outside(points, hulls).min(axis=1) <= reach).all())


def _anchor(asset: Asset, part: Part) -> np.ndarray | None:
    """(3,) the centre of the bounding box of prismatic ``part``'s visuals at rest, object frame, metres;
    None for a part on another joint (or none), or with no visuals."""
    joint = asset.joint(part.joint) if part.joint else None
    vertices = [v.mesh.vertices for name in part.links for v in asset.links[name].visuals]
    if joint is None or joint.type != "prismatic" or not vertices:
        return None
    stacked = np.concatenate(vertices)
    return (stacked.min(axis=0) + stacked.max(axis=0)) / 2


Wall = np.ndarray | list[tuple[int, int]]
"""One wall of a slot as :func:`_slot_walls` finds it: a (3,) point where a ray met a piece, or the
(piece, vertex) pairs of the vertices that make it."""


def _slot_walls(asset: Asset, hulls: dict[int, Hull], child: Part, anchor: np.ndarray,
                frames: dict[str, np.ndarray]) -> list[tuple[np.ndarray, tuple[Wall, Wall]]]:
    """The slot of the parent's convex ``hulls`` (piece index -> hull) around sliding part ``child``, whose
    anchor (:func:`_anchor`) is ``anchor`` (3,): (direction (3,), (the wall against it, the wall along
    it)) for its axis and two directions across it, object frame (see :class:`Slot`); a direction where
    the walls do not bound the child within :data:`SLOT_GAP` of its extent is left out, and the axis too
    where none across it is kept."""
    joint = asset.joint(child.joint) if child.joint else None
    assert joint is not None  # a sliding part
    axis = frames[child.top][:3, :3] @ joint.axis
    axis = axis / np.linalg.norm(axis)
    vertices = np.concatenate([v.mesh.vertices for name in child.links for v in asset.links[name].visuals])
    planes = {m: plane_equations(h) for m, h in hulls.items()}

    def fits(direction: np.ndarray, low: float, high: float) -> bool:
        along = (vertices - anchor) @ direction
        reach = SLOT_GAP * float(np.ptp(along))
        return abs(along.min() - low) <= reach and abs(high - along.max()) <= reach

    out: list[tuple[np.ndarray, tuple[Wall, Wall]]] = []
    bounding: set[int] = set()
    for direction in _across(axis):
        lower, upper = _ray_entry(planes, anchor, -direction), _ray_entry(planes, anchor, direction)
        if lower is None or upper is None or not fits(direction, -lower[0], upper[0]):
            continue
        bounding |= {lower[1], upper[1]}
        out.append((direction, (anchor - lower[0] * direction, anchor + upper[0] * direction)))
    if not out:
        return out
    sides: list[Wall] = []
    for sign in (-1.0, 1.0):
        met = _ray_entry(planes, anchor, sign * axis)
        if met is not None:
            sides.append(anchor + sign * met[0] * axis)
            continue
        mouth = []  # the open side: the edges of the bounding pieces on that side
        for m in sorted(bounding):
            along = sign * hulls[m].vertices @ axis
            mouth += [(m, int(k)) for k in np.flatnonzero(along >= along.max() - 1e-9 * (1 + abs(along.max())))]
        sides.append(mouth)
    low, high = (float(np.mean([hulls[m].vertices[k] @ axis for m, k in side])) if isinstance(side, list)
                 else float(side @ axis) for side in sides)
    if fits(axis, low - anchor @ axis, high - anchor @ axis):
        out.insert(0, (axis, (sides[0], sides[1])))
    return out


def _across(axis: np.ndarray) -> list[np.ndarray]:
    """Two unit vectors across unit ``axis`` (3,), orthogonal to it and to each other: the object axis
    least aligned with it made orthogonal to it, and their cross product (for an axis along an object
    axis, the two other object axes)."""
    first, second = np.argsort(np.abs(axis), kind="stable")[:2]
    seed = np.eye(3)[min(first, second)]
    u = seed - (seed @ axis) * axis
    u /= np.linalg.norm(u)
    return [u, np.cross(axis, u)]


def _ray_entry(planes: dict[int, np.ndarray], origin: np.ndarray, direction: np.ndarray
               ) -> tuple[float, int] | None:
    """(metres along the ray from ``origin`` (3,) in unit ``direction`` (3,) to where it first enters one
    of the convex solids given by (F, 4) ``planes`` (see :func:`plane_equations`), that solid's key);
    None where it enters none, or starts inside one."""
    best = None
    for key, plane in planes.items():
        rate, room = plane[:, :3] @ direction, plane[:, 3] - plane[:, :3] @ origin
        if np.any((np.abs(rate) <= 1e-12) & (room < 0)):  # parallel to a face it lies outside of
            continue
        enter, leave = rate < -1e-12, rate > 1e-12
        near = float(np.max(room[enter] / rate[enter], initial=0.0))
        far = float(np.min(room[leave] / rate[leave], initial=np.inf))
        if near <= 0.0 or near > far:  # from inside, or past it
            continue
        if best is None or near < best[0]:
            best = (near, key)
    return best


def _axis_ends(asset: Asset, child: Part, frames: dict[str, np.ndarray], axis_span: float) -> np.ndarray | None:
    """(2, 3) the points of ``child``'s revolute axis at either end of its visuals' extent along it,
    object frame, metres; None for another joint type or a child thinner than ``axis_span`` of its
    diagonal along its axis."""
    joint = asset.joint(child.joint) if child.joint else None
    if joint is None or joint.type not in ("revolute", "continuous"):
        return None
    vertices = np.concatenate([v.mesh.vertices for name in child.links for v in asset.links[name].visuals]
                              + [np.zeros((0, 3))])
    if not len(vertices):
        return None
    frame = frames[child.top]
    axis = frame[:3, :3] @ joint.axis
    axis = axis / np.linalg.norm(axis)
    along = (vertices - frame[:3, 3]) @ axis
    if along.max() - along.min() < axis_span * float(np.linalg.norm(np.ptp(vertices, axis=0))):
        return None
    return frame[:3, 3] + np.outer([along.min(), along.max()], axis)


def _normals(mesh: SurfaceMesh, vertices: np.ndarray) -> np.ndarray:
    """(N, 3) unit normals of ``mesh``'s normal slots for new ``vertices``: each slot averages the
    (area-weighted) face normals of the faces that use it, so smoothing groups and hard edges stay."""
    if not len(mesh.normals):
        return mesh.normals
    tri = vertices[mesh.faces]
    face_normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    acc = np.zeros_like(mesh.normals)
    used = mesh.face_normals >= 0
    for k in range(3):
        rows = used[:, k]
        np.add.at(acc, mesh.face_normals[rows, k], face_normal[rows])
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    return np.where(length > 1e-300, acc / np.maximum(length, 1e-300), mesh.normals)


def attach(lay: Layout, displacements: list[np.ndarray]) -> list[np.ndarray]:
    """Displacements with every child part translated so its pivot follows its parent's field.

    ``displacements[p]`` is (N_p, 3) for ``lay.parts[p].points``; parents come first. A prismatic
    child follows its parent at its anchor (see :func:`layout`), and its frame origin moves with
    that anchor.
    """
    out = [np.asarray(d, np.float64).copy() for d in displacements]
    for p, pp in enumerate(lay.parts):
        for c in pp.part.children:
            child = lay.parts[c]
            top = child.part.top
            for slot in pp.slots.get(top, ()):
                _fit(pp, out[p], child, out[c], slot)
            if top in child.anchor_rows:
                out[c][child.origin_rows[top]] = out[c][child.anchor_rows[top]]
                shift = out[p][pp.anchor_rows[top]] - out[c][child.anchor_rows[top]]
            else:
                shift = out[p][pp.origin_rows[top]] - out[c][child.origin_rows[top]]
            out[c] += shift
    return out


def _fit(parent: PartPoints, up: np.ndarray, child: PartPoints, own: np.ndarray, slot: Slot) -> None:
    """Give sliding ``child`` (its displacements ``own``, changed in place) the affine map along the slot's
    direction that takes ``slot``'s rest walls to where ``parent``'s displacements ``up`` move them, in
    place of the affine part of ``own``'s component along it (an affine function of the rest position,
    least squares over the child's piece vertices, the points collision work reads too: its shear,
    which would tilt it in the slot, goes with it); the parent's anchor row of the child moves so that
    :func:`attach` then places the child where that map takes it, its own non-affine part kept.
    Linear in the displacements."""
    u, lower, upper = slot.direction, list(slot.lower), list(slot.upper)
    top = child.part.top
    anchor = parent.points[parent.anchor_rows[top]]
    low, high = parent.points[lower].mean(axis=0) @ u, parent.points[upper].mean(axis=0) @ u
    moved_low = up[lower].mean(axis=0) @ u
    rate = (up[upper].mean(axis=0) @ u - moved_low) / (high - low)
    offsets = child.points - anchor
    rows = np.concatenate([np.arange(r.start, r.stop) for r in child.piece_rows.values()])
    design = np.column_stack([np.ones(len(rows)), offsets[rows]])
    shift, *slope = np.linalg.lstsq(design, own[rows] @ u, rcond=None)[0]
    own += np.outer(rate * (offsets @ u) - shift - offsets @ np.array(slope), u)
    row = parent.anchor_rows[top]
    wall = moved_low + rate * (anchor @ u - low)  # where the slot's map takes the anchor
    up[row] += u * (wall + own[child.anchor_rows[top]] @ u - up[row] @ u)


def compose(lay: Layout, displacements: list[np.ndarray], min_thickness: float = 2e-3,
            name: str | None = None, limits: dict[str, tuple[float, float]] | None = None,
            visuals: bool = True, unturn: bool = False) -> tuple[Asset, list[Hull]]:
    """The object and its convex pieces deformed by per-part ``displacements`` (see :func:`attach`).

    Returns the new asset (meshes in its object frame at rest, joints moved with
    the geometry, limits from ``limits`` where given, else prismatic travel scaled
    with the child part's extent) and its pieces (object frame, convex hulls of the
    moved piece vertices, thickened to ``min_thickness`` metres). With ``visuals``
    False the links keep the reference's visual meshes unmoved and each piece is its
    thickened vertices with no faces (for collision work in MuJoCo, which reads only
    the pieces, as convex hulls of their vertices, and the joints). With ``unturn``, every revolute
    child the displacements turn about its hinge is turned back (:func:`hinge_turns`, :func:`unturned`).
    """
    moved = attach(lay, displacements)
    asset = lay.asset
    links: dict[str, Link] = {}
    pieces: list[Hull | None] = [None] * len(lay.pieces)
    origin: dict[str, np.ndarray] = {}
    axes: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    seated = set()
    for pp, disp in zip(lay.parts, moved, strict=True):
        new = pp.points + disp
        seated |= pp.seated
        for joint_name, (a, b) in pp.axis_rows.items():
            axes[joint_name] = (new[a], new[b])
        for link_name in pp.part.links:
            link = asset.links[link_name]
            if visuals:
                meshes = []
                for k, visual in enumerate(link.visuals):
                    vertices = new[pp.visual_rows[(link_name, k)]]
                    design = pp.planar.get((link_name, k))
                    if design is not None:  # back onto a plane: the moved vertices' affine fit
                        vertices = design @ np.linalg.lstsq(design, vertices, rcond=None)[0]
                    mesh = replace(visual.mesh.with_vertices(vertices), normals=_normals(visual.mesh, vertices))
                    meshes.append(Visual(visual.name, mesh, visual.source))
                link = Link(link.name, meshes, link.label, link.motion)
            links[link_name] = link
            origin[link_name] = new[pp.origin_rows[link_name]]
        for m, rows in pp.piece_rows.items():
            pieces[m] = (convex_hull(new[rows], min_thickness) if visuals
                         else Hull(thickened(new[rows], min_thickness), np.zeros((0, 3), dtype=np.int64)))
    for joint in asset.joints:
        ends = axes.get(joint.name) if joint.name in seated else None
        if ends is not None and np.linalg.norm(ends[1] - ends[0]) > 1e-12:  # the pivot onto the line through them
            u = (ends[1] - ends[0]) / np.linalg.norm(ends[1] - ends[0])
            origin[joint.child] = ends[0] + u * ((origin[joint.child] - ends[0]) @ u)
    frames = {}
    for link_name, pose in lay.frames.items():
        frames[link_name] = pose.copy()
        if link_name != asset.root:  # the root frame is the object frame
            frames[link_name][:3, 3] = origin[link_name]
    joints = []
    for joint in asset.joints:
        change = {"origin": np.linalg.inv(frames[joint.parent]) @ frames[joint.child]}
        ends = axes.get(joint.name)
        if ends is not None and np.linalg.norm(ends[1] - ends[0]) > 1e-12:
            # through the two axis points the parent's field moved, in the child frame (whose rotation is kept)
            along = frames[joint.child][:3, :3].T @ (ends[1] - ends[0])
            change["axis"] = along / np.linalg.norm(along)
        if limits and joint.name in limits:
            change.update(lower=limits[joint.name][0], upper=limits[joint.name][1])
        elif joint.type == "prismatic":
            ratio = _extent_ratio(lay, moved, joint.child, lay.frames[joint.child][:3, :3] @ joint.axis)
            change.update(lower=joint.lower * ratio, upper=joint.upper * ratio)
        joints.append(replace(joint, **change))
    ordered = {n: links[n] for n in asset.links}
    out = Asset(name or asset.name, ordered, joints, asset.object_id, asset.category, asset.source, dict(asset.meta))
    hulls = [p if p is not None else h for p, h in zip(pieces, lay.pieces, strict=True)]
    return unturned(out, hulls, lay.piece_link, hinge_turns(lay, moved)) if unturn else (out, hulls)


def hinge_turns(lay: Layout, displacements: list[np.ndarray]) -> dict[str, float]:
    """Revolute joint -> the angle (radians, in the joint's sense) by which per-part ``displacements``
    turn its child part about its axis relative to its parent part.

    PartNet-Mobility stores each object at its own rest angle (one pair of scissors
    open, another shut), and a deformation towards another object can carry some of
    that angle: the blade of an open pair turned towards shut. Such a sample at
    joint value q shows its parts as the reference shows them at q + turn.

    Each part's angle about the (object-frame, rest) axis is the least-squares 2-D rotation
    between the rest and moved vertices of its convex pieces, each set about its own centroid,
    projected on the plane normal to the axis; the points correspond one to one, so even a part
    round about its axis has a well-defined angle. A joint whose child or parent has no pieces
    is left out.
    """
    turns: dict[str, float] = {}
    for c, child in enumerate(lay.parts):
        joint = lay.asset.joint(child.part.joint) if child.part.joint else None
        if joint is None or joint.type != "revolute":
            continue
        axis = lay.frames[child.part.top][:3, :3] @ joint.axis
        axis = axis / np.linalg.norm(axis)
        basis = np.linalg.svd(np.eye(3) - np.outer(axis, axis))[0][:, :2]
        if np.linalg.det(np.column_stack([basis, axis])) < 0:
            basis = basis[:, ::-1]
        angles = []
        for p in (c, lay.part_of(joint.parent)):
            rows = [np.arange(s.start, s.stop) for s in lay.parts[p].piece_rows.values()]
            if rows:
                rows = np.concatenate(rows)
                angles.append(_turn(lay.parts[p].points[rows], lay.parts[p].points[rows] + displacements[p][rows],
                                    basis))
        if len(angles) == 2:
            turns[joint.name] = angles[0] - angles[1]
    return turns


def _turn(before: np.ndarray, after: np.ndarray, basis: np.ndarray) -> float:
    """The least-squares rotation angle (radians) from (N, 3) ``before`` to ``after``, each about its
    centroid, in the plane of the (3, 2) orthonormal ``basis`` (positive from its first column to its second)."""
    x = (before - before.mean(axis=0)) @ basis
    y = (after - after.mean(axis=0)) @ basis
    return float(np.arctan2(np.sum(x[:, 0] * y[:, 1] - x[:, 1] * y[:, 0]), np.sum(x * y)))


def unturned(asset: Asset, pieces: list[Hull], piece_link: list[str], turns: dict[str, float]
             ) -> tuple[Asset, list[Hull]]:
    """``asset`` and its ``pieces`` (object frame at rest) with the child of every revolute joint in
    ``turns`` (see :func:`hinge_turns`) turned back about its axis by its turn, parents first:
    the rest moved to the state that shows the parts as the reference shows them at rest, the limits
    kept, so they bound the same orientations of the part relative to its parent as the reference's do."""
    for joint in asset.joints:
        turn = turns.get(joint.name, 0.0)
        if joint.type != "revolute" or abs(turn) < 1e-9:
            continue
        asset, pieces = reposed(asset, pieces, piece_link, joint.name, -turn)
        asset = asset.with_limits({joint.name: (joint.lower, joint.upper)})
    return asset, pieces


def planar_design(rest: np.ndarray) -> np.ndarray:
    """(N, 3) ``[u, v, 1]``: in-plane coordinates of the (N, 3) ``rest`` vertices of a planar visual.

    :func:`compose` puts such a visual's moved vertices back onto a plane, the least-squares
    affine image of these coordinates. A planar visual (a screen, a label, a panel drawn as both
    faces of a few large triangles) must stay planar: the field bends it between its vertices,
    and where its two sides are triangulated differently a bent sheet pokes its back (another
    material) through its front.
    """
    centre = rest.mean(axis=0)
    basis = np.linalg.svd(rest - centre, full_matrices=False)[2][:2]
    return np.column_stack([(rest - centre) @ basis.T, np.ones(len(rest))])


def _extent_ratio(lay: Layout, moved: list[np.ndarray], link: str, axis: np.ndarray) -> float:
    """New over old extent of ``link``'s part along the (3,) object-frame ``axis``."""
    p = lay.part_of(link)
    pp = lay.parts[p]
    rows = np.concatenate([np.arange(s.start, s.stop) for s in pp.visual_rows.values()] or [np.zeros(0, int)])
    if not len(rows):
        return 1.0
    axis = axis / np.linalg.norm(axis)
    before = pp.points[rows] @ axis
    after = (pp.points[rows] + moved[p][rows]) @ axis
    span = before.max() - before.min()
    return float((after.max() - after.min()) / span) if span > 1e-12 else 1.0


@dataclass
class Hinge:
    """How a child part's points near its hinge follow the parent part's field.

    Attributes:
        child, parent: part indices.
        share: (N_child,) weight of the parent's field at each child point, in [0, 1]
            (0 at the child's pivot row, which :func:`attach` reads).
        child_pivot, parent_pivot: the rows of the child's top frame origin in the child's and
            the parent's points.
        rows: where the parent's field is made affine (:class:`Stiff`), the child's rows the parent leads
            in part (share > 0), and ``parent_field`` (K, 42 M) the parent's own field there, so that
            they follow what the parent's field was made; else empty, and ``parent_field`` ``None``.
    """

    child: int
    parent: int
    share: np.ndarray
    child_pivot: int
    parent_pivot: int
    rows: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    parent_field: sparse.csr_matrix | None = None


@dataclass
class PieceField:
    """The blended cage field of every part: displacement = ``operators[p] @ offsets``, then
    each hinge's correction (see :func:`piece_field`).

    Attributes:
        operators: per part, sparse (N_p, 42 * M) float64: row i holds
            sum_m w_m(x_i) Phi_m(x_i) over the pieces m of the part, where Phi_m are the
            mean value coordinates in piece m's cage and w_m a partition of unity; a child
            part's rows near its hinge mix in the parent's pieces by the hinge's share.
        cages: (M, 42, 3) cage vertices of every piece, metres.
        hinges: the revolute children whose hinge regions follow their parents, parents first.
        stiff: per part, how its displacement is made affine (:class:`Stiff`) where it is wire-like
            or plate-like and the field makes it so, else ``None`` (empty: none anywhere).
        points: per part, its (N_p, 3) rest points (:attr:`PartPoints.points`).
    """

    operators: list[sparse.csr_matrix]
    cages: np.ndarray
    hinges: list[Hinge] = field(default_factory=list)
    stiff: list[Stiff | None] = field(default_factory=list)
    points: list[np.ndarray] = field(default_factory=list)

    def displacements(self, offsets: np.ndarray) -> list[np.ndarray]:
        """Per part (N_p, 3) displacements for cage vertex ``offsets`` (M, 42, 3), metres; the field moves
        each coordinate alike, so (M, 42, W) ``offsets`` give (N_p, W) columns moved alike.

        A hinged child's rows away from its hinge are its own field translated so that its pivot
        goes where the parent's field takes it (s = 0), its hinge rows the parent's field (s = 1),
        mixed in between, so :func:`attach` then has only the parent's own translation to add. A
        wire-like or plate-like part's displacements are then made affine (:attr:`stiff`).
        """
        offsets = np.asarray(offsets, np.float64)
        flat = offsets.reshape(-1, offsets.shape[-1])
        out = [op @ flat for op in self.operators]
        hinged = {h.child: h for h in self.hinges}
        shifts: dict[int, np.ndarray] = {}
        affine: dict[int, np.ndarray] = {}
        for c in range(len(out)):  # parents first
            h = hinged.get(c)
            if h is not None:
                shift = out[h.parent][h.parent_pivot] - out[c][h.child_pivot]
                out[c] = out[c] + (1.0 - h.share)[:, None] * shift
                if h.parent in shifts:  # the parent's own translation, where the hinge sits, for the parent-led rows
                    up = hinged[h.parent]
                    out[c] = out[c] + h.share[:, None] * ((1.0 - up.share[h.parent_pivot]) * shifts[h.parent])
                if h.parent_field is not None:  # the parent-led rows follow the parent's field as it was made affine
                    parent = self.stiff[h.parent]
                    assert parent is not None  # a hinge keeps the parent's field only where it is (piece_field)
                    change = parent.correction(self.points[c][h.rows], h.parent_field @ flat, affine[h.parent])
                    out[c][h.rows] += h.share[h.rows, None] * change
                shifts[c] = shift
            made = self.stiff[c] if self.stiff else None
            if made is not None:
                affine[c] = made.coefficients(out[c], out[made.parent] if made.parent is not None else None)
                out[c] = made(out[c], affine[c])
        return out


def blend_weights(points: np.ndarray, pieces: list[Hull], width: float) -> np.ndarray:
    """(N, M) smooth partition of unity over ``pieces`` for (N, 3) ``points``.

    w_m is proportional to exp(-((d_m - d_min) / width)^2), with d_m the distance
    bound of the point outside piece m (0 inside) and d_min the smallest over the
    pieces: every point is led by the pieces that hold it, the fields of
    touching pieces mix over about ``width`` metres, and a point outside every
    piece still gets weights summing to 1.
    """
    if not pieces:
        return np.zeros((len(points), 0))
    dist = outside(points, pieces)
    w = np.exp(-(((dist - dist.min(axis=1, keepdims=True)) / max(width, 1e-12)) ** 2))
    w[w < 1e-6] = 0.0
    return w / w.sum(axis=1, keepdims=True)


def _operator(points: np.ndarray, ids: list[int], weights: np.ndarray, cages: np.ndarray, faces: np.ndarray,
              columns: int, chunk: int) -> sparse.csr_matrix:
    """Sparse (N, columns) rows sum_j weights[i, j] Phi_{ids[j]}(points[i]) (mean value coordinates)."""
    nv = cages.shape[1]
    data, rows, cols = [np.zeros(0)], [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    for j, m in enumerate(ids):
        sel = np.flatnonzero(weights[:, j] > 0)
        for start in range(0, len(sel), chunk):
            part = sel[start:start + chunk]
            phi = mean_value_coordinates(points[part], cages[m], faces) * weights[part, j, None]
            rows.append(np.repeat(part, nv))
            cols.append(np.tile(np.arange(nv) + m * nv, len(part)))
            data.append(phi.reshape(-1))
    return sparse.csr_matrix((np.concatenate(data), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(len(points), columns))


def parent_part(lay: Layout, child: int) -> int | None:
    """The index of the part whose children include part ``child`` (``None`` for the root part)."""
    return next((p for p, q in enumerate(lay.parts) if child in q.part.children), None)


def hinge_share(lay: Layout, child: int, radius: float) -> np.ndarray:
    """(N_child,) how much each point of revolute child part ``child`` follows its parent's field:
    exp(-(a / r)^2) exp(-(b / r)^2), with a the distance to the joint axis, b the distance bound
    to the nearest piece of the parent part and r = ``radius`` metres; 0 at the pivot row.

    A bucket handle's ends in their ears, a lid's hinge edge along its base, a blade's boss at
    its screw move with the part they turn in, so the pair fits together at every angle as it
    does in the reference; the rest of the child keeps its own deformation.
    """
    pp = lay.parts[child]
    joint = lay.asset.joint(pp.part.joint) if pp.part.joint else None
    parent = parent_part(lay, child)
    share = np.zeros(len(pp.points))
    if joint is None or joint.type not in ("revolute", "continuous") or parent is None or radius <= 0:
        return share
    parent_pieces = [lay.pieces[m] for m in lay.parts[parent].piece_rows]
    if not parent_pieces:
        return share
    frame = lay.frames[pp.part.top]
    axis = frame[:3, :3] @ joint.axis
    axis = axis / np.linalg.norm(axis)
    rel = pp.points - frame[:3, 3]
    off_axis = np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1)
    near = outside(pp.points, parent_pieces).min(axis=1)
    share = np.exp(-(off_axis / radius) ** 2 - (near / radius) ** 2)
    share[share < 1e-6] = 0.0
    share[pp.origin_rows[pp.part.top]] = 0.0
    return share


def piece_field(lay: Layout, cages: np.ndarray, faces: np.ndarray, blend: float = 0.03, hinge: float = 0.0,
                chunk: int = 4096, carried: Collection[int] = (), wire: bool = False,
                plate: bool = False) -> PieceField:
    """The :class:`PieceField` of ``lay`` for piece ``cages`` (M, 42, 3) metres with cage ``faces``.

    The blend width is ``blend`` times each part's bounding-box diagonal. With ``hinge`` > 0,
    the points of each revolute child near its axis and its parent follow the parent's field
    (:func:`hinge_share`, radius ``hinge`` times the object's diagonal). The ``carried`` pieces
    (a button no other shot has) lead no point: theirs follow the part's other pieces, the one they
    sit on first, unless the part has no other. With ``wire``, a wire-like part
    (:attr:`PartPoints.wire`) moves by the affine map nearest what the pieces give it that carries its
    hinge axis's two ends where the parent's field does, its ends blended into its parent's field by
    their hinge share; with ``plate``, a plate-like part (:attr:`PartPoints.plate`) moves along its
    normal by the affine function nearest the pieces' (so it stays flat), blended alike (:func:`stiff`).
    A plate's displacements need the three coordinates together, so :meth:`PieceField.displacements`
    then takes (M, 42, 3) offsets only.
    """
    columns = cages.shape[1] * len(lay.pieces)
    radius = hinge * lay.asset.bbox_diagonal()
    operators, hinges, stiffened = [], [], []
    for c, pp in enumerate(lay.parts):
        ids = _leading(pp, carried)
        share = hinge_share(lay, c, radius)
        up_part, pivot = parent_part(lay, c), pp.origin_rows[pp.part.top]
        if wire and pp.wire and up_part is not None:
            ends = lay.parts[up_part].axis_rows.get(str(pp.part.joint), ())
            stiffened.append(stiff(pp.points, share, pivot, None, up_part, ends, lay.parts[up_part].points[list(ends)]))
        elif plate and pp.plate is not None:
            stiffened.append(stiff(pp.points, share, pivot, pp.plate))
        else:
            stiffened.append(None)
        if not ids:
            operators.append(sparse.csr_matrix((len(pp.points), columns)))
            continue
        span = pp.points.max(axis=0) - pp.points.min(axis=0)
        weights = blend_weights(pp.points, [lay.pieces[m] for m in ids], blend * float(np.linalg.norm(span)))
        if share.any():
            parent = parent_part(lay, c)
            assert parent is not None  # a share needs a parent (see hinge_share)
            up = _leading(lay.parts[parent], carried)
            rows = lay.parts[parent].points
            up_span = rows.max(axis=0) - rows.min(axis=0)
            up_weights = blend_weights(pp.points, [lay.pieces[m] for m in up], blend * float(np.linalg.norm(up_span)))
            ids = ids + up
            weights = np.concatenate([weights * (1.0 - share)[:, None], up_weights * share[:, None]], axis=1)
            hinge = Hinge(c, parent, share, pp.origin_rows[pp.part.top], lay.parts[parent].origin_rows[pp.part.top])
            if stiffened[parent] is not None:
                hinge.rows = np.flatnonzero(share > 0)
                hinge.parent_field = _operator(pp.points[hinge.rows], up, up_weights[hinge.rows], cages, faces,
                                               columns, chunk)
            hinges.append(hinge)
        operators.append(_operator(pp.points, ids, weights, cages, faces, columns, chunk))
    return PieceField(operators, cages, hinges, stiffened if any(w is not None for w in stiffened) else [],
                      [pp.points for pp in lay.parts])


def _leading(pp: PartPoints, carried: Collection[int]) -> list[int]:
    """The pieces of ``pp`` whose fields lead its points: all but the ``carried`` ones, unless it has no other."""
    return [m for m in sorted(pp.piece_rows) if m not in carried] or sorted(pp.piece_rows)


def scaling_displacements(lay: Layout, factors: dict[str, np.ndarray]) -> list[np.ndarray]:
    """Per part displacements that scale each link about its visual bounding-box centre.

    ``factors`` maps link names to (3,) scale factors along the object axes; a
    link not named keeps its shape. Piece vertices and frame origins of a link
    scale with it (a child part's origin with the parent part's first link).
    """
    out = []
    for pp in lay.parts:
        disp = np.zeros_like(pp.points)
        for name in pp.part.links:
            rows = [pp.visual_rows[(name, k)] for k in range(len(lay.asset.links[name].visuals))]
            if name not in factors or not rows:
                continue
            verts = np.concatenate([pp.points[r] for r in rows])
            centre = (verts.min(axis=0) + verts.max(axis=0)) / 2
            scale = np.asarray(factors[name], np.float64) - 1.0
            sel = rows + [s for m, s in pp.piece_rows.items() if lay.piece_link[m] == name]
            for r in sel:
                disp[r] = (pp.points[r] - centre) * scale
            targets = [name] + [lay.parts[c].part.top for c in pp.part.children
                                if lay.asset.parent_joint(lay.parts[c].part.top).parent == name]
            for t in targets:
                for i in (pp.origin_rows[t], pp.anchor_rows.get(t), *_wall_points(pp, t)):
                    if i is not None:
                        disp[i] = (pp.points[i] - centre) * scale
            for c in pp.part.children:
                joint = lay.parts[c].part.joint
                if joint in pp.axis_rows and lay.asset.joint(joint).parent == name:
                    ends = list(pp.axis_rows[joint])
                    disp[ends] = (pp.points[ends] - centre) * scale
        out.append(disp)
    return out


def _wall_points(pp: PartPoints, top: str) -> list[int]:
    """The rows of ``pp``'s slot walls around child ``top`` that are points of their own (met by a ray),
    not vertices of its pieces (which :func:`layout` lays out as one block of rows)."""
    first = min((rows.start for rows in pp.piece_rows.values()), default=0)
    last = max((rows.stop for rows in pp.piece_rows.values()), default=0)
    return [r for slot in pp.slots.get(top, ()) for r in (*slot.lower, *slot.upper) if not first <= r < last]
