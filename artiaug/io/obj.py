"""Reading and writing Wavefront OBJ/MTL with topology, UVs and materials kept.

Generated assets are written by moving the vertices of the original meshes, so a
round trip must keep every face, texture coordinate, normal and material use in
place. General mesh loaders (trimesh included) re-index vertices at UV seams and
merge or split materials, which would break that correspondence; this module
keeps the OBJ's own indexing instead and hands plain arrays to the rest of the
code. Polygons are triangulated as fans; ``l``/``p`` elements, groups and
smoothing groups are dropped (no simulator uses them).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from artiaug.asset import Material, SurfaceMesh
from artiaug.errors import MeshError
from artiaug.io.paths import resolve_inside

log = logging.getLogger(__name__)

TEXTURE_KEYS = ("map_Kd", "map_Ka", "map_Ks", "map_Ns", "map_d", "map_bump", "bump", "disp", "norm", "map_Bump")


def read_obj(path: Path, root: Path) -> SurfaceMesh:
    """Read an OBJ file (and the MTL files it names) into a :class:`SurfaceMesh`.

    Vertices are in the file's own units and frame. ``root`` is the object
    folder: MTL and texture references that leave it are refused. Raises
    :class:`MeshError` for a missing, empty, non-finite or badly indexed file.
    """
    if not path.is_file():
        raise MeshError("mesh file does not exist", path=path, fix="check the <mesh filename> in the URDF")
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise MeshError(f"cannot read mesh: {exc.strerror}", path=path) from exc
    verts: list[str] = []
    uvs: list[list[str]] = []
    normals: list[str] = []
    faces: list[tuple[list[str], int, tuple[int, int, int]]] = []
    mtllibs: list[str] = []
    material_names: list[str] = []
    material_index: dict[str, int] = {}
    current = -1
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line[0] == "#":
            continue
        key, *more = line.split(None, 1)  # any whitespace separates, tabs included
        rest = more[0] if more else ""
        if key == "v":
            parts = rest.split()
            if len(parts) < 3:
                raise MeshError("vertex needs three coordinates", path=path, element=f"line {lineno}",
                                fix="fix or re-export the mesh")
            verts.append(" ".join(parts[:3]))
        elif key == "vt":
            parts = rest.split()
            uvs.append([*parts, "0", "0"][:2])
        elif key == "vn":
            normals.append(rest)
        elif key == "f":
            tokens = rest.split()
            if len(tokens) < 3:
                raise MeshError("face needs at least three vertices", path=path, element=f"line {lineno}",
                                fix="fix or re-export the mesh")
            faces.append((tokens, current, (len(verts), len(uvs), len(normals))))  # a negative index counts back
        elif key == "usemtl":
            name = rest.strip()
            if name not in material_index:
                material_index[name] = len(material_names)
                material_names.append(name)
            current = material_index[name]
        elif key == "mtllib":
            mtllibs.append(rest.strip())
    if not verts or not faces:
        raise MeshError("mesh has no vertices or no faces", path=path,
                        fix="remove the <visual>/<collision> that names it or export the mesh again")
    try:
        v = np.array(" ".join(verts).split(), dtype=np.float64).reshape(-1, 3)
        vt = np.array(uvs, dtype=np.float64).reshape(-1, 2)
        vn = np.array(" ".join(normals).split(), dtype=np.float64).reshape(-1, 3)
    except ValueError as exc:
        raise MeshError(f"unreadable number ({exc})", path=path, fix="fix or re-export the mesh") from exc
    if not np.isfinite(v).all():
        bad = int(np.flatnonzero(~np.isfinite(v).all(axis=1))[0]) + 1
        raise MeshError(f"vertex {bad} is NaN or infinite", path=path, element=f"vertex {bad}",
                        fix="fix or re-export the mesh")
    tri_v, tri_t, tri_n, tri_m = _triangulate(faces, (len(v), len(vt), len(vn)), path)
    if len(vn):
        norms = np.linalg.norm(vn, axis=1, keepdims=True)
        vn = np.divide(vn, norms, out=np.zeros_like(vn), where=norms > 0)
    library = _read_mtllibs(mtllibs, path, root)
    materials = tuple(library.get(name, Material(name, (), ())) for name in material_names)
    for name in material_names:
        if name not in library:
            log.warning("%s: material '%s' is not defined in its MTL files; it is kept without properties",
                        path, name)
    return SurfaceMesh(vertices=v, faces=tri_v, normals=vn, face_normals=tri_n, uvs=vt, face_uvs=tri_t,
                       face_materials=tri_m, materials=materials)


def _triangulate(faces: list[tuple[list[str], int, tuple[int, int, int]]], totals: tuple[int, int, int],
                 path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Fan-triangulate OBJ face records (tokens, material, the v, vt and vn counts read before the
    face: a negative index counts back from there) -> (F, 3) v, vt, vn indices (-1 absent) and (F,)
    materials; ``totals`` are the file's v, vt and vn counts."""
    out_v: list[tuple[int, int, int]] = []
    out_t: list[tuple[int, int, int]] = []
    out_n: list[tuple[int, int, int]] = []
    out_m: list[int] = []

    def index(text: str, which: int, before: tuple[int, int, int]) -> int:
        if not text:
            return -1
        i = int(text)
        i = i - 1 if i > 0 else before[which] + i if i < 0 else -1  # 0 is no index at all
        if not 0 <= i < totals[which]:
            raise MeshError(f"face refers to {('vertex', 'texture coordinate', 'normal')[which]} {text}, "
                            f"which does not exist", path=path, fix="fix or re-export the mesh")
        return i

    try:
        for tokens, material, before in faces:
            corners = []
            for tok in tokens:
                parts = tok.split("/")
                parts += [""] * (3 - len(parts))
                corners.append(tuple(index(parts[k], k, before) for k in range(3)))
            for k in range(1, len(corners) - 1):
                a, b, c = corners[0], corners[k], corners[k + 1]
                out_v.append((a[0], b[0], c[0]))
                out_t.append((a[1], b[1], c[1]))
                out_n.append((a[2], b[2], c[2]))
                out_m.append(material)
    except ValueError as exc:
        raise MeshError(f"unreadable face index ({exc})", path=path, fix="fix or re-export the mesh") from exc
    return (np.array(out_v, dtype=np.int64), np.array(out_t, dtype=np.int64),
            np.array(out_n, dtype=np.int64), np.array(out_m, dtype=np.int64))


