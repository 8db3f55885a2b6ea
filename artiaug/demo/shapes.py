"""Procedural Scissors, StorageFurniture (drawer cabinets) and Eyeglasses.

Each builder draws its dimensions from a ``numpy.random.Generator`` and returns
an :class:`~artiaug.asset.Asset` in metres, laid out like PartNet-Mobility: an
empty ``base`` link, the body fixed to it, moving parts below. Parts that move
past each other sit in separate layers or with clearances, so every demo object
sweeps its full range without new penetration.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from artiaug.asset import Asset, Joint, Link, Material, SurfaceMesh, Visual
from artiaug.transforms import translation


def _planar_uvs(vertices: np.ndarray) -> np.ndarray:
    """(V, 2) UVs by projecting on the two widest axes of the mesh, scaled to [0, 1]."""
    span = vertices.max(0) - vertices.min(0)
    axes = np.argsort(span)[::-1][:2]
    uv = (vertices[:, axes] - vertices[:, axes].min(0)) / np.maximum(span[axes], 1e-12)
    return uv


def _mesh(tm, material: Material) -> SurfaceMesh:
    v = np.asarray(tm.vertices, dtype=np.float64)
    f = np.asarray(tm.faces, dtype=np.int64)
    n = np.asarray(tm.vertex_normals, dtype=np.float64)
    return SurfaceMesh(vertices=v, faces=f, normals=n, face_normals=f.copy(), uvs=_planar_uvs(v), face_uvs=f.copy(),
                       face_materials=np.zeros(len(f), dtype=np.int64), materials=(material,))


def _box(lo: np.ndarray | list[float], hi: np.ndarray | list[float], material: Material) -> SurfaceMesh:
    import trimesh

    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    tm = trimesh.creation.box(extents=hi - lo, transform=translation((lo + hi) / 2))
    return _mesh(tm, material)


def _slab(outline: np.ndarray, z0: float, z1: float, material: Material) -> SurfaceMesh:
    """A convex polygon (K, 2) in the xy-plane extruded from z0 to z1 metres."""
    import trimesh
    from shapely.geometry import Polygon

    tm = trimesh.creation.extrude_polygon(Polygon(outline), height=z1 - z0)
    tm.apply_translation([0, 0, z0])
    return _mesh(tm, material)


def _ring(centre: np.ndarray, r_in: float, r_out: float, z0: float, z1: float, material: Material,
          axis: str = "z") -> SurfaceMesh:
    import trimesh

    tm = trimesh.creation.annulus(r_min=r_in, r_max=r_out, height=z1 - z0, sections=24)
    tm.apply_translation([0, 0, (z0 + z1) / 2])
    if axis == "y":
        tm.apply_transform(np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=np.float64))
    tm.apply_translation(centre)
    return _mesh(tm, material)


def _material(texture: Path, rng: np.random.Generator) -> Material:
    kd = rng.uniform(0.4, 1.0, size=3)
    return Material("material_0", (("Kd", " ".join(f"{c:.3f}" for c in kd)), ("Ka", "0 0 0"), ("d", "1")),
                    (("map_Kd", texture),))


def _asset(name: str, category: str, body: list[Visual], parts: list[tuple[str, str, Joint, list[Visual]]],
           body_label: str) -> Asset:
    links = {"base": Link("base"), "link_body": Link("link_body", body, label=body_label, motion="static")}
    joints = [Joint("joint_body", "fixed", "base", "link_body", np.eye(4))]
    for link_name, label, joint, visuals in parts:
        links[link_name] = Link(link_name, visuals, label=label,
                                motion="slider" if joint.type == "prismatic" else "hinge")
        joints.append(joint)
    return Asset(name=name, links=links, joints=joints, category=category)


def scissors(rng: np.random.Generator, texture: Path) -> Asset:
    """Two blades with ring handles on a revolute pivot (z axis), each pair in its own layer."""
    mat = _material(texture, rng)
    blade, width = rng.uniform(0.07, 0.13), rng.uniform(0.012, 0.022)
    handle, ring_r = rng.uniform(0.04, 0.07), rng.uniform(0.012, 0.02)
    thick, gap = rng.uniform(0.0015, 0.003), 0.0008
    taper = rng.uniform(0.2, 0.5)

    def leg(z0: float, z1: float, sign: float) -> list[Visual]:
        outline = np.array([[0, -width / 2], [blade, -width * taper / 2], [blade, width * taper / 2], [0, width / 2]])
        outline[:, 1] += sign * width * 0.15
        shank = np.array([[-handle, -0.004], [0, -0.004], [0, 0.004], [-handle, 0.004]])
        centre = np.array([-handle - ring_r, sign * ring_r * 0.6, 0.0])
        return [Visual("blade", _slab(outline, z0, z1, mat)), Visual("handle", _slab(shank, z0, z1, mat)),
                Visual("handle", _ring(centre, ring_r * 0.7, ring_r, z0, z1, mat))]

    fixed = leg(-gap / 2 - thick, -gap / 2, -1.0)
    moving = leg(gap / 2, gap / 2 + thick, 1.0)
    opening = rng.uniform(0.7, 1.1)
    joint = Joint("joint_0", "revolute", "link_body", "link_0", np.eye(4), np.array([0.0, 0.0, 1.0]), 0.0, opening,
                  effort=1.0, velocity=1.0)
    return _asset("demo_scissors", "Scissors", fixed, [("link_0", "leg", joint, moving)], "leg")


def drawer_cabinet(rng: np.random.Generator, texture: Path) -> Asset:
    """A cabinet open at the front (+x) with 2 to 4 drawers on prismatic joints along +x."""
    mat = _material(texture, rng)
    depth, width, height = rng.uniform(0.35, 0.6), rng.uniform(0.4, 0.9), rng.uniform(0.4, 1.0)
    wall, clear = rng.uniform(0.012, 0.02), 0.004
    count = int(rng.integers(2, 5))
    x0, x1, y0, y1 = -depth / 2, depth / 2, -width / 2, width / 2
    body = [Visual("shelf", _box([x0, y0, 0], [x1, y1, wall], mat)),
            Visual("shelf", _box([x0, y0, height - wall], [x1, y1, height], mat)),
            Visual("frame", _box([x0, y0, wall], [x1, y0 + wall, height - wall], mat)),
            Visual("frame", _box([x0, y1 - wall, wall], [x1, y1, height - wall], mat)),
            Visual("frame", _box([x0, y0 + wall, wall], [x0 + wall, y1 - wall, height - wall], mat))]
    slot = (height - 2 * wall - (count - 1) * wall) / count
    parts = []
    for k in range(count):
        z_lo = wall + k * (slot + wall)
        if k:
            body.append(Visual("shelf", _box([x0 + wall, y0 + wall, z_lo - wall], [x1, y1 - wall, z_lo], mat)))
        lo_y, hi_y, lo_z, hi_z = y0 + wall + clear, y1 - wall - clear, z_lo + clear, z_lo + slot - clear
        back = x0 + wall + clear
        t = wall * 0.6
        drawer = [Visual("drawer_front", _box([x1 - t, lo_y, lo_z], [x1, hi_y, hi_z], mat)),
                  Visual("drawer_box", _box([back, lo_y, lo_z], [x1 - t, hi_y, lo_z + t], mat)),
                  Visual("drawer_box", _box([back, lo_y, lo_z + t], [x1 - t, lo_y + t, hi_z - slot * 0.3], mat)),
                  Visual("drawer_box", _box([back, hi_y - t, lo_z + t], [x1 - t, hi_y, hi_z - slot * 0.3], mat)),
                  Visual("drawer_box", _box([back, lo_y + t, lo_z + t], [back + t, hi_y - t, hi_z - slot * 0.3], mat)),
                  Visual("handle", _box([x1, -0.04, (lo_z + hi_z) / 2 - 0.006], [x1 + 0.015, 0.04,
                                                                                     (lo_z + hi_z) / 2 + 0.006], mat))]
        travel = (x1 - back) * rng.uniform(0.6, 0.85)
        joint = Joint(f"joint_{k}", "prismatic", "link_body", f"link_{k}", np.eye(4), np.array([1.0, 0.0, 0.0]),
                      0.0, travel, effort=10.0, velocity=0.5)
        parts.append((f"link_{k}", "drawer", joint, drawer))
    return _asset("demo_drawer_cabinet", "StorageFurniture", body, parts, "furniture_body")


def eyeglasses(rng: np.random.Generator, texture: Path) -> Asset:
    """A frame with two rims and two legs that fold inward on revolute hinges (z axis) in separate layers."""
    mat = _material(texture, rng)
    rim_r, rim_w = rng.uniform(0.02, 0.03), rng.uniform(0.002, 0.004)
    bridge = rng.uniform(0.012, 0.022)
    t, leg_t, leg_h = 0.004, 0.003, rng.uniform(0.003, 0.005)
    half = bridge / 2 + 2 * rim_r
    length = rng.uniform(0.6, 0.9) * 2 * half
    centres = [np.array([-(bridge / 2 + rim_r), 0, 0]), np.array([bridge / 2 + rim_r, 0, 0])]
    frame = [Visual("rim", _ring(c, rim_r - rim_w, rim_r, -t / 2, t / 2, mat, axis="y")) for c in centres]
    frame.append(Visual("bridge", _box([-bridge / 2 - rim_w, -t / 2, rim_r * 0.3], [bridge / 2 + rim_w, t / 2,
                                                                                   rim_r * 0.3 + 0.003], mat)))
    hinge_y = -t / 2 - leg_t
    parts = []
    for k, (sign, z0) in enumerate(((-1.0, 0.0005), (1.0, -0.0005 - leg_h))):
        x = sign * half
        frame.append(Visual("hinge", _box([x - 0.0025 if sign > 0 else x - 0.0005, -t / 2 - 0.0005, z0],
                                          [x + 0.0005 if sign > 0 else x + 0.0025, t / 2, z0 + leg_h], mat)))
        leg = [Visual("leg", _box([-leg_t / 2, -length, z0], [leg_t / 2, 0, z0 + leg_h], mat))]
        axis = np.array([0.0, 0.0, 1.0]) * -sign  # both legs fold towards the middle
        joint = Joint(f"joint_{k}", "revolute", "link_body", f"link_{k}", translation([x, hinge_y, 0.0]), axis, 0.0,
                      rng.uniform(1.35, 1.55), effort=1.0, velocity=1.0)
        leg_mesh = [Visual(v.name, v.mesh.transformed(translation([x, hinge_y, 0.0]))) for v in leg]
        parts.append((f"link_{k}", "leg", joint, leg_mesh))
    return _asset("demo_eyeglasses", "Eyeglasses", frame, parts, "frame")


DEMO_CATEGORIES: dict[str, Callable[[np.random.Generator, Path], Asset]] = {
    "Scissors": scissors,
    "StorageFurniture": drawer_cabinet,
    "Eyeglasses": eyeglasses,
}


def make_demo_asset(category: str, rng: np.random.Generator, texture: Path) -> Asset:
    """One procedural object of ``category`` (a key of :data:`DEMO_CATEGORIES`, case-insensitive)."""
    for name, builder in DEMO_CATEGORIES.items():
        if name.lower() == category.lower():
            return builder(rng, texture)
    raise KeyError(category)
