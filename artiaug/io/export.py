"""Writing a :class:`~artiaug.simready.SimReadyAsset` as a PartNet-Mobility-style folder.

Layout::

    OUT/mobility.urdf             written with lxml from urdf_templates/mobility.urdf
    OUT/textured_objs/*.obj|.mtl  visual meshes (one per <visual>, unique basenames)
                                  and convex collision meshes, all in link frames
    OUT/images/*                  every texture the materials reference
    OUT/meta.json                 source id, category, provenance
    OUT/semantics.txt             link motion and label, as in PartNet-Mobility
    OUT/model.xml                 with ``mjcf``: the same asset as MJCF (see :mod:`artiaug.io.mjcf`)

The folder is written under a temporary name beside OUT and renamed into place,
so a failure leaves no half-written output.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
from lxml import etree

from artiaug import __version__
from artiaug.asset import Asset
from artiaug.errors import ArtiaugError, ExportError
from artiaug.io.mjcf import write_mjcf
from artiaug.io.obj import write_obj
from artiaug.io.urdf import parse_xml
from artiaug.simready import Hull, Inertial, SimReadyAsset
from artiaug.transforms import to_xyz_rpy

MESH_DIR = "textured_objs"
IMAGE_DIR = "images"


def template_path(name: str = "mobility.urdf") -> Path:
    """Path of a URDF skeleton: inside the installed package, or the repository's urdf_templates/."""
    here = Path(__file__).resolve().parents[1]
    for candidate in (here / "urdf_templates" / name, here.parent / "urdf_templates" / name):
        if candidate.is_file():
            return candidate
    raise ExportError(f"URDF template '{name}' is missing", path=here.parent / "urdf_templates",
                      fix="reinstall artiaug")


def _num(value: float) -> str:
    """Shortest text that reads back as the same float64."""
    return repr(float(value))


def _fmt(values: np.ndarray) -> str:
    return " ".join(_num(v) for v in np.atleast_1d(values))


def _origin(parent: etree._Element, xyz: np.ndarray, rpy: np.ndarray) -> None:
    etree.SubElement(parent, "origin", xyz=_fmt(xyz), rpy=_fmt(rpy))


def _inertial_element(link: etree._Element, inertial: Inertial) -> None:
    node = etree.SubElement(link, "inertial")
    _origin(node, inertial.com, np.zeros(3))
    etree.SubElement(node, "mass", value=f"{inertial.mass:.12g}")
    i = inertial.inertia
    etree.SubElement(node, "inertia", ixx=f"{i[0, 0]:.12g}", ixy=f"{i[0, 1]:.12g}", ixz=f"{i[0, 2]:.12g}",
                     iyy=f"{i[1, 1]:.12g}", iyz=f"{i[1, 2]:.12g}", izz=f"{i[2, 2]:.12g}")


def _mesh_element(parent: etree._Element, tag: str, filename: str, name: str | None) -> None:
    node = etree.SubElement(parent, tag, **({"name": name} if name else {}))
    _origin(node, np.zeros(3), np.zeros(3))
    geometry = etree.SubElement(node, "geometry")
    etree.SubElement(geometry, "mesh", filename=filename)


