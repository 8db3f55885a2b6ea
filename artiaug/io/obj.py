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

import itertools
import logging
import re
import warnings
from array import array
from dataclasses import dataclass, field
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
    uvs: list[str] = []
    normals: list[str] = []
    faces = _Faces()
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
        if key == "f":  # the counts so far matter only to an index that counts back (negative)
            faces.add(rest, current, lineno, (len(verts), len(uvs), len(normals)) if "-" in rest else None)
        elif key == "v":
            parts = rest.split()
            if len(parts) < 3:
                raise MeshError("vertex needs three coordinates", path=path, element=f"line {lineno}",
                                fix="fix or re-export the mesh")
            verts.append(rest if len(parts) == 3 else " ".join(parts[:3]))
        elif key == "vt":
            parts = rest.split()
            uvs.append(" ".join([*parts, "0", "0"][:2]))
        elif key == "vn":
            normals.append(rest)
        elif key == "usemtl":
            name = rest.strip()
            if name not in material_index:
                material_index[name] = len(material_names)
                material_names.append(name)
            current = material_index[name]
        elif key == "mtllib":
            mtllibs.append(rest.strip())
    if not verts or not faces.rests:
        raise MeshError("mesh has no vertices or no faces", path=path,
                        fix="remove the <visual>/<collision> that names it or export the mesh again")
    try:
        v, vt, vn = (_numbers(lines, width) for lines, width in ((verts, 3), (uvs, 2), (normals, 3)))
    except ValueError as exc:
        raise MeshError(f"unreadable number ({exc})", path=path, fix="fix or re-export the mesh") from exc
    if not np.isfinite(v).all():
        bad = int(np.flatnonzero(~np.isfinite(v).all(axis=1))[0]) + 1
        raise MeshError(f"vertex {bad} is NaN or infinite", path=path, element=f"vertex {bad}",
                        fix="fix or re-export the mesh")
    tri_v, tri_t, tri_n, tri_m = faces.triangulate((len(v), len(vt), len(vn)), path)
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


def _numbers(lines: list[str], width: int) -> np.ndarray:
    """(len(lines), width) float64 of lines of ``width`` numbers each; ValueError where one is not a number."""
    block = "\n".join(lines)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy warns (and will raise) where a word is no number
        try:
            values = np.fromstring(block, dtype=np.float64, sep=" ")
        except (ValueError, DeprecationWarning):
            values = np.zeros(0)
    if values.size != width * len(lines):  # the word-by-word reader says which word is no number
        values = np.array(block.split(), dtype=np.float64)
    return values.reshape(-1, width)


_INDEX = r"\d{1,18}"
_KINDS = ("vertex", "texture coordinate", "normal")


def _triangle_form(token: str) -> tuple[re.Pattern[str], tuple[int, ...]] | None:
    """For a face corner written as ``token`` (``v``, ``v/vt``, ``v/vt/vn`` or ``v//vn``): the pattern of a
    triangle all of whose corners are written alike with positive indices, and which of v, vt, vn the
    corner's numbers are; None for any other corner."""
    slashes = token.count("/")
    if "//" in token and slashes == 2:
        corner, fields = f"{_INDEX}//{_INDEX}", (0, 2)
    elif slashes <= 2:
        corner, fields = "/".join([_INDEX] * (slashes + 1)), (0, 1, 2)[: slashes + 1]
    else:
        return None
    return re.compile(rf"{corner}[ \t]+{corner}[ \t]+{corner}"), fields


