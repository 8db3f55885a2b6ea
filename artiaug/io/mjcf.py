"""Writing an asset as MJCF (``model.xml``) beside its URDF, through MuJoCo's model editing API.

The model holds the same links, joints, inertials and files as ``mobility.urdf``:

- each link a body, placed as its joint's origin places it; a movable joint a hinge or slide with
  its limits and damping, a fixed one none (the body is welded to its parent);
- the explicit inertial of each link (``inertiafromgeom`` off, so no geom adds mass);
- each collision piece a geom of its own in group 3, colliding with every other body's pieces
  (``contype``/``conaffinity`` 1) and invisible by default;
- the visuals in group 2, colliding with nothing, with their materials: MuJoCo gives a mesh one
  material, so a visual OBJ with several is written again as one OBJ per material
  (``<visual>-m<k>.obj``), and it reads only PNG textures, so other images are written again as PNG.
  Visual meshes take MuJoCo's shell inertia, which needs no volume.

Every file is referenced relative to the folder, so the folder can be moved whole.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from artiaug.asset import GREY, MIN_VISIBLE_AREA
from artiaug.errors import ExportError
from artiaug.io.obj import write_obj
from artiaug.simready import SimReadyAsset

MJCF_NAME = "model.xml"
VISUAL_GROUP, COLLISION_GROUP = 2, 3
"""MuJoCo geom groups of the visuals (shown by default) and of the collision pieces (hidden by default)."""



def png_textures(textures: dict[Path, str], folder: Path) -> dict[Path, str]:
    """{texture source: PNG file relative to ``folder``}: the exported file where it is a PNG, else a PNG
    written beside it (``images/<stem>.png``, or ``<stem>_<k>.png`` where that name is taken)."""
    from PIL import Image

    taken = set(textures.values())
    out = {}
    for source, relative in textures.items():
        path = Path(relative)
        if path.suffix.lower() == ".png":
            out[source] = relative
            continue
        name, k = path.with_suffix(".png"), 1
        while name.as_posix() in taken:
            name, k = path.with_name(f"{path.stem}_{k}.png"), k + 1
        taken.add(name.as_posix())
        try:
            with Image.open(folder / path) as image:
                image.convert("RGBA" if "A" in image.getbands() else "RGB").save(folder / name)
        except OSError as exc:
            raise ExportError(f"cannot write the texture as PNG ({exc})", path=folder / path,
                              fix="check that the texture is an image") from exc
        out[source] = name.as_posix()
    return out


def write_mjcf(sim: SimReadyAsset, folder: Path, visual_files: dict[str, list[str]],
               collision_files: dict[str, list[str]], textures: dict[Path, str]) -> Path:
    """Write ``folder/model.xml`` for ``sim``, whose visual and collision OBJs (``visual_files``,
    ``collision_files``: {link: paths relative to ``folder``}, in ``sim``'s order) and textures
    (``textures``: {source: path relative to ``folder``}) are already in ``folder``. MuJoCo compiles the
    model before it is written; what it refuses is an :class:`ExportError` naming the object (whose
    folder :func:`~artiaug.io.export.write_asset` then leaves unwritten)."""
    import mujoco  # deferred: the simulator loads only where MJCF is asked for

    asset = sim.asset
    spec = mujoco.MjSpec()
    spec.modelname = asset.name
    spec.modelfiledir = str(folder)
    spec.compiler.degree = False
    spec.compiler.autolimits = False
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    pngs = png_textures(textures, folder)
    texture_names: dict[Path, str] = {}
    material_names: dict[tuple[tuple[float, ...], Path | None], str] = {}

    def material(rgba: tuple[float, ...], texture: Path | None) -> str:
        texture = texture if texture in pngs else None  # a map the exporter dropped (not an image)
        key = (rgba, texture)
        if key not in material_names:
            name = f"material_{len(material_names)}"
            made = spec.add_material(name=name, rgba=list(rgba))
            if texture is not None:
                if texture not in texture_names:
                    texture_names[texture] = f"texture_{len(texture_names)}"
                    spec.add_texture(name=texture_names[texture], type=mujoco.mjtTexture.mjTEXTURE_2D,
                                     file=pngs[texture])
                made.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture_names[texture]
                made.rgba = [1.0, 1.0, 1.0, rgba[3]]
            material_names[key] = name
        return material_names[key]

    where = f"{MJCF_NAME} of {asset.object_id or asset.name}"
    try:
        _bodies(spec, sim, folder, visual_files, collision_files, material)
    except ValueError as exc:  # MuJoCo refuses a name twice (a link named as a mesh, or "world" below the root)
        raise ExportError(f"MuJoCo refuses the MJCF model ({str(exc).splitlines()[0]})", element=where,
                          fix="rename that link in the source URDF, or convert without --format mjcf; "
                              "nothing was written") from exc
    try:
        spec.compile()
    except ValueError as exc:
        raise ExportError(f"MuJoCo does not compile the MJCF model ({str(exc).splitlines()[0]})", element=where,
                          fix="convert without --format mjcf, and report the object; nothing was written") from exc
    path = folder / MJCF_NAME
    path.write_text(spec.to_xml(), encoding="utf-8")
    return path


def _bodies(spec, sim: SimReadyAsset, folder: Path, visual_files: dict[str, list[str]],
            collision_files: dict[str, list[str]], material: Callable[[tuple[float, ...], Path | None], str]) -> None:
    """Add every link of ``sim`` to ``spec`` as a body with its joint, inertial, visual and collision geoms;
    a root link named ``world`` is MuJoCo's world body, as MuJoCo reads such a URDF."""
    import mujoco

    asset = sim.asset
    root = spec.worldbody if asset.root == "world" else spec.worldbody.add_body(name=asset.root)
    bodies = {asset.root: root}
    frames = {j.child: j for j in asset.joints}
    for name in asset.walk():
        if name != asset.root:
            joint = frames[name]
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, joint.origin[:3, :3].ravel())
            body = bodies[joint.parent].add_body(name=name, pos=list(joint.origin[:3, 3]), quat=list(quat))
            bodies[name] = body
            if joint.movable:
                kind = mujoco.mjtJoint.mjJNT_SLIDE if joint.type == "prismatic" else mujoco.mjtJoint.mjJNT_HINGE
                made = body.add_joint(name=joint.name, type=kind, axis=list(joint.axis),
                                      damping=sim.damping.get(joint.name, 0.0))
                made.limited = mujoco.mjtLimited.mjLIMITED_TRUE if joint.limited else mujoco.mjtLimited.mjLIMITED_FALSE
                if joint.limited:
                    made.range = [joint.lower, joint.upper]
        body = bodies[name]
        if body is not spec.worldbody:
            props = sim.inertials[name]
            body.explicitinertial = True
            body.mass = props.mass
            body.ipos = list(props.com)
            body.fullinertia = [props.inertia[0, 0], props.inertia[1, 1], props.inertia[2, 2],
                                props.inertia[0, 1], props.inertia[0, 2], props.inertia[1, 2]]
        for i, (mesh, file) in enumerate(zip(sim.visuals[name], visual_files[name], strict=True)):
            groups = mesh.by_material()
            for g, (k, faces) in enumerate(groups):
                if mesh.area(faces) < MIN_VISIBLE_AREA:
                    continue
                part = mesh.select(faces)
                path = file
                if len(groups) > 1:
                    path = Path(file).with_name(f"{Path(file).stem}-m{g}.obj").as_posix()
                    if len(part.vertices) < 4:  # MuJoCo wants four vertices in a mesh: add an unused one
                        part = part.with_vertices(np.concatenate([part.vertices, part.vertices.mean(0, keepdims=True)]))
                    write_obj(part, folder / path)
                elif len(np.unique(mesh.faces)) < 4:
                    continue  # a lone triangle: MuJoCo refuses it, and no picture shows it
                mesh_name = Path(path).stem
                made = spec.add_mesh(name=mesh_name, file=path)
                made.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
                found = mesh.materials[k] if k >= 0 else None
                textured = found is not None and len(part.uvs) and (part.face_uvs >= 0).all()
                body.add_geom(name=f"{name}-visual-{i}-{g}", type=mujoco.mjtGeom.mjGEOM_MESH,
                              meshname=mesh_name, group=VISUAL_GROUP, contype=0, conaffinity=0,
                              material=material(found.rgba if found else GREY, found.texture if textured else None))
        for i, file in enumerate(collision_files[name]):
            mesh_name = Path(file).stem
            spec.add_mesh(name=mesh_name, file=file)
            body.add_geom(name=f"{name}-collision-{i}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh_name,
                          group=COLLISION_GROUP, contype=1, conaffinity=1, rgba=[0.5, 0.5, 0.5, 0.4])