def _read_mtllibs(names: list[str], obj_path: Path, root: Path) -> dict[str, Material]:
    materials: dict[str, Material] = {}
    for name in names:
        mtl = resolve_inside(name, obj_path.parent, root, referrer=obj_path, element=f"mtllib {name}")
        if not mtl.is_file():
            log.warning("%s: material library '%s' does not exist; its materials are kept without properties",
                        obj_path, name)
            continue
        materials.update(read_mtl(mtl, root))
    return materials


def _texture_file(value: str, mtl: Path, root: Path, key: str) -> tuple[Path | None, str]:
    """The file a texture statement's ``value`` names (after its options, such as ``-s 1 1 1``; the
    name may hold spaces) -> (the resolved path, or None where no such file exists; the reference)."""
    tokens = value.split()
    for start in range(len(tokens)):  # the longest tail of the statement that is a file
        reference = " ".join(tokens[start:])
        texture = resolve_inside(reference, mtl.parent, root, referrer=mtl, element=f"{key} {reference}")
        if texture.is_file():
            return texture, reference
    return None, tokens[-1] if tokens else ""


def _is_image(path: Path) -> bool:
    """Whether ``path`` holds an image Pillow can read (its header checked, not the whole file)."""
    try:
        with Image.open(path) as image:
            image.verify()
    except (OSError, UnidentifiedImageError, SyntaxError, ValueError):
        return False
    return True