@dataclass
class _Faces:
    """The ``f`` statements of an OBJ file as read: each one's text after ``f``, material (-1 none),
    line and, where an index counts back (negative), the v, vt and vn counts read before it."""

    rests: list[str] = field(default_factory=list)
    materials: array = field(default_factory=lambda: array("q"))
    lines: array = field(default_factory=lambda: array("q"))
    before: dict[int, tuple[int, int, int]] = field(default_factory=dict)

    def add(self, rest: str, material: int, lineno: int, before: tuple[int, int, int] | None) -> None:
        if before is not None:
            self.before[len(self.rests)] = before
        self.rests.append(rest)
        self.materials.append(material)
        self.lines.append(lineno)

    def triangulate(self, totals: tuple[int, int, int], path: Path
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Fan-triangulate -> (F, 3) v, vt and vn indices (-1 absent) and (F,) materials; ``totals`` are
        the file's v, vt and vn counts. Triangles written like the file's first corner (nearly every
        face of a real mesh) are parsed as one block; polygons, mixed corners and negative indices
        face by face."""
        count = len(self.rests)
        first = self.rests[0].split()
        form = _triangle_form(first[0]) if first else None
        bulk = np.zeros(count, bool)
        text = "\n".join(self.rests)
        if form is not None:
            pattern, fields = form
            if re.fullmatch(rf"(?:{pattern.pattern}\n)*{pattern.pattern}", text):
                bulk[:] = True
            else:
                bulk = np.array([pattern.fullmatch(rest) is not None for rest in self.rests], bool)
                text = "\n".join(rest for rest, b in zip(self.rests, bulk, strict=True) if b)
        per_face = np.ones(count, np.int64)  # triangles of each face
        general = {int(f): self._corners(int(f), totals, path) for f in np.flatnonzero(~bulk)}
        for f, corners in general.items():
            per_face[f] = len(corners) - 2
        offsets = np.concatenate([[0], np.cumsum(per_face)])
        out = np.full((int(offsets[-1]), 3, 3), -1, np.int64)
        if form is not None and bulk.any():
            numbers = np.fromstring(text.replace("/", " "), dtype=np.int64, sep=" ").reshape(-1, 3, len(fields))
            if (numbers < 1).any():  # 0 is no OBJ index
                raise MeshError(f"face refers to {_KINDS[fields[int(np.argwhere(numbers < 1)[0, 2])]]} 0, which "
                                f"does not exist", path=path, fix="fix or re-export the mesh")
            rows = offsets[:-1][bulk]
            for k, which in enumerate(fields):
                out[rows, :, which] = numbers[:, :, k] - 1
        for f, corners in general.items():
            for k in range(1, len(corners) - 1):
                out[offsets[f] + k - 1] = [corners[0], corners[k], corners[k + 1]]
        for which, name in enumerate(_KINDS):
            index = out[:, :, which]
            bad = index >= totals[which]
            if bad.any():
                raise MeshError(f"face refers to {name} {int(index[bad][0]) + 1}, which does not exist",
                                path=path, fix="fix or re-export the mesh")
        if (out[:, :, 0] < 0).any():
            raise MeshError("a face corner has no vertex index", path=path, fix="fix or re-export the mesh")
        materials = np.repeat(np.frombuffer(self.materials, np.int64), per_face)
        return out[:, :, 0], out[:, :, 1], out[:, :, 2], materials

    def _corners(self, f: int, totals: tuple[int, int, int], path: Path) -> list[tuple[int, int, int]]:
        """The (v, vt, vn) indices (-1 absent) of face ``f``'s corners, read one by one."""
        tokens = self.rests[f].split()
        if len(tokens) < 3:
            raise MeshError("face needs at least three vertices", path=path, element=f"line {self.lines[f]}",
                            fix="fix or re-export the mesh")
        before = self.before.get(f, totals)

        def index(text: str, which: int) -> int:
            if not text:
                return -1
            i = int(text)
            i = i - 1 if i > 0 else before[which] + i if i < 0 else -1  # 0 is no index at all
            if not 0 <= i < totals[which]:
                raise MeshError(f"face refers to {_KINDS[which]} {text}, "
                                f"which does not exist", path=path, fix="fix or re-export the mesh")
            return i

        try:
            return [tuple(index(([*tok.split("/"), "", ""])[k], k) for k in range(3)) for tok in tokens]
        except ValueError as exc:
            raise MeshError(f"unreadable face index ({exc})", path=path, element=f"line {self.lines[f]}",
                            fix="fix or re-export the mesh") from exc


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
    lines.extend(map("v {:.10g} {:.10g} {:.10g}".format, *mesh.vertices.T.tolist()))
    lines.extend(map("vt {:.10g} {:.10g}".format, *uvs.T.tolist()))
    lines.extend(map("vn {:.6g} {:.6g} {:.6g}".format, *normals.T.tolist()))
    # every corner of the mesh is written alike: _complete leaves a texture coordinate (or normal)
    # on every corner or on none
    fields = [mesh.faces + 1, *(index + 1 for index in (face_uvs, face_normals) if (index >= 0).any())]
    corner = {1: "{}", 2: "{}/{}" if (face_uvs >= 0).any() else "{}//{}", 3: "{}/{}/{}"}[len(fields)]
    face = "f " + " ".join([corner] * 3)
    columns = [f[:, k].tolist() for k in range(3) for f in fields]
    fm = mesh.face_materials
    starts = [0, *(np.flatnonzero(fm[1:] != fm[:-1]) + 1).tolist(), len(fm)] if len(fm) else []
    for a, b in itertools.pairwise(starts):
        if fm[a] >= 0 and mtl_name:
            lines.append(f"usemtl {mesh.materials[fm[a]].name}")
        lines.extend(map(face.format, *(column[a:b] for column in columns)))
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


def write_mtl(materials: list[Material], path: Path, texture_names: dict[Path, str]) -> None:
    """Write materials as an MTL file; texture references come from ``texture_names``."""
    lines: list[str] = []
    for m in materials:
        lines.append(f"newmtl {m.name}")
        lines.extend(f"{k} {v}".rstrip() for k, v in m.statements)
        lines.extend(f"{k} {texture_names[src]}" for k, src in m.textures if src in texture_names)
        lines.append("")
    path.write_text("\n".join(lines), encoding="utf-8")
