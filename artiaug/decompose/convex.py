"""Convex pieces of a link with CoACD, and how faithfully they cover the link.

Pure computation: meshes in, hulls and numbers out. Points are (N, 3) float64
metres in whatever frame the caller uses (the object frame at rest in this
package); nothing here reads or writes files.
"""

from __future__ import annotations

import hashlib
import inspect
import logging
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from artiaug.asset import Asset
from artiaug.errors import SettingsError, check_number, check_seed
from artiaug.simready import Hull, convex_hull

log = logging.getLogger(__name__)

_NOT_IN_KEY = ("samples", "outer_only", "min_points")  # settings that do not change the pieces


@dataclass(frozen=True)
class DecomposeConfig:
    """CoACD settings and what is done to its output.

    The CoACD arguments (:data:`COACD_ARGS`, by CoACD's own names) go to ``coacd.run_coacd`` as they
    are, and so does any other of its arguments given in ``coacd``; the defaults here are artiaug's.

    Attributes:
        threshold: CoACD concavity threshold (fraction of the link's size); lower
            is more faithful and gives more pieces.
        max_convex_hull: most convex pieces per link (CoACD merges down to it).
        preprocess_resolution: voxel resolution of CoACD's manifold remeshing.
        mcts_iterations, mcts_max_depth, mcts_nodes: CoACD's cut search budget.
        resolution: CoACD's surface sampling resolution for the concavity metric.
        seed: CoACD's random seed.
        coacd: any other argument of ``coacd.run_coacd`` by its name (``preprocess_mode``, ``merge``,
            ``decimate``, ``max_ch_vertex``, ``extrude``, ``apx_mode``, ...), checked against its signature.
        min_thickness: fraction of the object's bounding-box diagonal; a piece
            thinner than this is thickened to it, so every piece has a volume.
        refit: refit each piece to the real surface it contains (off: CoACD's
            pieces as they are, padded by the remeshing by up to half a voxel).
        refit_margin: fraction of the link's bounding-box diagonal by which each
            piece reaches past its cut planes when it is refitted to the surface.
        samples: surface points drawn per link for the correspondence.
        outer_only: draw them on the outer surface only (see :func:`sample_outer_surface`).
        min_points: smallest counterpart of a piece; smaller ones are topped up and flagged.
    """

    threshold: float = 0.05
    max_convex_hull: int = 16
    preprocess_resolution: int = 30
    mcts_iterations: int = 60
    mcts_max_depth: int = 2
    mcts_nodes: int = 20
    resolution: int = 2000
    seed: int = 0
    coacd: dict[str, Any] = field(default_factory=dict)
    min_thickness: float = 2e-3
    refit: bool = True
    refit_margin: float = 2e-3
    samples: int = 4096
    outer_only: bool = True
    min_points: int = 16

    def __post_init__(self) -> None:
        check_number(self.threshold, "threshold", above=0.0, at_most=1.0)
        for name in ("max_convex_hull", "preprocess_resolution", "mcts_iterations", "mcts_max_depth", "mcts_nodes",
                     "resolution", "samples", "min_points"):
            check_number(getattr(self, name), name, at_least=1)
        check_number(self.min_thickness, "min_thickness", at_least=0.0, below=1.0)
        check_number(self.refit_margin, "refit_margin", at_least=0.0, below=1.0)
        check_seed(self.seed)
        if self.coacd:
            _check_coacd(self.coacd)

    def coacd_arguments(self) -> dict[str, Any]:
        """The keyword arguments of ``coacd.run_coacd``, by its names."""
        return {**{name: getattr(self, name) for name in COACD_ARGS}, **self.coacd}


COACD_ARGS = ("threshold", "max_convex_hull", "preprocess_resolution", "mcts_iterations", "mcts_max_depth",
              "mcts_nodes", "resolution", "seed")
"""The fields of :class:`DecomposeConfig` that are ``coacd.run_coacd`` arguments of the same name."""