def build_urdf(asset: Asset, inertials: dict[str, Inertial], visual_files: dict[str, list[str]],
               collision_files: dict[str, list[str]], damping: dict[str, float]) -> etree._ElementTree:
    """The URDF tree: template skeleton + links (inertial, visuals, collisions) + joints (with
    ``<dynamics damping>`` where ``damping`` gives a joint some)."""
    robot = parse_xml(template_path())
    robot.set("name", asset.name)
    used: set[str] = set()
    for name, link in asset.links.items():
        node = etree.SubElement(robot, "link", name=name)
        _inertial_element(node, inertials[name])
        for visual, filename in zip(link.visuals, visual_files[name], strict=True):
            _mesh_element(node, "visual", filename, _unique(visual.name, used))
        for filename in collision_files[name]:
            _mesh_element(node, "collision", filename, None)
    for joint in asset.joints:
        node = etree.SubElement(robot, "joint", name=joint.name, type=joint.type)
        xyz, rpy = to_xyz_rpy(joint.origin)
        _origin(node, xyz, rpy)
        if joint.type != "fixed":
            etree.SubElement(node, "axis", xyz=_fmt(joint.axis))
        etree.SubElement(node, "parent", link=joint.parent)
        etree.SubElement(node, "child", link=joint.child)
        if joint.type in ("revolute", "prismatic"):
            etree.SubElement(node, "limit", lower=_num(joint.lower), upper=_num(joint.upper),
                             effort=_num(joint.effort), velocity=_num(joint.velocity))
        if damping.get(joint.name, 0.0) > 0:
            etree.SubElement(node, "dynamics", damping=f"{damping[joint.name]:.12g}")
    etree.indent(robot, space="  ")
    return etree.ElementTree(robot)


def _unique(name: str | None, used: set[str]) -> str | None:
    """``name``, or ``name.k`` if taken: simulators need unique geom names (see :func:`part_name`)."""
    if name is None:
        return None
    candidate, k = name, 1
    while candidate in used:
        candidate, k = f"{name}.{k}", k + 1
    used.add(candidate)
    return candidate


def part_name(visual_name: str | None) -> str | None:
    """PartNet-Mobility part name of a ``<visual name>`` written by :func:`build_urdf`.

    ``handle-6.2`` -> ``handle-6``: the suffix only keeps geom names unique.
    """
    if visual_name is None:
        return None
    stem, dot, suffix = visual_name.rpartition(".")
    return stem if dot and suffix.isdigit() else visual_name


def _safe_stem(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in text)


def link_stems(names: list[str]) -> dict[str, str]:
    """A file-name stem for each link name, unique even ignoring case: names that sanitise alike
    (``a b`` and ``a_b``, ``a.b`` and ``a/b``, ``A`` and ``a``) get ``_1``, ``_2``... after the first."""
    stems: dict[str, str] = {}
    used: set[str] = set()
    for name in names:
        safe = _safe_stem(name) or "link"
        stem, k = safe, 1
        while stem.lower() in used:
            stem, k = f"{safe}_{k}", k + 1
        used.add(stem.lower())
        stems[name] = stem
    return stems


def _write_hull(hull: Hull, path: Path) -> None:
    lines = [f"v {x:.10g} {y:.10g} {z:.10g}" for x, y, z in hull.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in hull.faces]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _write_folder(sim: SimReadyAsset, folder: Path, provenance: dict, mjcf: bool) -> None:
    asset = sim.asset
    (folder / MESH_DIR).mkdir(parents=True)
    textures: dict[Path, str] = {}
    for link in asset.links.values():
        for visual in link.visuals:
            for material in visual.mesh.materials:
                for _, src in material.textures:
                    if src not in textures:
                        stem, suffix = _safe_stem(src.stem), src.suffix  # no spaces: simulators split on them
                        name, k = f"{stem}{suffix}", 1
                        while name in textures.values():
                            name, k = f"{stem}_{k}{suffix}", k + 1
                        textures[src] = name
    if textures:
        (folder / IMAGE_DIR).mkdir()
        for src, name in textures.items():
            shutil.copyfile(src, folder / IMAGE_DIR / name)
    references = {src: f"../{IMAGE_DIR}/{name}" for src, name in textures.items()}
    visual_files: dict[str, list[str]] = {}
    collision_files: dict[str, list[str]] = {}
    stems = link_stems(list(asset.links))
    for name in asset.links:
        stem = stems[name]
        visual_files[name] = []
        for i, mesh in enumerate(sim.visuals[name]):
            base = f"{stem}-visual-{i}"
            write_obj(mesh, folder / MESH_DIR / f"{base}.obj", mtl_name=f"{base}.mtl", texture_names=references)
            visual_files[name].append(f"{MESH_DIR}/{base}.obj")
        collision_files[name] = []
        for i, hull in enumerate(sim.collisions.get(name, [])):
            base = f"{stem}-collision-{i}"
            _write_hull(hull, folder / MESH_DIR / f"{base}.obj")
            collision_files[name].append(f"{MESH_DIR}/{base}.obj")
    tree = build_urdf(asset, sim.inertials, visual_files, collision_files, sim.damping)
    tree.write(str(folder / "mobility.urdf"), xml_declaration=True, encoding="utf-8", pretty_print=True)
    meta = {k: v for k, v in asset.meta.items() if k not in ("artiaug",)}
    meta.update({"model_cat": asset.category, "source_id": asset.object_id,
                 "artiaug": {"version": __version__, **provenance}})
    (folder / "meta.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    lines = [f"{name} {link.motion or _motion(asset, name)} {link.label}"
             for name, link in asset.links.items() if link.label]
    (folder / "semantics.txt").write_text("\n".join(lines) + ("\n" if lines else ""), encoding="utf-8")
    if mjcf:
        write_mjcf(sim, folder, visual_files, collision_files, {s: f"{IMAGE_DIR}/{n}" for s, n in textures.items()})


