"""What makes an asset simulator-ready: collision hulls every engine accepts, explicit inertials,
visual meshes MuJoCo can compile.

All functions work on arrays: points and meshes are (N, 3) float64 metres in the
frame given by the caller; nothing here reads or writes files.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np
import trimesh

from artiaug.asset import Asset, SurfaceMesh, Visual
from artiaug.errors import check_number
from artiaug.transforms import apply, invert

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SimReadyConfig:
    """Settings of the sim-ready conversion.

    Attributes:
        density: kg/m^3 used for every link's mass (hull volume x density).
        min_thickness: fraction of the object's bounding-box diagonal; a
            collision hull thinner than this along any direction is thickened to it.
        flat_visual_offset: fraction of the diagonal; a planar visual mesh gets a
            back sheet this far behind it so MuJoCo can compute its volume: far enough
            for a renderer's depth buffer to keep it behind the face it backs (at 1e-7 the
            two fought, and textured panels rendered white and striped).
        min_mass: kg, mass given to links with no geometry (helper links).
        damping_time: seconds; each movable joint is given the damping that slows the parts it
            carries, spinning or sliding free, to 1/e of their speed in this time (their inertia
            about the axis, or their mass along it, over this time: :func:`joint_damping`), so a
            lid or a drawer settles instead of swinging on whatever its size; 0 gives none.
    """

    density: float = 500.0
    min_thickness: float = 2e-3
    flat_visual_offset: float = 1e-4
    min_mass: float = 1e-3
    damping_time: float = 1.0

    def __post_init__(self) -> None:
        check_number(self.density, "density", above=0.0)
        check_number(self.min_thickness, "min_thickness", at_least=0.0, below=1.0)
        check_number(self.flat_visual_offset, "flat_visual_offset", at_least=0.0, below=1.0)
        check_number(self.min_mass, "min_mass", above=0.0)
        check_number(self.damping_time, "damping_time", at_least=0.0)


@dataclass(frozen=True)
class Hull:
    """A closed convex triangle mesh: ``vertices`` (V, 3) float64 metres, ``faces`` (F, 3) int64."""

    vertices: np.ndarray
    faces: np.ndarray


@dataclass(frozen=True)
class Inertial:
    """Mass properties of a link in its own frame.

    Attributes:
        mass: kg.
        com: (3,) centre of mass, metres.
        inertia: (3, 3) inertia tensor about the centre of mass, kg m^2, positive definite.
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray


def _principal(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre (3,), principal directions (3, 3) as rows, extents (3,) along them."""
    centre = points.mean(axis=0)
    centred = points - centre
    _, vecs = np.linalg.eigh(centred.T @ centred)  # ascending eigenvalues
    vt = vecs[:, ::-1].T  # (3, 3) rows: widest direction first
    proj = centred @ vt.T
    extent = proj.max(axis=0) - proj.min(axis=0) if len(points) else np.zeros(3)
    return centre, vt, extent


def reposed(asset: Asset, pieces: list[Hull], piece_link: list[str], name: str, value: float
             ) -> tuple[Asset, list[Hull]]:
    """``asset`` and its ``pieces`` (object frame at rest, each on the link named in ``piece_link``)
    with the rest of joint ``name`` moved to ``value`` (see :meth:`Asset.reposed`): the pieces below
    it move with their links."""
    motion = asset.repose_motion(name, value)
    below = set(asset.subtree(asset.joint(name).child))
    moved = [Hull(apply(motion, h.vertices), h.faces) if link in below else h
             for h, link in zip(pieces, piece_link, strict=True)]
    return asset.reposed(name, value), moved


def distinct_rows(points: np.ndarray) -> np.ndarray:
    """The distinct rows of (N, 3) ``points`` in lexicographic order, as ``np.unique(points, axis=0)`` gives
    them, by one lexsort (several times faster: correction composes samples by the hundred)."""
    ordered = points[np.lexsort(points.T[::-1])]
    keep = np.ones(len(ordered), dtype=bool)
    keep[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    return ordered[keep]


def thickened(points: np.ndarray, min_thickness: float) -> np.ndarray:
    """(N', 3) distinct ``points`` (N, 3), with a copy on each side along every principal direction
    in which they are thinner than ``min_thickness`` metres, so that their hull has that thickness."""
    points = distinct_rows(np.asarray(points, dtype=np.float64))
    _, directions, extent = _principal(points)
    for d, e in zip(directions, extent, strict=True):
        if e < min_thickness:
            half = 0.5 * (min_thickness - e) * d
            points = np.concatenate([points + half, points - half])
    return points


def convex_hull(points: np.ndarray, min_thickness: float) -> Hull:
    """Convex hull of (N, 3) points, thickened to ``min_thickness`` metres where it is flatter.

    Flat, linear and single-point inputs, and inputs qhull rejects, all give a
    closed hull with positive volume.
    """
    from scipy.spatial import QhullError

    points = thickened(points, min_thickness)
    try:
        hull = trimesh.convex.convex_hull(points)
    except QhullError:  # nearly degenerate input: let qhull joggle it
        hull = trimesh.convex.convex_hull(points, qhull_options="QbB Pp QJ")
    return Hull(np.asarray(hull.vertices, dtype=np.float64), np.asarray(hull.faces, dtype=np.int64))


def is_flat(vertices: np.ndarray, tolerance: float) -> bool:
    """True if (V, 3) vertices lie within ``tolerance`` metres of one plane (or are fewer than 4)."""
    if len(np.unique(vertices, axis=0)) < 4:
        return True
    return bool(_principal(vertices)[2][2] <= tolerance)


MIN_VOLUME = 1e-13
"""m^3: a visual mesh whose swept volume is less is given a back sheet; MuJoCo refuses to compile a mesh
whose volume is below 1e-15 m^3 ("mesh volume is too small")."""


def swept_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Unsigned volume (m^3) of the fan of tetrahedra about the centroid: what MuJoCo's default
    (legacy) mesh inertia measures, so a double-sided or open surface that is not flat has one."""
    if not len(faces):
        return 0.0
    tri = vertices[faces] - vertices.mean(axis=0)
    return float(np.abs(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2]))).sum() / 6)