def _check_coacd(extra: dict[str, Any]) -> None:
    """Raise :class:`~artiaug.errors.SettingsError` unless every key of ``extra`` is an argument of
    ``coacd.run_coacd`` (not one of :data:`COACD_ARGS`, which have fields of their own) and its value has
    the type of that argument's default."""
    import coacd

    accepted = {n: p.default for n, p in inspect.signature(coacd.run_coacd).parameters.items() if n != "mesh"}
    for name, value in extra.items():
        if name in COACD_ARGS:
            raise SettingsError(f"'{name}' is a setting of its own", element=f"[decompose.coacd] {name}",
                                fix=f"set it as [decompose] {name}")
        if name not in accepted:
            raise SettingsError(f"coacd.run_coacd has no argument '{name}'", element=f"[decompose.coacd] {name}",
                                fix=f"use one of {', '.join(sorted(set(accepted) - set(COACD_ARGS)))}")
        default = accepted[name]
        if isinstance(default, str):
            ok = isinstance(value, str)
        elif isinstance(default, float):
            ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
        else:  # int and bool arguments
            ok = isinstance(value, int)
        if not ok:
            raise SettingsError(f"{name} = {value!r} is not a {type(default).__name__}",
                                element=f"[decompose.coacd] {name}",
                                fix=f"give a {type(default).__name__}, as coacd.run_coacd takes (default {default!r})")