def read_mtl(path: Path, root: Path) -> dict[str, Material]:
    """Parse an MTL file -> {material name: :class:`Material`}, texture paths resolved and checked."""
    blocks: dict[str, tuple[list[tuple[str, str]], list[tuple[str, Path]]]] = {}
    current: str | None = None
    for raw in path.read_text(encoding="utf-8", errors="replace").splitlines():
        line = raw.strip()
        if not line or line[0] == "#":
            continue
        key, _, value = line.partition(" ")
        value = value.strip()
        if key == "newmtl":
            current = value
            blocks[current] = ([], [])
        elif current is None:
            continue
        elif key in TEXTURE_KEYS:
            texture, reference = _texture_file(value, path, root, key)
            if texture is None:
                log.warning("%s: texture '%s' of material '%s' does not exist; dropped", path, reference, current)
            elif not _is_image(texture):
                log.warning("%s: texture '%s' of material '%s' is not an image; dropped", path, reference, current)
            else:
                blocks[current][1].append((key, texture))
        else:
            blocks[current][0].append((key, value))
    return {name: Material(name, tuple(st), tuple(tx)) for name, (st, tx) in blocks.items()}


def write_obj(mesh: SurfaceMesh, path: Path, *, mtl_name: str | None = None,
              texture_names: dict[Path, str] | None = None) -> None:
    """Write ``mesh`` as an OBJ; with ``mtl_name``, also its materials as that MTL beside it.

    ``texture_names`` maps each texture source path to the reference the MTL
    should use (relative to the MTL file); textures are not copied here.
    """
    lines: list[str] = []
    used = list(mesh.materials)
    if mtl_name and used:
        lines.append(f"mtllib {mtl_name}")
    uvs, face_uvs = _complete(mesh.uvs, mesh.face_uvs)
    normals, face_normals = _complete(mesh.normals, mesh.face_normals)
    lines.extend(f"v {x:.10g} {y:.10g} {z:.10g}" for x, y, z in mesh.vertices)
    lines.extend(f"vt {u:.10g} {v:.10g}" for u, v in uvs)
    lines.extend(f"vn {x:.6g} {y:.6g} {z:.6g}" for x, y, z in normals)
    current = None
    fv, ft, fn, fm = mesh.faces + 1, face_uvs + 1, face_normals + 1, mesh.face_materials
    for f in range(len(fv)):
        if fm[f] != current:
            current = fm[f]
            if current >= 0 and mtl_name:
                lines.append(f"usemtl {mesh.materials[current].name}")
        lines.append("f " + " ".join(_corner(fv[f, k], ft[f, k], fn[f, k]) for k in range(3)))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    if mtl_name and used:
        write_mtl(used, path.parent / mtl_name, texture_names or {})


def _complete(values: np.ndarray, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Give corners without a texture coordinate (or normal) a placeholder, if other corners have one.

    Simulators drop all texture coordinates of a mesh in which some faces lack
    them; a zero placeholder keeps the others. Returns (values, (F, 3) index).
    """
    missing = index < 0
    if not missing.any() or missing.all():
        return values, index
    index = index.copy()
    index[missing] = len(values)
    return np.concatenate([values, np.zeros((1, values.shape[1]))]), index


def _corner(v: int, t: int, n: int) -> str:
    if t > 0 and n > 0:
        return f"{v}/{t}/{n}"
    if t > 0:
        return f"{v}/{t}"
    if n > 0:
        return f"{v}//{n}"
    return str(v)


def write_mtl(materials: list[Material], path: Path, texture_names: dict[Path, str]) -> None:
    """Write materials as an MTL file; texture references come from ``texture_names``."""
    lines: list[str] = []
    for m in materials:
        lines.append(f"newmtl {m.name}")
        lines.extend(f"{k} {v}".rstrip() for k, v in m.statements)
        lines.extend(f"{k} {texture_names[src]}" for k, src in m.textures if src in texture_names)
        lines.append("")
    path.write_text("\n".join(lines), encoding="utf-8")