def _motion(asset: Asset, link: str) -> str:
    joint = asset.parent_joint(link)
    if joint is None or joint.type == "fixed":
        return "static"
    return "slider" if joint.type == "prismatic" else "hinge"


def _clear_stale_staging(out: Path) -> None:
    """Remove the staging folders of ``out`` left by runs that were killed (their process is gone)."""
    for folder in out.parent.glob(f".{out.name}.*.tmp"):
        pid = folder.name[len(out.name) + 2:].split(".", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(folder, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def write_asset(sim: SimReadyAsset, out: Path, *, force: bool = False, provenance: dict | None = None,
                check: Callable[[Path], None] | None = None, mjcf: bool = False) -> Path:
    """Write ``sim`` as the folder ``out`` (with ``mjcf``, its ``model.xml`` too); refuses to replace an
    existing one unless ``force``.

    ``check(folder)``, given, runs on the written folder before it takes ``out``'s place; what it raises
    (an :class:`ArtiaugError`) leaves ``out`` as it was.

    The folder is staged beside ``out`` (``.OUT.<pid>.<random>.tmp``, removed however the write
    ends, and by the next write where a killed run left one) and renamed into place. Without
    ``force`` the rename itself refuses a folder that appeared meanwhile (another run's), so of two
    runs to one output one reports it exists and none is lost.
    """
    out = Path(out).resolve()
    if out.exists() and not out.is_dir():  # --force replaces an asset folder, never a file
        raise ExportError("is a file, not an asset folder", path=out, fix="choose an output folder, not a file")
    if out.exists() and not force:
        raise ExportError("output folder already exists", path=out, fix="pass --force to replace it")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        _clear_stale_staging(out)
        staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.{os.getpid()}.", suffix=".tmp", dir=out.parent))
    except OSError as exc:
        raise ExportError(f"cannot create the folder above it or write in it: {exc.strerror or exc}", path=out,
                          fix="choose an output whose parent is a writable folder") from exc
    try:
        _write_folder(sim, staging / "asset", provenance or {}, mjcf)
        if check is not None:
            check(staging / "asset")
        if force and out.exists():
            os.replace(out, staging / "old")
        try:
            os.rename(staging / "asset", out)  # fails where a non-empty folder (or a file) is there
        except OSError as exc:
            if out.exists():
                raise ExportError("output folder already exists (written meanwhile by another run)",
                                  path=out, fix="pass --force to replace it") from exc
            raise
    except ArtiaugError:
        raise
    except OSError as exc:
        raise ExportError(f"cannot write: {exc.strerror or exc}", path=out,
                          fix="check free space and permissions") from exc
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return out