@dataclass(frozen=True)
class LinkMesh:
    """The visual geometry of one link merged into one triangle mesh.

    Attributes:
        vertices: (V, 3) float64 metres, object frame at rest.
        faces: (F, 3) int64.
        face_visual: (F,) int64 index of the visual each face came from.
        visual_names: ``<visual name>`` of each visual (``None`` where unnamed).
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_visual: np.ndarray
    visual_names: tuple[str | None, ...]


def link_mesh(asset: Asset, link: str) -> LinkMesh:
    """All visuals of ``link`` merged, duplicate vertices welded (so CoACD sees one surface)."""
    visuals = asset.links[link].visuals
    verts, faces, owner = [], [], []
    offset = 0
    for i, visual in enumerate(visuals):
        verts.append(visual.mesh.vertices)
        faces.append(visual.mesh.faces + offset)
        owner.append(np.full(len(visual.mesh.faces), i, dtype=np.int64))
        offset += len(visual.mesh.vertices)
    if not visuals:
        return LinkMesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64), ())
    v = np.concatenate(verts)
    f = np.concatenate(faces)
    unique, inverse = np.unique(np.round(v, 12), axis=0, return_inverse=True)
    f = inverse.reshape(-1)[f]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    return LinkMesh(unique, f[keep], np.concatenate(owner)[keep], tuple(v.name for v in visuals))


def convex_parts(mesh: LinkMesh, max_pieces: int) -> list[np.ndarray] | None:
    """The link's parts as they are, where they are already convex: (P_i, 3) float64 points each, or None.

    A part is a connected component of the welded mesh (faces joined across
    edges that exactly two faces share, so boards that only touch stay apart).
    When every part is a closed convex solid (``trimesh`` ``is_convex``:
    watertight, every edge convex) and there are at most ``max_pieces`` of
    them, they are the link's exact convex pieces and CoACD, which cuts a voxel
    remeshing of their union, has nothing to add (a drawer of six boards: six
    pieces, not sixteen slivers). Open or self-intersecting meshes, as most of
    the dataset's are, give None.
    """
    import trimesh

    if len(mesh.faces) < 4:
        return None
    surface = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    # the cheap tests first, on labels alone: a dataset link is thousands of open fragments, and building
    # each as a mesh of its own cost seconds a link
    labels = trimesh.graph.connected_component_labels(surface.face_adjacency, node_count=len(mesh.faces))
    if labels.max() + 1 > max_pieces:
        return None
    _, uses = np.unique(np.column_stack([labels[surface.edges_face], surface.edges_sorted]), axis=0,
                        return_counts=True)
    if (uses != 2).any():  # a part with an edge not shared by exactly two of its faces is open
        return None
    parts = surface.split(only_watertight=False, repair=False)
    if not all(part.is_convex for part in parts):
        return None
    return [np.asarray(part.vertices, np.float64) for part in parts]


def cache_key(mesh: LinkMesh, config: DecomposeConfig, diagonal: float) -> str:
    """Hex digest of the mesh content, the settings, the thickening length, the CoACD version and
    whether the link's pieces are its :func:`convex_parts` rather than CoACD's."""
    import coacd

    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    digest.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    if convex_parts(mesh, config.max_convex_hull) is not None:
        digest.update(b"convex parts")
    settings = {k: v for k, v in asdict(config).items() if k not in _NOT_IN_KEY}
    settings["coacd"] = sorted(config.coacd.items())
    digest.update(repr(sorted(settings.items())).encode())
    digest.update(f"{diagonal:.12g}|coacd {getattr(coacd, '__version__', '?')}".encode())
    return digest.hexdigest()


MAX_FACES = 100_000
"""Most faces of a link that CoACD cuts and its pieces are refitted to: a denser link (a scan, a finely
subdivided part) is decimated to this many first, which bounds the cost of both. No link of the shared
PartNet-Mobility objects has as many (``tests/test_shared_dataset.py``)."""


def decimated(vertices: np.ndarray, faces: np.ndarray, most: int = MAX_FACES) -> tuple[np.ndarray, np.ndarray]:
    """``vertices`` (V, 3) float64, metres, and ``faces`` (F, 3) int64 as they are where F is at most ``most``,
    else decimated to ``most`` faces by quadric edge collapse (trimesh's, through fast-simplification)."""
    if len(faces) <= most:
        return vertices, faces
    import trimesh

    sparse = trimesh.Trimesh(vertices, faces, process=False).simplify_quadric_decimation(face_count=most)
    log.info("a link of %d faces is decimated to %d before it is cut into pieces", len(faces), len(sparse.faces))
    return np.asarray(sparse.vertices, np.float64), np.asarray(sparse.faces, np.int64)


def decompose_mesh(mesh: LinkMesh, config: DecomposeConfig, diagonal: float) -> list[Hull]:
    """Convex pieces of one link, each closed and at least ``config.min_thickness * diagonal`` thick.

    A link made of closed convex parts gets them as its pieces (:func:`convex_parts`).
    Otherwise CoACD remeshes the link into a closed manifold (the meshes of the
    dataset are open and self-intersecting), cuts it and merges the cuts down to
    ``config.max_convex_hull``; each piece is then refitted to the real surface it
    contains (:func:`refit_points`), which removes the padding of the remeshing.
    ``diagonal`` is the object's bounding-box diagonal in metres. A mesh CoACD
    cannot cut (too few faces, or CoACD fails) gives its convex hull as one piece.
    A link of more than :data:`MAX_FACES` faces is cut and refitted decimated.
    """
    import coacd

    thickness = config.min_thickness * diagonal
    parts = convex_parts(mesh, config.max_convex_hull)
    if parts is not None:
        return [convex_hull(p, thickness) for p in parts]
    vertices, faces = decimated(mesh.vertices, mesh.faces)
    if len(faces) < 4 or len(vertices) < 4:
        return [convex_hull(vertices, thickness)] if len(vertices) else []
    coacd.set_log_level("error")
    try:
        raw = coacd.run_coacd(coacd.Mesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64)),
                              **config.coacd_arguments())
    except (RuntimeError, ValueError) as exc:
        log.warning("CoACD failed (%s); using the convex hull as one piece", exc)
        raw = []
    margin = config.refit_margin * float(np.linalg.norm(np.ptp(vertices, axis=0)))
    refitted = []
    for v, _ in raw:
        if len(v) < 4:
            continue
        if not config.refit:
            refitted.append(np.asarray(v, np.float64))
            continue
        points = refit_points(vertices, faces, convex_hull(np.asarray(v, np.float64), 0.0), margin)
        if len(points):
            refitted.append(points)
    return [convex_hull(p, thickness) for p in refitted] or [convex_hull(vertices, thickness)]


