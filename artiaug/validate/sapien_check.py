"""Loading an asset in SAPIEN 3 on its CPU physics, without a renderer, and checking what survived.

SAPIEN's own ``URDFLoader.load`` builds render bodies and fails on a machine
without a rendering device, so the URDF is parsed, the visual records are
dropped and the articulation is built from its collision shapes alone.
SAPIEN is an optional dependency (``pip install 'artiaug[sapien]'``; see
:class:`~artiaug.validate.report.ValidateConfig`).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from artiaug.io.urdf import parse_xml, read_joints
from artiaug.validate.report import Check, limit_mismatch

# URDF joint type -> the SAPIEN joint types it may load as (a limited revolute is "revolute_unwrapped")
_TYPES = {"revolute": ("revolute_unwrapped", "revolute"), "continuous": ("revolute",), "prismatic": ("prismatic",)}


def load_sapien(urdf: Path, steps: int = 100) -> Check:
    """Load ``urdf`` with a fixed root; compare movable joints (names, types, limits) and the number of
    collision shapes to the file, then step the scene ``steps`` times (joint positions must stay finite)."""
    with warnings.catch_warnings():  # the fallback to its bundled Vulkan loader warns on every import
        warnings.simplefilter("ignore")
        import sapien

    sapien.set_log_level("off")  # what it would log (a missing mesh file) comes back in the check's detail
    robot = parse_xml(urdf)
    expected = {j.name: j for j in read_joints(robot, urdf) if j.type in _TYPES}
    collisions = len(robot.findall("link/collision"))
    scene = sapien.Scene([sapien.physx.PhysxCpuSystem()])
    loader = scene.create_urdf_loader()
    loader.fix_root_link = True
    try:
        builders = loader.parse(str(urdf))[0]
        if len(builders) != 1:
            return Check("load_sapien", False, f"{len(builders)} articulations parsed, expected 1")
        for link in builders[0].link_builders:
            link.visual_records = []
        articulation = builders[0].build()
    except Exception as error:  # SAPIEN raises plain RuntimeErrors from C++ for any malformed input
        return Check("load_sapien", False, f"SAPIEN could not build the articulation: {error}")
    problems = []
    shapes = sum(len(link.collision_shapes) for link in articulation.get_links())
    if shapes != collisions:
        problems.append(f"{shapes} collision shapes loaded, {collisions} in the file")
    joints = {j.name: j for j in articulation.get_active_joints()}
    if set(joints) != set(expected):
        problems.append(f"movable joints {sorted(joints)} loaded, {sorted(expected)} in the file")
    for name in sorted(set(joints) & set(expected)):
        joint, loaded = expected[name], joints[name]
        if loaded.type not in _TYPES[joint.type]:
            problems.append(f"joint '{name}' loaded as {loaded.type}, file says {joint.type}")
        if joint.limited and (mismatch := limit_mismatch(joint, *loaded.get_limits()[0], 1e-5)):
            problems.append(mismatch)
    for _ in range(steps):
        scene.step()
    if not np.isfinite(articulation.get_qpos()).all():
        problems.append(f"joint positions not finite after {steps} steps")
    detail = "; ".join(problems) if problems else (
        f"{len(joints)} movable joints, limits match, {shapes} collision shapes, {steps} steps")
    return Check("load_sapien", not problems, detail)
