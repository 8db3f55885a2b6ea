"""Headless pictures of assets: textured thumbnails with MuJoCo's renderer, and contact sheets.

Rendering needs an OpenGL context without a screen: EGL (Mesa's software
driver works on a CPU-only machine) or OSMesa, chosen through ``MUJOCO_GL``
(``egl`` unless already set when :mod:`artiaug` is imported). The visual meshes are drawn at rest with their
materials: a textured material shows its texture, any other its diffuse colour.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from artiaug.asset import Asset, Material, SurfaceMesh
from artiaug.errors import ArtiaugError


class RenderError(ArtiaugError):
    """No offscreen OpenGL context, or a scene MuJoCo will not compile."""


def _rgba(material: Material | None) -> list[float]:
    if material is not None:
        for key, value in material.statements:
            if key == "Kd":
                rgb = [float(v) for v in value.split()[:3]]
                if len(rgb) == 3:
                    return [*rgb, 1.0]
    return [0.7, 0.7, 0.7, 1.0]


def _texture(material: Material | None) -> Path | None:
    if material is None:
        return None
    found = dict(material.textures)
    return found.get("map_Kd") or next(iter(found.values()), None)


def _submeshes(mesh: SurfaceMesh) -> list[tuple[int, np.ndarray]]:
    """(material index, face indices) of each material used by ``mesh``."""
    return [(int(m), np.flatnonzero(mesh.face_materials == m)) for m in np.unique(mesh.face_materials)]


FOVY = 45.0
"""Vertical field of view of the camera, degrees."""
SHEET_VIEW = (135.0, -25.0)
"""(azimuth, elevation) in degrees of a picture by default, and of contact sheets."""
VIEWS = ((45.0, -25.0), SHEET_VIEW, (250.0, -25.0))
"""(azimuth, elevation) in degrees of the views :func:`appearance_difference` and :func:`part_colours` compare."""


LINK_MARK = "@"
"""Separates a scene geom's own name from the link it shows (``m3@link_0``)."""


def scene(asset: Asset):
    """An MjSpec holding every visual mesh of ``asset`` at rest, with its materials and textures; each
    geom is named after the link it shows (see :data:`LINK_MARK`)."""
    import mujoco
    from PIL import Image

    spec = mujoco.MjSpec()
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 1024, 1024
    spec.visual.global_.fovy = FOVY
    spec.visual.headlight.ambient = [0.45, 0.45, 0.45]
    spec.visual.headlight.diffuse = [0.6, 0.6, 0.6]
    sky = spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                           builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, width=64, height=64)
    sky.rgb1, sky.rgb2 = [1.0, 1.0, 1.0], [0.82, 0.86, 0.92]
    spec.worldbody.add_light(pos=[0.0, 0.0, 10.0], dir=[0.0, 0.0, -1.0], diffuse=[0.4, 0.4, 0.4])
    textures: dict[Path, str] = {}
    count = 0
    for link in asset.links.values():
        for visual in link.visuals:
            mesh = visual.mesh
            for material_index, faces in _submeshes(mesh):
                tri = mesh.vertices[mesh.faces[faces]]
                if np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum() < 2e-12:
                    continue  # nothing to see (under a square micrometre), and MuJoCo refuses it
                material = mesh.materials[material_index] if material_index >= 0 else None
                used, inverse = np.unique(mesh.faces[faces], return_inverse=True)
                vertices = mesh.vertices[used]
                if len(vertices) < 4:  # MuJoCo wants four vertices in a mesh: add an unused one
                    vertices = np.concatenate([vertices, vertices.mean(axis=0, keepdims=True)])
                name = f"m{count}"
                count += 1
                m = spec.add_mesh(name=name)
                m.uservert = vertices.astype(np.float32).ravel().tolist()
                m.userface = inverse.reshape(-1, 3).astype(np.int32).ravel().tolist()
                m.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
                geom = spec.worldbody.add_geom(name=f"{name}{LINK_MARK}{link.name}", type=mujoco.mjtGeom.mjGEOM_MESH,
                                               meshname=name, contype=0, conaffinity=0, rgba=_rgba(material))
                source = _texture(material)
                face_uvs = mesh.face_uvs[faces]
                if source is not None and source.is_file() and len(mesh.uvs) and (face_uvs >= 0).all():
                    m.usertexcoord = mesh.uvs.astype(np.float32).ravel().tolist()
                    m.userfacetexcoord = face_uvs.astype(np.int32).ravel().tolist()
                    if source not in textures:
                        image = np.asarray(Image.open(source).convert("RGB"))[::-1]
                        tex = spec.add_texture(name=f"t{len(textures)}", type=mujoco.mjtTexture.mjTEXTURE_2D)
                        tex.width, tex.height, tex.nchannel = image.shape[1], image.shape[0], 3
                        tex.data = image.tobytes()
                        textures[source] = tex.name
                    mat = spec.add_material(name=f"mat{count}")
                    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = textures[source]
                    geom.material = mat.name
                    geom.rgba = [1.0, 1.0, 1.0, 1.0]
    return spec