def needs_back_sheet(mesh: SurfaceMesh, tolerance: float) -> bool:
    """True where MuJoCo would refuse the mesh ("mesh volume is too small"): a planar mesh (within
    ``tolerance`` metres) or one whose :func:`swept_volume` is below :data:`MIN_VOLUME` (a deformed
    key cap that is no longer exactly planar). A closed, double-sided or open surface needs none."""
    return is_flat(mesh.vertices, tolerance) or swept_volume(mesh.vertices, mesh.faces) < MIN_VOLUME


def back_sheet_offset(mesh: SurfaceMesh, diagonal: float, config: SimReadyConfig) -> float:
    """Metres behind its faces that :func:`make_sim_ready` puts the back sheet of ``mesh`` (of an object
    of ``diagonal`` metres): ``config.flat_visual_offset`` of the diagonal, or more where the mesh is
    so small that the sheet (its area x the offset) would not reach MuJoCo's volume."""
    return max(config.flat_visual_offset * diagonal, 10 * MIN_VOLUME / max(mesh.area(), 1e-30))


def with_back_sheet(mesh: SurfaceMesh, offset: float) -> SurfaceMesh:
    """A thin mesh given the thickness MuJoCo needs to compute its volume, looking as it did.

    Along the mesh's thinnest direction n: a double-sided mesh (faces turned both
    ways, such as a screen whose back faces carry another material) keeps the
    faces turned along n where they are and moves the faces turned against n
    ``offset`` metres back, onto copies of their vertices, so each side stays the
    side it was and no face is added; a one-sided mesh gains a reversed copy of
    each face ``offset`` metres behind it. The original vertices keep their
    indices (the copies are appended); UVs and materials are shared.
    """
    _, directions, _ = _principal(mesh.vertices)
    thin = directions[2]
    tri = mesh.vertices[mesh.faces]
    facing = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]) @ thin >= 0
    nv, nn = len(mesh.vertices), len(mesh.normals)
    if facing.any() and not facing.all():
        faces = mesh.faces.copy()
        faces[~facing] += nv
        return replace(mesh, vertices=np.concatenate([mesh.vertices, mesh.vertices - offset * thin]), faces=faces)
    behind = -1.0 if facing.all() else 1.0
    back_normals = mesh.face_normals[:, ::-1].copy()
    back_normals[back_normals >= 0] += nn
    return SurfaceMesh(
        vertices=np.concatenate([mesh.vertices, mesh.vertices + behind * offset * thin]),
        faces=np.concatenate([mesh.faces, mesh.faces[:, ::-1] + nv]),
        normals=np.concatenate([mesh.normals, -mesh.normals]),
        face_normals=np.concatenate([mesh.face_normals, back_normals]),
        uvs=mesh.uvs,
        face_uvs=np.concatenate([mesh.face_uvs, mesh.face_uvs[:, ::-1]]),
        face_materials=np.concatenate([mesh.face_materials, mesh.face_materials]),
        materials=mesh.materials,
    )


@dataclass
class SimReadyAsset:
    """An asset with everything the exporter writes besides its visuals.

    Attributes:
        asset: the articulated asset (visual meshes in the object frame at rest).
        collisions: {link name: convex hulls in that link's frame}.
        inertials: {link name: mass properties in that link's frame}.
        visuals: {link name: visual meshes in that link's frame, made loadable}.
        damping: {movable joint name: viscous damping, N m s/rad (revolute, continuous) or N s/m (prismatic)}.
    """

    asset: Asset
    collisions: dict[str, list[Hull]]
    inertials: dict[str, Inertial]
    visuals: dict[str, list[SurfaceMesh]]
    damping: dict[str, float]