_CLIP_CHUNK = 16384  # triangles clipped at once (bounds the memory of a large link)


def refit_points(vertices: np.ndarray, faces: np.ndarray, piece: Hull, margin: float) -> np.ndarray:
    """(P, 3) points of the mesh surface inside ``piece`` grown by ``margin`` metres.

    CoACD cuts a voxel remeshing of the link, which lies up to half a voxel
    outside the real surface; the hull of the real surface clipped to each cut
    piece has the same cuts without that padding. Adjacent pieces share their
    cut planes, so the refitted pieces still cover the surface.
    """
    lo, hi = piece.vertices.min(0) - margin, piece.vertices.max(0) + margin
    tri = vertices[faces]
    near = ((tri.max(1) >= lo) & (tri.min(1) <= hi)).all(axis=1)
    if not near.any():
        return np.zeros((0, 3))
    planes = np.unique(np.round(plane_equations(piece), 9), axis=0)
    planes[:, 3] += margin
    tri = tri[near]
    inside = _inside(piece, tri) if margin > CLEAR else np.zeros(len(tri), bool)
    rest = tri[~inside]
    chunks = [tri[inside].reshape(-1, 3),
              *(clip_triangles(rest[i:i + _CLIP_CHUNK], planes) for i in range(0, len(rest), _CLIP_CHUNK))]
    return np.unique(np.concatenate(chunks), axis=0)


CLEAR = 1e-6
"""Metres: the least margin at which :func:`refit_points` keeps the triangles inside a piece whole without
clipping them (they lie ``margin`` inside every grown plane, so clipping would keep every corner as it is)."""


def _inside(piece: Hull, triangles: np.ndarray) -> np.ndarray:
    """(T,) bool: whether all three corners of each of the (T, 3, 3) ``triangles`` lie in ``piece``. A hull
    of a smooth surface has thousands of faces; a point location in its Delaunay tetrahedra costs the same
    for any number."""
    from scipy.spatial import Delaunay, QhullError

    try:
        cells = Delaunay(piece.vertices)
    except (QhullError, ValueError):  # a flat piece, or too few corners: nothing lies inside it
        return np.zeros(len(triangles), bool)
    return (cells.find_simplex(triangles.reshape(-1, 3)) >= 0).reshape(len(triangles), 3).all(axis=1)


