"""Headless pictures of assets: textured thumbnails with MuJoCo's renderer, and contact sheets.

Rendering needs an OpenGL context without a screen: EGL (Mesa's software
driver works on a CPU-only machine) or OSMesa, chosen through ``MUJOCO_GL``
(``egl`` unless already set when :mod:`artiaug` is imported). The visual meshes are drawn at rest with their
materials: a textured material shows its texture, any other its diffuse colour.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import trimesh

from artiaug.asset import GREY, MIN_VISIBLE_AREA, Asset
from artiaug.errors import ArtiaugError
from artiaug.transforms import apply, invert


class RenderError(ArtiaugError):
    """No offscreen OpenGL context, or a scene MuJoCo will not compile."""


FOVY = 45.0
"""Vertical field of view of the camera, degrees."""
SHEET_VIEW = (135.0, -25.0)
"""(azimuth, elevation) in degrees of a picture by default, and of contact sheets."""
VIEWS = ((45.0, -25.0), SHEET_VIEW, (250.0, -25.0))
"""(azimuth, elevation) in degrees of the views :func:`appearance_difference` and :func:`part_colours` compare."""


LINK_MARK = "@"
"""Separates a scene geom's own name from the link it shows (``m3@link_0``)."""


def stage(spec) -> None:
    """Give the MjSpec ``spec`` the pictures' lights, sky and field of view (every picture here is
    taken on this stage, so pictures of one asset from two files compare pixel for pixel)."""
    import mujoco

    spec.visual.global_.offwidth, spec.visual.global_.offheight = 1024, 1024
    spec.visual.global_.fovy = FOVY
    spec.visual.headlight.ambient = [0.45, 0.45, 0.45]
    spec.visual.headlight.diffuse = [0.6, 0.6, 0.6]
    sky = spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                           builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, width=64, height=64)
    sky.rgb1, sky.rgb2 = [1.0, 1.0, 1.0], [0.82, 0.86, 0.92]
    spec.worldbody.add_light(pos=[0.0, 0.0, 10.0], dir=[0.0, 0.0, -1.0], diffuse=[0.4, 0.4, 0.4])


