"""Reading PartNet-Mobility URDFs into :class:`~artiaug.asset.Asset` and writing assets back.

The reader parses with entity expansion, DTD loading and network access off, and
turns every pose into a (4, 4) matrix at once; strings live only here. Visual
meshes are placed in the object frame at the rest pose (forward kinematics with
all joints at 0, the visual ``<origin>`` and ``<mesh scale>`` applied).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import trimesh
from lxml import etree

from artiaug.asset import JOINT_TYPES, Asset, Joint, Link, SurfaceMesh, Visual
from artiaug.errors import MeshError, UrdfError
from artiaug.io.obj import read_obj
from artiaug.io.paths import resolve_inside
from artiaug.transforms import from_xyz_rpy

log = logging.getLogger(__name__)

_PARSER_OPTIONS = dict(resolve_entities=False, no_network=True, load_dtd=False, dtd_validation=False,
                       huge_tree=False, remove_comments=True)


def parse_xml(path: Path) -> etree._Element:
    """Parse an XML file safely; a DOCTYPE (and so any entity) is refused."""
    if not path.is_file():
        raise UrdfError("file does not exist", path=path, fix="point to a folder with a mobility.urdf")
    raw = path.read_bytes()
    if b"<!DOCTYPE" in raw or b"<!ENTITY" in raw:
        raise UrdfError("DOCTYPE declarations (and XML entities) are not allowed", path=path,
                        element="<!DOCTYPE>", fix="remove the DOCTYPE; URDF needs none")
    parser = etree.XMLParser(**_PARSER_OPTIONS)
    try:
        tree = etree.fromstring(raw, parser).getroottree()
    except etree.XMLSyntaxError as exc:
        raise UrdfError(f"malformed XML: {exc.msg}", path=path, element=f"line {exc.lineno}",
                        fix="repair the file; it must be well-formed XML") from exc
    if tree.docinfo.doctype or tree.docinfo.internalDTD is not None:
        raise UrdfError("DOCTYPE declarations (and XML entities) are not allowed", path=path,
                        element="<!DOCTYPE>", fix="remove the DOCTYPE; URDF needs none")
    return tree.getroot()


def _floats(text: str | None, count: int, default: tuple[float, ...], path: Path, element: str) -> np.ndarray:
    if text is None:
        return np.array(default, dtype=np.float64)
    try:
        values = np.array([float(t) for t in text.split()], dtype=np.float64)
    except ValueError as exc:
        raise UrdfError(f"'{text}' is not a list of numbers", path=path, element=element,
                        fix=f"write {count} numbers separated by spaces") from exc
    if len(values) != count:
        raise UrdfError(f"'{text}' has {len(values)} numbers, expected {count}", path=path, element=element,
                        fix=f"write {count} numbers separated by spaces")
    if not np.isfinite(values).all():
        raise UrdfError(f"'{text}' contains NaN or infinity", path=path, element=element,
                        fix="replace it with finite numbers")
    return values


def _origin(node: etree._Element, path: Path, element: str) -> np.ndarray:
    origin = node.find("origin")
    if origin is None:
        return np.eye(4)
    xyz = _floats(origin.get("xyz"), 3, (0.0, 0.0, 0.0), path, f"{element} <origin xyz>")
    rpy = _floats(origin.get("rpy"), 3, (0.0, 0.0, 0.0), path, f"{element} <origin rpy>")
    return from_xyz_rpy(xyz, rpy)


def _scalar(node: etree._Element, attr: str, default: float, path: Path, element: str) -> float:
    text = node.get(attr)
    if text is None:
        return default
    try:
        value = float(text)
    except ValueError as exc:
        raise UrdfError(f"{attr}='{text}' is not a number", path=path, element=element,
                        fix="write a finite number") from exc
    if not math.isfinite(value):
        raise UrdfError(f"{attr}='{text}' is not finite", path=path, element=element, fix="write a finite number")
    return value


def _read_joint(node: etree._Element, path: Path) -> Joint:
    name = node.get("name")
    element = f"joint '{name}'"
    if not name:
        raise UrdfError("joint without a name", path=path, element="<joint>", fix="add name=\"...\"")
    jtype = node.get("type")
    if node.find("mimic") is not None:
        log.warning("%s: %s: <mimic> is not supported; the joint is read as moving on its own", path, element)
    if jtype not in JOINT_TYPES:
        raise UrdfError(f"joint type '{jtype}' is not supported", path=path, element=element,
                        fix=f"use one of {', '.join(JOINT_TYPES)}")
    parent, child = node.find("parent"), node.find("child")
    if parent is None or child is None or not parent.get("link") or not child.get("link"):
        raise UrdfError("joint needs <parent link=...> and <child link=...>", path=path, element=element,
                        fix="add both elements")
    axis_node = node.find("axis")
    axis = _floats(axis_node.get("xyz") if axis_node is not None else None, 3, (1.0, 0.0, 0.0), path,
                   f"{element} <axis>")
    if jtype != "fixed":
        norm = np.linalg.norm(axis)
        if norm < 1e-12:
            raise UrdfError("axis is zero", path=path, element=f"{element} <axis>", fix="give a non-zero axis")
        axis = axis / norm
    lower = upper = effort = velocity = 0.0
    limit = node.find("limit")
    if jtype in ("revolute", "prismatic"):
        if limit is None:
            raise UrdfError(f"a {jtype} joint needs <limit lower=... upper=...>", path=path, element=element,
                            fix="add the limits" + (", or make the joint continuous" if jtype == "revolute" else ""))
        if limit.get("lower") is None or limit.get("upper") is None:  # URDF reads a missing one as 0
            raise UrdfError(f"a {jtype} joint's <limit> needs both lower and upper", path=path,
                            element=f"{element} <limit>",
                            fix="give both, or make the joint " + ("continuous or " if jtype == "revolute" else "")
                                + "fixed")
        lower = _scalar(limit, "lower", 0.0, path, f"{element} <limit>")
        upper = _scalar(limit, "upper", 0.0, path, f"{element} <limit>")
        if lower > upper:
            raise UrdfError(f"lower limit {lower} is above upper limit {upper}", path=path,
                            element=f"{element} <limit>", fix="swap the two values")
        if lower == upper:  # simulators read an empty range as no limit at all: the joint would swing free
            log.warning("%s: %s: lower and upper limits are both %g, so it cannot move; read as a fixed joint "
                        "at that value", path, element, lower)
            locked = Joint(name=name, type=jtype, parent=parent.get("link"), child=child.get("link"),
                           origin=_origin(node, path, element), axis=axis, lower=lower, upper=upper)
            return Joint(name=name, type="fixed", parent=locked.parent, child=locked.child,
                         origin=locked.origin @ locked.motion(lower), axis=axis)
    if limit is not None:
        effort = _scalar(limit, "effort", 0.0, path, f"{element} <limit>")
        velocity = _scalar(limit, "velocity", 0.0, path, f"{element} <limit>")
    return Joint(name=name, type=jtype, parent=parent.get("link"), child=child.get("link"),
                 origin=_origin(node, path, element), axis=axis, lower=lower, upper=upper,
                 effort=effort, velocity=velocity)


def _primitive(geometry: etree._Element, path: Path, element: str) -> SurfaceMesh | None:
    box, cyl, sph = geometry.find("box"), geometry.find("cylinder"), geometry.find("sphere")
    if box is not None:
        sizes = _floats(box.get("size"), 3, (0, 0, 0), path, f"{element} <box>")
        mesh = trimesh.creation.box(extents=sizes)
    elif cyl is not None:
        sizes = np.array([_scalar(cyl, "radius", 0.0, path, element), _scalar(cyl, "length", 0.0, path, element)])
        mesh = trimesh.creation.cylinder(radius=sizes[0], height=sizes[1], sections=32)
    elif sph is not None:
        sizes = np.array([_scalar(sph, "radius", 0.0, path, element)])
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        mesh.vertices = mesh.vertices * sizes[0]  # radius 0 gives a point, not NaN
    else:
        return None
    if (sizes < 0).any():
        raise UrdfError(f"a {geometry[0].tag} with a negative size {sizes.tolist()}", path=path, element=element,
                        fix="give sizes >= 0")
    if (sizes == 0).any() and sph is None:  # a sphere of radius 0 has no area: _sane leaves it out, saying so
        log.warning("%s: %s: a %s with a zero size %s is flat", path, element, geometry[0].tag, sizes.tolist())
    return SurfaceMesh(vertices=np.asarray(mesh.vertices), faces=np.asarray(mesh.faces))


def _read_visual(node: etree._Element, link_tf: np.ndarray, path: Path, root: Path, element: str,
                 cache: dict[Path, SurfaceMesh]) -> Visual:
    geometry = node.find("geometry")
    if geometry is None:
        raise UrdfError("visual without <geometry>", path=path, element=element, fix="add a <geometry>")
    local = _origin(node, path, element)
    mesh_node = geometry.find("mesh")
    source = None
    if mesh_node is not None:
        filename = mesh_node.get("filename")
        if not filename:
            raise MeshError("<mesh> without a filename", path=path, element=element, fix="add filename=\"...\"")
        source = resolve_inside(filename, path.parent, root, referrer=path, element=f"{element} <mesh>")
        if source.suffix.lower() != ".obj":
            raise MeshError(f"mesh format '{source.suffix}' is not supported", path=path,
                            element=f"{element} <mesh>", fix="convert the mesh to OBJ")
        if not source.is_file():
            raise MeshError(f"mesh '{filename}' does not exist", path=path, element=f"{element} <mesh>",
                            fix="restore the file or remove the element")
        if source not in cache:
            cache[source] = read_obj(source, root)
        mesh = cache[source]
        scale = _floats(mesh_node.get("scale"), 3, (1.0, 1.0, 1.0), path, f"{element} <mesh scale>")
        if np.any(scale == 0):
            raise MeshError("mesh scale has a zero component", path=path, element=f"{element} <mesh scale>",
                            fix="use a non-zero scale")
        normals = mesh.normals / scale  # inverse transpose of a diagonal scale
        lengths = np.linalg.norm(normals, axis=1, keepdims=True)
        normals = np.divide(normals, lengths, out=np.zeros_like(normals), where=lengths > 0)
        mesh = mesh.with_vertices(mesh.vertices * scale)
        mesh.normals = normals
        if np.prod(np.sign(scale)) < 0:  # a mirroring scale flips the winding
            mesh.faces = mesh.faces[:, ::-1].copy()
            mesh.face_uvs = mesh.face_uvs[:, ::-1].copy()
            mesh.face_normals = mesh.face_normals[:, ::-1].copy()
    else:
        mesh = _primitive(geometry, path, element)
        if mesh is None:
            raise UrdfError("geometry is not a mesh, box, cylinder or sphere", path=path, element=element,
                            fix="use one of those geometry types")
    return Visual(name=node.get("name"), mesh=mesh.transformed(link_tf @ local), source=source)


def read_joints(robot: etree._Element, path: Path) -> list[Joint]:
    """The joints of a parsed URDF (``robot``, read from ``path``), checked like :func:`read_urdf` checks them."""
    return [_read_joint(node, path) for node in robot.findall("joint")]


def read_urdf(path: Path, root: Path | None = None) -> Asset:
    """Read a URDF into an :class:`Asset` (meshes in the object frame at rest).

    ``root`` bounds every file reference (default: the URDF's folder).
    """
    path = Path(path).resolve()
    root = (root or path.parent).resolve()
    robot = parse_xml(path)
    if robot.tag != "robot":
        raise UrdfError(f"root element is <{robot.tag}>, not <robot>", path=path, element=f"<{robot.tag}>",
                        fix="a URDF starts with <robot name=...>")
    link_nodes: dict[str, etree._Element] = {}
    for node in robot.findall("link"):
        name = node.get("name")
        if not name:
            raise UrdfError("link without a name", path=path, element="<link>", fix="add name=\"...\"")
        if name in link_nodes:
            raise UrdfError("two links share this name", path=path, element=f"link '{name}'",
                            fix="give every link a unique name")
        link_nodes[name] = node
    if not link_nodes:
        raise UrdfError("no <link> elements", path=path, element="<robot>", fix="a URDF needs at least one link")
    skeleton = Asset(name=robot.get("name") or path.parent.name,
                     links={name: Link(name) for name in link_nodes}, joints=read_joints(robot, path), source=path)
    transforms = skeleton.link_transforms()
    cache: dict[Path, SurfaceMesh] = {}
    placed: list[tuple[str, str, Visual]] = []
    for name, node in link_nodes.items():
        for i, v in enumerate(node.findall("visual")):
            element = f"link '{name}' <visual> {i}"
            placed.append((name, element, _read_visual(v, transforms[name], path, root, element, cache)))
    for name, _, visual in _sane(placed, path):
        skeleton.links[name].visuals.append(visual)
    return skeleton


FARTHEST = 1e4
"""Metres: no articulated object reaches this far from its origin; a mesh that does has the wrong units or scale."""


SPREAD = 1e4
"""No visual of an object reaches farther from its origin than this many times the median size of its visuals
(their bounding-box diagonals): a sliver 5 km out on a 10 cm object is a unit or scale error, not a part."""


def _sane(placed: list[tuple[str, str, Visual]], path: Path) -> list[tuple[str, str, Visual]]:
    """The placed visuals (link, element, visual) whose geometry simulators can use: one that is not
    finite, or reaches :data:`FARTHEST` metres, or :data:`SPREAD` times the median size of the
    object's visuals, from the origin (a vertex at 1e30, a scale of 1e150), is a :class:`MeshError`;
    one with no area at all (every triangle collapsed: a sphere of radius 0, a scale of 1e-300) is
    left out with a warning, and a link all of whose visuals are so is a :class:`MeshError` (the part
    would vanish from the asset)."""
    measured = []
    for _, element, visual in placed:
        v = visual.mesh.vertices
        where = visual.source or path
        if not np.isfinite(v).all():
            raise MeshError("vertices are not finite once scaled and placed", path=where, element=element,
                            fix="check the <mesh scale> and <origin> of the visual")
        reach = float(np.abs(v).max()) if len(v) else 0.0
        if reach > FARTHEST:
            raise MeshError(f"the mesh reaches {reach:.3g} m from the object's origin", path=where, element=element,
                            fix="check the mesh's units, its <mesh scale> and the <origin>")
        area = float(trimesh.triangles.area(v[visual.mesh.faces]).sum())
        size = float(np.linalg.norm(np.ptp(v, axis=0))) if len(v) else 0.0
        measured.append((reach, size, size > 0.0 and area > 1e-12 * size**2))
    sizes = [size for _, size, has_area in measured if has_area]
    median = float(np.median(sizes)) if sizes else 0.0
    kept, emptied = [], {}
    for (name, element, visual), (reach, _, has_area) in zip(placed, measured, strict=True):
        if median > 0.0 and reach > SPREAD * median:
            raise MeshError(f"the mesh reaches {reach:.3g} m from the object's origin, {reach / median:.3g} times "
                            f"the median size of its visuals ({median:.3g} m)", path=visual.source or path,
                            element=element, fix="check the mesh's units, its <mesh scale> and the <origin>")
        if not has_area:
            log.warning("%s: %s: the mesh has no area (every triangle collapsed); it is left out", path, element)
            emptied.setdefault(name, element)
            continue
        kept.append((name, element, visual))
    shown = {name for name, _, _ in kept}
    for name, element in emptied.items():
        if name not in shown:
            raise MeshError(f"every visual of link '{name}' has no area, so the part would vanish", path=path,
                            element=element, fix="check the <mesh scale> and the sizes of its visuals")
    return kept
