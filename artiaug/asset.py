"""The articulated-asset data model: links, joints, textured meshes.

Conventions: SI units (metres, radians, kilograms); poses are (4, 4) float64
homogeneous transforms; every mesh is stored in the *object frame at the rest
pose* (all joints at 0, which is how PartNet-Mobility stores its geometry), so
geometry code never has to walk the tree to compare two parts.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import trimesh

from artiaug.errors import UrdfError
from artiaug.transforms import apply, axis_angle, invert, translation

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
MOVABLE_TYPES = ("revolute", "continuous", "prismatic")


@dataclass(frozen=True)
class Material:
    """One ``newmtl`` block of an MTL file.

    ``statements`` are the block's lines as (keyword, value) pairs, texture maps
    (``map_Kd`` ...) excluded; ``textures`` maps those keywords to absolute paths.
    """

    name: str
    statements: tuple[tuple[str, str], ...]
    textures: tuple[tuple[str, Path], ...]

    @property
    def rgba(self) -> tuple[float, float, float, float]:
        """Diffuse colour (``Kd``, each 0-1) and opacity 1; grey where the block has no ``Kd``."""
        for key, value in self.statements:
            if key == "Kd":
                rgb = [float(v) for v in value.split()[:3]]
                if len(rgb) == 3:
                    return rgb[0], rgb[1], rgb[2], 1.0
        return GREY

    @property
    def texture(self) -> Path | None:
        """The image that colours the faces: ``map_Kd``, else the first map the block names."""
        found = dict(self.textures)
        return found.get("map_Kd") or next(iter(found.values()), None)


GREY = (0.7, 0.7, 0.7, 1.0)
"""RGBA of faces without a material, or of a material without a diffuse colour."""
MIN_VISIBLE_AREA = 1e-12
"""m^2: faces covering less than this (no pixel of any picture) are left out of what is drawn: MuJoCo
refuses a mesh of no area."""


@dataclass
class SurfaceMesh:
    """A triangle mesh with the texture data of the OBJ it came from.

    Attributes:
        vertices: (V, 3) float64, metres, object frame at rest.
        faces: (F, 3) int64 indices into ``vertices``, counter-clockwise outward.
        normals: (N, 3) float64 unit vertex normals of the OBJ (may be empty).
        face_normals: (F, 3) int64 indices into ``normals``, -1 where the OBJ had none.
        uvs: (T, 2) float64 texture coordinates (may be empty).
        face_uvs: (F, 3) int64 indices into ``uvs``, -1 where the OBJ had none.
        face_materials: (F,) int64 indices into ``materials``, -1 for no material.
        materials: the materials the faces use, in first-use order.
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    face_normals: np.ndarray | None = None
    uvs: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    face_uvs: np.ndarray | None = None
    face_materials: np.ndarray | None = None
    materials: tuple[Material, ...] = ()

    def __post_init__(self) -> None:
        self.vertices = np.asarray(self.vertices, dtype=np.float64).reshape(-1, 3)
        self.faces = np.asarray(self.faces, dtype=np.int64).reshape(-1, 3)
        self.normals = np.asarray(self.normals, dtype=np.float64).reshape(-1, 3)
        self.uvs = np.asarray(self.uvs, dtype=np.float64).reshape(-1, 2)
        nf = len(self.faces)
        if self.face_normals is None:
            self.face_normals = np.full((nf, 3), -1, dtype=np.int64)
        if self.face_uvs is None:
            self.face_uvs = np.full((nf, 3), -1, dtype=np.int64)
        if self.face_materials is None:
            self.face_materials = np.full(nf, -1, dtype=np.int64)

    def transformed(self, transform: np.ndarray) -> SurfaceMesh:
        """The mesh under a rigid (4, 4) transform; normals rotate with it."""
        return replace(self, vertices=apply(transform, self.vertices),
                       normals=self.normals @ transform[:3, :3].T)

    def area(self, faces: np.ndarray | None = None) -> float:
        """Total area (m^2) of the faces indexed by ``faces`` (K,), of every face by default."""
        chosen = self.faces if faces is None else self.faces[faces]
        return float(trimesh.triangles.area(self.vertices[chosen]).sum())

    def by_material(self) -> list[tuple[int, np.ndarray]]:
        """(material index, -1 for none; (K,) indices of its faces) of each material the faces use, in
        index order."""
        return [(int(m), np.flatnonzero(self.face_materials == m)) for m in np.unique(self.face_materials)]

    def select(self, faces: np.ndarray) -> SurfaceMesh:
        """The mesh of the faces indexed by ``faces`` (K,) only, with only the vertices, normals and
        texture coordinates they use (renumbered in first-use order); materials stay as they are."""
        faces = np.asarray(faces, dtype=np.int64)

        def compact(values: np.ndarray, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            used = index >= 0
            kept, inverse = np.unique(index[used], return_inverse=True)
            out = np.full(index.shape, -1, dtype=np.int64)
            out[used] = inverse
            return values[kept], out

        vertices, tri = compact(self.vertices, self.faces[faces])
        normals, face_normals = compact(self.normals, self.face_normals[faces])
        uvs, face_uvs = compact(self.uvs, self.face_uvs[faces])
        return replace(self, vertices=vertices, faces=tri, normals=normals, face_normals=face_normals,
                       uvs=uvs, face_uvs=face_uvs, face_materials=self.face_materials[faces])

    def with_vertices(self, vertices: np.ndarray) -> SurfaceMesh:
        """Same topology, UVs and materials on new (V, 3) vertex positions."""
        return replace(self, vertices=np.asarray(vertices, dtype=np.float64))


@dataclass
class Visual:
    """One visual mesh of a link; ``name`` is PartNet-Mobility's part name (``blade-5``)."""

    name: str | None
    mesh: SurfaceMesh
    source: Path | None = None


@dataclass
class Link:
    """A rigid link.

    ``label`` and ``motion`` come from ``semantics.txt`` (``link_0 hinge leg``:
    motion ``hinge``, label ``leg``); ``None`` where unknown.
    """

    name: str
    visuals: list[Visual] = field(default_factory=list)
    label: str | None = None
    motion: str | None = None


@dataclass
class Joint:
    """A joint between two links.

    Attributes:
        origin: (4, 4) pose of the child link frame in the parent link frame at q = 0.
        axis: (3,) unit axis in the child frame (URDF convention).
        lower, upper: limits in radians (revolute) or metres (prismatic); for a
            continuous or fixed joint both are 0 and ``limited`` is False.
    """

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    lower: float = 0.0
    upper: float = 0.0
    effort: float = 0.0
    velocity: float = 0.0

    @property
    def movable(self) -> bool:
        return self.type in MOVABLE_TYPES

    @property
    def limited(self) -> bool:
        return self.type in ("revolute", "prismatic")

    def motion(self, q: float) -> np.ndarray:
        """(4, 4) motion of the child frame for joint value ``q`` (radians or metres)."""
        if self.type in ("revolute", "continuous"):
            return axis_angle(self.axis, q)
        if self.type == "prismatic":
            return translation(self.axis / np.linalg.norm(self.axis) * q)
        return np.eye(4)


@dataclass
class Asset:
    """An articulated object.

    ``links`` keeps URDF order; ``joints`` form a tree rooted at :attr:`root`.
    Meshes are in the object frame (the root link frame) at the rest pose.
    """

    name: str
    links: dict[str, Link]
    joints: list[Joint]
    object_id: str = ""
    category: str = ""
    source: Path | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.root  # noqa: B018 - checks the tree on construction

    @property
    def root(self) -> str:
        """Name of the root link; raises :class:`UrdfError` if the joints do not form a tree."""
        return check_tree(self.links, self.joints, self.source)

    def joint(self, name: str) -> Joint:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(name)

    def child_joints(self, link: str) -> list[Joint]:
        return [j for j in self.joints if j.parent == link]

    def parent_joint(self, link: str) -> Joint | None:
        for j in self.joints:
            if j.child == link:
                return j
        return None

    def walk(self) -> Iterator[str]:
        """Link names parent before child (depth first, URDF order among siblings)."""
        stack = [self.root]
        while stack:
            name = stack.pop()
            yield name
            stack.extend(reversed([j.child for j in self.child_joints(name)]))

    def link_transforms(self, q: dict[str, float] | None = None) -> dict[str, np.ndarray]:
        """Forward kinematics: (4, 4) pose of each link frame in the object frame.

        ``q`` maps joint names to values (radians or metres); missing joints are at 0.
        """
        q = q or {}
        out = {self.root: np.eye(4)}
        for name in self.walk():
            for j in self.child_joints(name):
                out[j.child] = out[name] @ j.origin @ j.motion(q.get(j.name, 0.0))
        return out

    def with_limits(self, limits: dict[str, tuple[float, float]]) -> Asset:
        """A copy whose joints named in ``limits`` (name -> (lower, upper), radians or metres) take those limits."""
        joints = [replace(j, lower=limits[j.name][0], upper=limits[j.name][1]) if j.name in limits else j
                  for j in self.joints]
        return replace(self, joints=joints)

    def subtree(self, link: str) -> list[str]:
        """``link`` and every link below it."""
        out, stack = [], [link]
        while stack:
            name = stack.pop()
            out.append(name)
            stack.extend(j.child for j in self.child_joints(name))
        return out

    def repose_motion(self, name: str, value: float) -> np.ndarray:
        """(4, 4) object-frame motion of the links below joint ``name`` from rest to ``value``."""
        child = self.joint(name).child
        return self.link_transforms({name: value})[child] @ invert(self.link_transforms()[child])

    def reposed(self, name: str, value: float) -> Asset:
        """A copy whose rest pose has joint ``name`` at ``value`` (radians or metres): the links below it
        moved there (meshes in the object frame), the joint's origin with them, its limits counted
        from the new rest."""
        motion = self.repose_motion(name, value)
        below = set(self.subtree(self.joint(name).child))
        links = {n: replace(link, visuals=[replace(v, mesh=v.mesh.transformed(motion)) for v in link.visuals])
                 if n in below else link for n, link in self.links.items()}
        joints = [replace(j, origin=j.origin @ j.motion(value), lower=j.lower - value, upper=j.upper - value)
                  if j.name == name else j for j in self.joints]
        return replace(self, links=links, joints=joints)

    def movable_joints(self) -> list[Joint]:
        return [j for j in self.joints if j.movable]

    def all_vertices(self) -> np.ndarray:
        """(V, 3) every visual vertex of the object at rest, metres."""
        chunks = [v.mesh.vertices for link in self.links.values() for v in link.visuals]
        return np.concatenate(chunks) if chunks else np.zeros((0, 3))

    def bbox(self) -> np.ndarray:
        """(2, 3) the lowest and highest corner of the axis-aligned bounding box at rest, metres (zeros
        for an object with no visuals)."""
        v = self.all_vertices()
        return np.stack([v.min(0), v.max(0)]) if len(v) else np.zeros((2, 3))

    def bbox_diagonal(self) -> float:
        """Length of the axis-aligned bounding-box diagonal at rest, metres."""
        lo, hi = self.bbox()
        return float(np.linalg.norm(hi - lo))


def check_tree(links: dict[str, Link], joints: list[Joint], source: Path | None = None) -> str:
    """Check that ``joints`` connect ``links`` into one tree; return the root link's name.

    Raises :class:`UrdfError` naming the joint or link at fault.
    """
    where = source
    parents: dict[str, str] = {}
    names: set[str] = set()
    for j in joints:
        if j.name in names:
            raise UrdfError("two joints share this name", path=where, element=f"joint '{j.name}'",
                            fix="give every joint a unique name")
        names.add(j.name)
        for role, link in (("parent", j.parent), ("child", j.child)):
            if link not in links:
                raise UrdfError(f"{role} link '{link}' is not defined", path=where,
                                element=f"joint '{j.name}'", fix=f"add <link name=\"{link}\"/> or fix the name")
        if j.child in parents:
            raise UrdfError(f"link '{j.child}' has two parents ('{parents[j.child]}' and '{j.parent}')",
                            path=where, element=f"joint '{j.name}'",
                            fix="each link may be the child of one joint only")
        parents[j.child] = j.parent
    roots = [name for name in links if name not in parents]
    if len(roots) != 1:
        # with one parent per link, no root means a cycle; several roots mean a forest
        if not roots:
            raise UrdfError("the joints form a cycle (no link is without a parent)", path=where,
                            element="<robot>", fix="remove the joint that closes the loop")
        raise UrdfError(f"links {sorted(roots)} are not connected to one tree", path=where,
                        element="<robot>", fix="connect every link to the root with a joint")
    for start in parents:
        seen = {start}
        node = start
        while node in parents:
            node = parents[node]
            if node in seen:
                raise UrdfError(f"the joints form a cycle through link '{node}'", path=where,
                                element="<robot>", fix="remove the joint that closes the loop")
            seen.add(node)
    return roots[0]