def scene(asset: Asset):
    """An MjSpec holding every visual mesh of ``asset``, with its materials and textures, on
    :func:`stage`. Each link is a mocap body, at rest where its pose is the identity (the meshes
    are in the object frame at rest), so a pose is shown by moving the bodies; each geom is named
    after the link it shows (see :data:`LINK_MARK`)."""
    import mujoco
    from PIL import Image

    spec = mujoco.MjSpec()
    spec.modelname = asset.name
    stage(spec)
    textures: dict[Path, str] = {}
    count = 0
    for link in asset.links.values():
        body = spec.worldbody.add_body(mocap=True)  # body i + 1 shows link i of asset.links
        for visual in link.visuals:
            mesh = visual.mesh
            for material_index, faces in mesh.by_material():
                if mesh.area(faces) < MIN_VISIBLE_AREA:
                    continue  # nothing to see, and MuJoCo refuses it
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
                geom = body.add_geom(name=f"{name}{LINK_MARK}{link.name}", type=mujoco.mjtGeom.mjGEOM_MESH,
                                     meshname=name, contype=0, conaffinity=0,
                                     rgba=list(material.rgba if material else GREY))
                source = material.texture if material else None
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
    from ``azimuth`` and ``elevation`` (degrees, MuJoCo's free-camera convention): see :func:`framing_points`."""
    return framing_points(np.concatenate([a.all_vertices() for a in assets]), azimuth, elevation)


def framing_points(points: np.ndarray, azimuth: float, elevation: float) -> tuple[np.ndarray, float]:
    """Camera target (3,) and distance (metres) that fit (N, 3) ``points`` (metres) in a picture.

    The camera looks at the centre of their bounding box from the least distance at which
    every corner of the box falls inside the field of view (:data:`FOVY`; the pictures are
    square), with a border of 8% of the half-width.
    """
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = (lo + hi) / 2
    az, el = np.radians(azimuth), np.radians(elevation)
    forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    up = np.array([-np.sin(el) * np.cos(az), -np.sin(el) * np.sin(az), np.cos(el)])
    right = np.cross(forward, up)
    corners = trimesh.bounds.corners(np.array([lo, hi])) - centre
    reach = np.tan(np.radians(FOVY) / 2) / 1.08
    # a corner c is seen at depth d + c.forward; it fits while |c.right|, |c.up| <= reach x depth
    lateral = np.maximum(np.abs(corners @ right), np.abs(corners @ up))
    distance = float(np.max(lateral / reach - corners @ forward))
    return centre, max(distance, 1e-6)


def render(asset: Asset, size: int = 256, azimuth: float = SHEET_VIEW[0], elevation: float = SHEET_VIEW[1],
           frame: tuple[np.ndarray, float] | None = None) -> np.ndarray:
    """(size, size, 3) uint8 picture of ``asset`` at rest, framed on ``frame`` (default: its own
    :func:`framing`; pass another object's to compare sizes)."""
    frame = frame or framing(asset, azimuth=azimuth, elevation=elevation)
    with camera(scene(asset), size) as shoot:
        return shoot(azimuth, elevation, frame)[0]


def part_colours(asset: Asset, size: int = 128, views: tuple[tuple[float, float], ...] = VIEWS
                 ) -> dict[str, np.ndarray]:
    """Link -> (3,) mean colour (0-255) of the pixels that show it, over the pictures of ``views``
    (the links no view shows are left out)."""
    sums: dict[str, np.ndarray] = {}
    counts: dict[str, int] = {}
    with camera(scene(asset), size) as shoot:
        for azimuth, elevation in views:
            image, links = shoot(azimuth, elevation, framing(asset, azimuth=azimuth, elevation=elevation),
                                 segment=True)
            assert links is not None
            for link in np.unique(links):
                if link:
                    seen = links == link
                    sums[link] = sums.get(link, np.zeros(3)) + image[seen].astype(np.float64).sum(axis=0)
                    counts[link] = counts.get(link, 0) + int(seen.sum())
    return {link: sums[link] / counts[link] for link in sums}


def textured_materials(asset: Asset) -> set[str]:
    """Names of the materials of ``asset`` whose diffuse texture file (``map_Kd``) exists."""
    return {m.name for link in asset.links.values() for v in link.visuals for m in v.mesh.materials
            if any(key == "map_Kd" and Path(path).is_file() for key, path in m.textures)}


def colour_change(reference: dict[str, np.ndarray], sample: Asset) -> float:
    """The largest change (of 255, any channel) of any link's mean colour (:func:`part_colours`) from
    ``reference``'s (that function's result for the sample's reference) to ``sample``'s; links either
    picture misses are left out."""
    mine = part_colours(sample)
    return max((float(np.abs(mine[k] - reference[k]).max()) for k in reference if k in mine), default=0.0)


def sweep_poses(asset: Asset, steps: int) -> list[dict[str, float]]:
    """The poses of a sweep animation, {joint name: value} (radians or metres) each: every movable joint
    in turn, the others at rest (0 clipped into their limits), from rest to its lower limit, to its
    upper and back to rest in about ``steps`` frames (a continuous joint turns once round)."""
    rest = {j.name: float(np.clip(0.0, j.lower, j.upper)) if j.limited else 0.0 for j in asset.movable_joints()}
    poses: list[dict[str, float]] = []
    for joint in asset.movable_joints():
        start = rest[joint.name]
        stops = [start, joint.lower, joint.upper, start] if joint.limited else [start, start + 2 * np.pi]
        legs = np.abs(np.diff(stops))
        if legs.sum() <= 0:
            continue
        for k in range(len(legs)):
            count = max(1, round(steps * legs[k] / legs.sum()))
            for t in np.linspace(0.0, 1.0, count, endpoint=False):
                poses.append({**rest, joint.name: float(stops[k] + t * (stops[k + 1] - stops[k]))})
    return poses or [rest]


def animation(asset: Asset, size: int = 192, steps: int = 24, azimuth: float = SHEET_VIEW[0],
              elevation: float = SHEET_VIEW[1]) -> list[np.ndarray]:
    """(size, size, 3) uint8 frames of ``asset`` moving each movable joint through its range
    (:func:`sweep_poses`), all framed on every pose's bounding box, so the camera stands still."""
    poses = sweep_poses(asset, steps)
    boxes = {}
    for name, link in asset.links.items():
        if link.visuals:
            points = np.concatenate([v.mesh.vertices for v in link.visuals])
            boxes[name] = trimesh.bounds.corners(np.array([points.min(axis=0), points.max(axis=0)]))
    # each link's motion from rest (all joints at 0, as the meshes are stored) to each pose, object frame
    from_rest = {name: invert(frame) for name, frame in asset.link_transforms().items()}
    motions = [{name: frame @ from_rest[name] for name, frame in asset.link_transforms(pose).items()}
               for pose in poses]
    corners = np.concatenate([apply(m[name], box) for m in motions for name, box in boxes.items()])
    frame = framing_points(corners, azimuth, elevation)
    order = list(asset.links)
    with camera(scene(asset), size) as shoot:
        return [shoot(azimuth, elevation, frame, [m[name] for name in order])[0] for m in motions]


def write_animation(frames: list[np.ndarray], path: Path, seconds: float = 3.0) -> Path:
    """Write (H, W, 3) uint8 ``frames`` as an animated GIF that loops, the whole lasting about ``seconds``."""
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(f, "RGB") for f in frames]
    duration = max(20, round(1000 * seconds / len(images)))
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0,
                   optimize=True)
    return path