def make_sim_ready(asset: Asset, config: SimReadyConfig,
                   collisions: dict[str, list[Hull]] | None = None) -> SimReadyAsset:
    """Collision hulls (one per visual mesh unless ``collisions`` is given, in link frames),
    inertials, and visuals in link frames with planar ones given a back sheet.

    A planar visual so small that no sheet within the object's diagonal would give it MuJoCo's
    least volume (under 1e-12 m^2 on a 1 m object: no pixel of any render) is left out with a
    warning, rather than given a sheet far outside the object."""
    diagonal = asset.bbox_diagonal()
    collisions = collisions if collisions is not None else visual_hulls(asset, config)
    frames = asset.link_transforms()
    visuals: dict[str, list[SurfaceMesh]] = {}
    kept: dict[str, list[Visual]] = {}
    for name, link in asset.links.items():
        to_link = invert(frames[name])
        visuals[name], kept[name] = [], []
        for i, v in enumerate(link.visuals):
            mesh = v.mesh.transformed(to_link)
            if needs_back_sheet(mesh, 1e-9 * diagonal):
                offset = back_sheet_offset(mesh, diagonal, config)
                if offset > diagonal:
                    log.warning("%s: link '%s' visual %d: too small to be given a volume MuJoCo accepts; it is "
                                "left out", v.source or asset.object_id, name, i)
                    continue
                mesh = with_back_sheet(mesh, offset)
            visuals[name].append(mesh)
            kept[name].append(v)
    if any(len(kept[n]) < len(link.visuals) for n, link in asset.links.items()):
        asset = replace(asset, links={n: replace(link, visuals=kept[n]) for n, link in asset.links.items()})
    inertials = {name: inertial(collisions.get(name, []), config) for name in asset.links}
    return SimReadyAsset(asset, collisions, inertials, visuals, joint_damping(asset, inertials, config.damping_time))


def joint_damping(asset: Asset, inertials: dict[str, Inertial], seconds: float) -> dict[str, float]:
    """{movable joint: damping} that slows what the joint carries to 1/e of its speed in ``seconds``
    when nothing else acts: the moment of inertia about the joint's axis at rest (N m s/rad, revolute
    and continuous) or the mass (N s/m, prismatic) of every link below it, over ``seconds``; 0 for all
    where ``seconds`` is 0. ``inertials`` are in each link's frame."""
    if seconds <= 0:
        return {joint.name: 0.0 for joint in asset.movable_joints()}
    frames = asset.link_transforms()
    out = {}
    for joint in asset.movable_joints():
        to_joint = invert(frames[joint.child])
        axis = joint.axis / np.linalg.norm(joint.axis)
        carried = 0.0
        for name in asset.subtree(joint.child):
            props = inertials[name]
            if joint.type == "prismatic":
                carried += props.mass
                continue
            frame = to_joint @ frames[name]
            rotation = frame[:3, :3]
            com = apply(frame, props.com[None])[0]
            off_axis = com - (com @ axis) * axis
            spin = float(axis @ rotation @ props.inertia @ rotation.T @ axis)
            carried += spin + props.mass * float(off_axis @ off_axis)
        out[joint.name] = carried / seconds
    return out


def visual_hulls(asset: Asset, config: SimReadyConfig) -> dict[str, list[Hull]]:
    """One convex hull per visual mesh, in each link's own frame -> {link name: hulls}."""
    thickness = config.min_thickness * asset.bbox_diagonal()
    frames = asset.link_transforms()
    out: dict[str, list[Hull]] = {}
    for name, link in asset.links.items():
        to_link = invert(frames[name])
        out[name] = [convex_hull(apply(to_link, v.mesh.vertices), thickness) for v in link.visuals]
    return out


def inertial(hulls: list[Hull], config: SimReadyConfig) -> Inertial:
    """Mass properties of a link from its collision hulls at ``config.density``.

    Overlapping hulls count twice; a link without hulls gets ``config.min_mass``
    and the inertia of a 1 cm sphere of that mass. The tensor is made positive
    definite and to satisfy the triangle inequality that every simulator checks.
    """
    masses, coms, tensors = [], [], []
    for hull in hulls:
        mesh = trimesh.Trimesh(hull.vertices, hull.faces, process=False)
        mesh.density = config.density
        props = mesh.mass_properties
        if props.mass > 0:
            masses.append(props.mass)
            coms.append(np.asarray(props.center_mass))
            tensors.append(np.asarray(props.inertia))
    if not masses:
        radius = 0.01
        return Inertial(config.min_mass, np.zeros(3), np.eye(3) * 0.4 * config.min_mass * radius**2)
    m = np.array(masses)
    total = float(m.sum())
    com = (m[:, None] * np.array(coms)).sum(0) / total
    inertia = np.zeros((3, 3))
    for mi, ci, ti in zip(m, coms, tensors, strict=True):
        d = ci - com
        inertia += ti + mi * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    inertia = 0.5 * (inertia + inertia.T)
    evals, evecs = np.linalg.eigh(inertia)
    floor = max(1e-12, 1e-6 * evals.max())
    evals = np.maximum(evals, floor)
    # triangle inequality: each principal moment at most the sum of the other two
    for k in range(3):
        others = evals.sum() - evals[k]
        evals[k] = min(evals[k], others)
    inertia = evecs @ np.diag(evals) @ evecs.T
    if total < config.min_mass:
        inertia *= config.min_mass / total
        total = config.min_mass
    return Inertial(total, com, inertia)