def framing(*assets: Asset, azimuth: float = SHEET_VIEW[0], elevation: float = SHEET_VIEW[1]
            ) -> tuple[np.ndarray, float]:
    """Camera target (3,) and distance (metres) that fit every one of ``assets`` in a picture seen
    from ``azimuth`` and ``elevation`` (degrees, MuJoCo's free-camera convention).

    The camera looks at the centre of their joint bounding box from the least distance at which
    every corner of the box falls inside the field of view (:data:`FOVY`; the pictures are
    square), with a border of 8% of the half-width.
    """
    vertices = np.concatenate([a.all_vertices() for a in assets])
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    centre = (lo + hi) / 2
    az, el = np.radians(azimuth), np.radians(elevation)
    forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    up = np.array([-np.sin(el) * np.cos(az), -np.sin(el) * np.sin(az), np.cos(el)])
    right = np.cross(forward, up)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]) - centre
    reach = np.tan(np.radians(FOVY) / 2) / 1.08
    # a corner c is seen at depth d + c.forward; it fits while |c.right|, |c.up| <= reach x depth
    lateral = np.maximum(np.abs(corners @ right), np.abs(corners @ up))
    distance = float(np.max(lateral / reach - corners @ forward))
    return centre, max(distance, 1e-6)


def render(asset: Asset, size: int = 256, azimuth: float = SHEET_VIEW[0], elevation: float = SHEET_VIEW[1],
           frame: tuple[np.ndarray, float] | None = None) -> np.ndarray:
    """(size, size, 3) uint8 picture of ``asset`` at rest, framed on ``frame`` (default: its own
    :func:`framing`; pass another object's to compare sizes)."""
    return _render(asset, size, azimuth, elevation, frame)[0]


def part_colours(asset: Asset, size: int = 128, views: tuple[tuple[float, float], ...] = VIEWS
                 ) -> dict[str, np.ndarray]:
    """Link -> (3,) mean colour (0-255) of the pixels that show it, over the pictures of ``views``
    (the links no view shows are left out)."""
    sums: dict[str, np.ndarray] = {}
    counts: dict[str, int] = {}
    for azimuth, elevation in views:
        image, links = _render(asset, size, azimuth, elevation, None, segment=True)
        assert links is not None
        for link in np.unique(links):
            if link:
                seen = links == link
                sums[link] = sums.get(link, np.zeros(3)) + image[seen].astype(np.float64).sum(axis=0)
                counts[link] = counts.get(link, 0) + int(seen.sum())
    return {link: sums[link] / counts[link] for link in sums}


def _render(asset: Asset, size: int, azimuth: float, elevation: float, frame: tuple[np.ndarray, float] | None,
            segment: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """The picture and, with ``segment``, (size, size) the link each pixel shows ("" for none)."""
    import mujoco

    try:
        model = scene(asset).compile()
    except ValueError as exc:
        raise RenderError(f"cannot build the scene ({exc})", element=asset.name,
                          fix="validate the asset first") from exc
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    centre, distance = frame or framing(asset, azimuth=azimuth, elevation=elevation)
    camera = mujoco.MjvCamera()
    camera.lookat[:] = centre
    camera.distance = distance
    camera.azimuth, camera.elevation = azimuth, elevation
    try:
        renderer = mujoco.Renderer(model, size, size)
    except Exception as exc:  # the GL backends raise assorted types
        raise RenderError(f"no offscreen OpenGL context ({exc})", element=f"MUJOCO_GL={os.environ['MUJOCO_GL']}",
                          fix="install Mesa's EGL (Debian: libegl1 libgl1-mesa-dri) or set MUJOCO_GL=osmesa") from exc
    try:
        renderer.update_scene(data, camera=camera)
        image = renderer.render().copy()
        links = None
        if segment:
            renderer.enable_segmentation_rendering()
            renderer.update_scene(data, camera=camera)
            ids = renderer.render()
            owner = np.array(["", *(model.geom(g).name.rpartition(LINK_MARK)[2] for g in range(model.ngeom))],
                             dtype=object)
            geom = np.where(ids[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), ids[..., 0], -1)
            links = owner[geom + 1]
        return image, links
    finally:
        renderer.close()


def appearance_difference(original: Asset, other: Asset, size: int = 256,
                          views: tuple[tuple[float, float], ...] = VIEWS) -> list[float]:
    """Per view, the mean absolute difference (of 255, over every pixel and channel) between
    pictures of ``original`` and ``other`` at rest, both framed on ``original``."""
    out = []
    for azimuth, elevation in views:
        frame = framing(original, azimuth=azimuth, elevation=elevation)
        a = render(original, size, azimuth, elevation, frame).astype(np.float64)
        b = render(other, size, azimuth, elevation, frame).astype(np.float64)
        out.append(float(np.abs(a - b).mean()))
    return out


def contact_sheet(reference: np.ndarray, samples: list[tuple[np.ndarray, bool]], columns: int = 4) -> np.ndarray:
    """(H, W, 3) uint8 sheet: the ``reference`` thumbnail (blue frame) then ``samples`` in a grid
    (green frame: passed validation, red: rejected). All thumbnails share one (s, s, 3) size."""
    size = reference.shape[0]
    pad = max(2, size // 64)
    tiles = [(reference, (40, 90, 220))] + [(img, (40, 170, 60) if ok else (210, 40, 40)) for img, ok in samples]
    rows = -(-len(tiles) // columns)
    cell = size + 2 * pad
    sheet = np.full((rows * cell, columns * cell, 3), 255, dtype=np.uint8)
    for i, (img, colour) in enumerate(tiles):
        r, c = divmod(i, columns)
        y, x = r * cell, c * cell
        sheet[y:y + cell, x:x + cell] = colour
        sheet[y + pad:y + pad + size, x + pad:x + pad + size] = img
    return sheet


def write_png(image: np.ndarray, path: Path) -> Path:
    """Write an (H, W, 3) uint8 image as PNG."""
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image, "RGB").save(path)
    return path