def clip_triangles(triangles: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """(P, 3) corners of the (T, 3, 3) ``triangles`` clipped to the convex solid ``n . p - d <= 0``.

    Each triangle is clipped on its own, plane after plane (Sutherland-Hodgman),
    so a convex polygon gains at most one corner per (F, 4) plane and the work
    stays linear in the triangle count. Triangles clipped away leave nothing.
    """
    poly = triangles.astype(np.float64)
    count = np.full(len(poly), 3)
    for normal, offset in zip(planes[:, :3], planes[:, 3], strict=True):
        width = poly.shape[1]
        valid = np.arange(width) < count[:, None]
        dist = poly @ normal - offset
        outside = valid & (dist > 0)
        if not outside.any():
            continue
        nxt = (np.arange(width)[None] + 1) % count[:, None]
        q = np.take_along_axis(poly, nxt[..., None], axis=1)
        dq = np.take_along_axis(dist, nxt, axis=1)
        inside_here, inside_next = dist <= 0, dq <= 0
        keep = valid & inside_here
        cross = valid & (inside_here != inside_next)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(cross, dist / (dist - dq), 0.0)
        crossing = poly + t[..., None] * (q - poly)
        emitted = keep.astype(np.int64) + cross
        start = np.cumsum(emitted, axis=1) - emitted
        out = np.zeros((len(poly), width + 1, 3))
        rows = np.broadcast_to(np.arange(len(poly))[:, None], keep.shape)
        out[rows[keep], start[keep]] = poly[keep]
        out[rows[cross], (start + keep)[cross]] = crossing[cross]
        count = emitted.sum(axis=1)
        alive = count >= 3
        poly, count = out[alive], count[alive]
        if not len(poly):
            return np.zeros((0, 3))
    return poly[np.arange(poly.shape[1]) < count[:, None]]


def sample_surface(vertices: np.ndarray, faces: np.ndarray, count: int,
                   rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``count`` area-weighted points on a triangle mesh -> ((count, 3) points, (count,) face index)."""
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if area.sum() <= 0:  # degenerate mesh: sample its vertices
        face = rng.integers(0, len(faces), count)
        return tri[face, 0], face
    face = rng.choice(len(faces), size=count, p=area / area.sum())
    r1, r2 = rng.random(count), rng.random(count)
    s = np.sqrt(r1)
    points = (1 - s)[:, None] * tri[face, 0] + (s * (1 - r2))[:, None] * tri[face, 1] + (s * r2)[:, None] * tri[face, 2]
    return points, face


def _ray_directions() -> np.ndarray:
    """(26, 3) unit directions to the faces, edges and corners of a cube around the origin."""
    grid = np.stack(np.meshgrid(*([np.array([-1.0, 0.0, 1.0])] * 3), indexing="ij"), axis=-1).reshape(-1, 3)
    grid = grid[np.abs(grid).sum(axis=1) > 0]
    return grid / np.linalg.norm(grid, axis=1, keepdims=True)


OUTER_DIRECTIONS = _ray_directions()
OUTER_OFFSET = 1e-4  # where the rays start, as a fraction of the mesh's bounding-box diagonal


def _outer_rays(vertices: np.ndarray, faces: np.ndarray, offset: float) -> Callable[[np.ndarray], np.ndarray]:
    """A function (N, 3) points -> (N,) outer flags for one mesh, its ray scene built once."""
    import trimesh

    intersector = trimesh.Trimesh(vertices, faces, process=False).ray
    step = offset * float(np.linalg.norm(np.ptp(vertices, axis=0)))

    def outer(points: np.ndarray) -> np.ndarray:
        directions = np.repeat(OUTER_DIRECTIONS, len(points), axis=0)
        origins = np.tile(points, (len(OUTER_DIRECTIONS), 1)) + step * directions
        hit = intersector.intersects_any(origins, directions).reshape(len(OUTER_DIRECTIONS), len(points))
        return ~hit.all(axis=0)

    return outer


def outer_mask(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray,
               offset: float = OUTER_OFFSET) -> np.ndarray:
    """(N,) whether each of the (N, 3) ``points`` on the mesh can be seen from outside it.

    A point is outer when a ray from it along one of :data:`OUTER_DIRECTIONS`
    leaves the mesh without hitting it. Surfaces buried inside the part, such
    as the back of a screen panel set into its frame or faces of overlapping
    visuals, are not. The rays start ``offset`` x the mesh's bounding-box
    diagonal along their direction, off the surface they start on.
    """
    points = np.asarray(points, np.float64)
    if not len(points) or not len(faces):
        return np.ones(len(points), dtype=bool)
    return _outer_rays(vertices, faces, offset)(points)


def sample_outer_surface(vertices: np.ndarray, faces: np.ndarray, count: int, rng: np.random.Generator,
                         rounds: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """``count`` area-weighted points on the outer surface of a mesh -> ((count, 3) points, (count,) face).

    Draws on the whole surface and keeps the points :func:`outer_mask` accepts,
    for up to ``rounds`` draws. A mesh whose outer surface is too small to give
    ``count`` points that way (under a 1 / ``rounds`` share of its area) is
    sampled on its whole surface instead, so every link keeps its samples.
    """
    if not len(faces):
        return sample_surface(vertices, faces, count, rng)
    outer = _outer_rays(vertices, faces, OUTER_OFFSET)
    points, face = [], []
    kept = 0
    for _ in range(rounds):
        p, f = sample_surface(vertices, faces, count, rng)
        keep = outer(p)
        points.append(p[keep])
        face.append(f[keep])
        kept += int(keep.sum())
        if kept >= count:
            return np.concatenate(points)[:count], np.concatenate(face)[:count]
    log.debug("outer surface too small for %d samples (%d found): sampling the whole surface", count, kept)
    return sample_surface(vertices, faces, count, rng)


def plane_equations(hull: Hull) -> np.ndarray:
    """(F, 4) outward unit normals and offsets of a convex hull's faces: ``n . p - d <= 0`` inside."""
    tri = hull.vertices[hull.faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normal, axis=1)
    ok = length > 1e-300
    normal = normal[ok] / length[ok, None]
    centre = hull.vertices.mean(axis=0)
    offset = np.einsum("ij,ij->i", normal, tri[ok, 0])
    flip = normal @ centre - offset > 0  # make every normal point away from the centre
    normal[flip] *= -1
    offset[flip] *= -1
    return np.concatenate([normal, offset[:, None]], axis=1)


def signed_distance_bound(points: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """(N,) largest plane distance of each point to a convex solid given by (F, 4) ``planes``.

    Negative inside (minus the depth to the nearest face), zero on the surface,
    and outside a lower bound of the true distance (exact in front of a face).
    """
    return (points @ planes[:, :3].T - planes[:, 3]).max(axis=1)


@dataclass(frozen=True)
class Fidelity:
    """How closely the union of pieces follows the link surface, as fractions of the link's bbox diagonal.

    Attributes:
        mean, p95: over both directions together (link surface to pieces, and
            the union's outer surface to the link surface).
        to_pieces_p95: link surface to the nearest piece surface only (missed geometry).
        to_link_p95: pieces' outer surface to the link only (added volume).
        pieces: number of pieces.
    """

    mean: float
    p95: float
    to_pieces_p95: float
    to_link_p95: float
    pieces: int


def fidelity(mesh: LinkMesh, pieces: list[Hull], samples: int = 4000, seed: int = 0) -> Fidelity:
    """Two-sided surface distance between ``pieces``' union and ``mesh`` (see :class:`Fidelity`).

    Piece-surface samples that lie inside another piece are not on the union's
    surface and are left out.
    """
    import trimesh

    rng = np.random.default_rng(seed)
    diagonal = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0))) or 1.0
    link_points, _ = sample_surface(mesh.vertices, mesh.faces, samples, rng)
    verts, faces, offset = [], [], 0
    for hull in pieces:
        verts.append(hull.vertices)
        faces.append(hull.faces + offset)
        offset += len(hull.vertices)
    union = trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=False)
    _, to_pieces, _ = trimesh.proximity.closest_point(union, link_points)
    counts = np.array([max(1, int(samples * len(h.faces) / len(union.faces))) for h in pieces])
    planes = [plane_equations(h) for h in pieces]
    outer = []
    for i, hull in enumerate(pieces):
        pts, _ = sample_surface(hull.vertices, hull.faces, int(counts[i]), rng)
        inside_other = np.zeros(len(pts), dtype=bool)
        for k, pl in enumerate(planes):
            if k != i:
                inside_other |= signed_distance_bound(pts, pl) < -1e-9 * diagonal
        outer.append(pts[~inside_other])
    outer_points = np.concatenate(outer)
    link = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    to_link = trimesh.proximity.closest_point(link, outer_points)[1] if len(outer_points) else np.zeros(1)
    both = np.concatenate([to_pieces, to_link]) / diagonal
    return Fidelity(mean=float(both.mean()), p95=float(np.percentile(both, 95)),
                    to_pieces_p95=float(np.percentile(to_pieces, 95) / diagonal),
                    to_link_p95=float(np.percentile(to_link, 95) / diagonal), pieces=len(pieces))