Shoot = Callable[..., tuple[np.ndarray, np.ndarray | None]]
"""``shoot(azimuth, elevation, frame, motions=None, segment=False)`` -> (picture, links or None)."""


@contextmanager
def camera(spec, size: int) -> Iterator[Shoot]:
    """Compile the scene ``spec`` once and yield ``shoot``: the (size, size, 3) picture from ``azimuth``,
    ``elevation`` (degrees) and ``frame`` (target, distance), with the link bodies moved by ``motions``
    ((4, 4) motion from rest of each link, in the order of the asset's links) and, with ``segment``,
    (size, size) the link each pixel shows ("" for none)."""
    import mujoco

    try:
        model = spec.compile()
    except ValueError as exc:
        raise RenderError(f"cannot build the scene ({exc})", element=spec.modelname,
                          fix="validate the asset first") from exc
    data = mujoco.MjData(model)
    try:
        renderer = mujoco.Renderer(model, size, size)
    except Exception as exc:  # the GL backends raise assorted types
        raise RenderError(f"no offscreen OpenGL context ({exc})", element=f"MUJOCO_GL={os.environ['MUJOCO_GL']}",
                          fix="install Mesa's EGL (Debian: libegl1 libgl1-mesa-dri) or set MUJOCO_GL=osmesa") from exc
    owner = np.array(["", *(model.geom(g).name.rpartition(LINK_MARK)[2] for g in range(model.ngeom))], dtype=object)

    def shoot(azimuth: float, elevation: float, frame: tuple[np.ndarray, float],
              motions: list[np.ndarray] | None = None, segment: bool = False
              ) -> tuple[np.ndarray, np.ndarray | None]:
        for i, motion in enumerate(motions or []):
            mocap = model.body_mocapid[i + 1]
            data.mocap_pos[mocap] = motion[:3, 3]
            mujoco.mju_mat2Quat(data.mocap_quat[mocap], motion[:3, :3].ravel())
        mujoco.mj_forward(model, data)
        view = mujoco.MjvCamera()
        view.lookat[:], view.distance = frame
        view.azimuth, view.elevation = azimuth, elevation
        renderer.update_scene(data, camera=view)
        image = renderer.render().copy()
        if not segment:
            return image, None
        renderer.enable_segmentation_rendering()
        renderer.update_scene(data, camera=view)
        ids = renderer.render()
        renderer.disable_segmentation_rendering()
        geom = np.where(ids[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), ids[..., 0], -1)
        return image, owner[geom + 1]

    try:
        yield shoot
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


def model_difference(asset: Asset, model_file: Path, size: int = 256,
                     views: tuple[tuple[float, float], ...] = VIEWS) -> list[float]:
    """Per view, the mean absolute difference (of 255) between the picture of ``asset`` at rest and that
    of the model MuJoCo loads from ``model_file`` (an asset's ``model.xml``), set on the same
    :func:`stage` and framed on ``asset``."""
    import mujoco

    out = []
    for azimuth, elevation in views:
        frame = framing(asset, azimuth=azimuth, elevation=elevation)
        spec = mujoco.MjSpec.from_file(str(model_file))
        stage(spec)
        with camera(spec, size) as shoot:
            seen = shoot(azimuth, elevation, frame)[0].astype(np.float64)
        out.append(float(np.abs(seen - render(asset, size, azimuth, elevation, frame)).mean()))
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
