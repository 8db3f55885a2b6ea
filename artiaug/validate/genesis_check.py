"""Loading an asset in Genesis and checking what survived: ``validate --genesis``.

Genesis (``pip install 'artiaug[genesis]'``, the ``genesis-world`` package) runs on its CPU backend
here, and on a GPU where there is one. The URDF is loaded as one entity with a fixed base; its
movable joints must be the file's, of the same types, with the same limits (Genesis holds them as
float32, so to 1e-5); then each joint in turn is set to its lower limit, its middle and its upper
limit, the others at rest, and the scene is stepped, every link position staying finite.

Genesis fuses the links of fixed joints into their parents, as MuJoCo does. It precomputes a signed
distance field for every collision mesh; the pieces here are convex, and the fields are made coarse
(``sdf_max_res`` 32 instead of 128: 64 times fewer cells), so the build does not take seconds, and
megabytes of cache, per piece.
"""

from __future__ import annotations

import contextlib
import io
import math
from pathlib import Path

import numpy as np

from artiaug.io.urdf import parse_xml, read_joints
from artiaug.validate.report import Check, limit_mismatch

_TYPES = {"revolute": ("revolute",), "continuous": ("revolute",), "prismatic": ("prismatic",)}
SDF_MAX_RES = 32
"""Cells along the longest side of the signed distance field Genesis builds for each collision mesh."""

_started: list[bool] = []


def _genesis():
    """The ``genesis`` module, initialised once per process (a GPU backend where one is found)."""
    with contextlib.redirect_stdout(io.StringIO()):  # it prints a banner on import
        import genesis as gs

    if not _started:
        import torch

        gs.init(backend=gs.gpu if torch.cuda.is_available() else gs.cpu, logging_level="warning")
        _started.append(True)
    return gs


def load_genesis(urdf: Path, steps: int = 200) -> Check:
    """The ``load_genesis`` check of ``urdf``: load with a fixed base, compare the movable joints (names,
    types, limits) with the file, set each to its lower, middle and upper value and step ``steps``
    times at each; every link position must stay finite."""
    try:
        gs = _genesis()
    except ImportError:
        return Check("load_genesis", False, "Genesis is not installed (pip install 'artiaug[genesis]')")
    expected = {j.name: j for j in read_joints(parse_xml(urdf), urdf) if j.type in _TYPES}
    try:
        scene = gs.Scene(sim_options=gs.options.SimOptions(dt=0.01), show_viewer=False)
        entity = scene.add_entity(gs.morphs.URDF(file=str(Path(urdf).resolve()), fixed=True),
                                  material=gs.materials.Rigid(sdf_min_res=16, sdf_max_res=SDF_MAX_RES))
        scene.build()
    except Exception as error:  # Genesis raises its own GenesisException, and assorted errors from its parsers
        return Check("load_genesis", False, f"Genesis could not build the entity: {error}")
    try:
        problems = []
        lower, upper = (np.asarray(x.cpu() if hasattr(x, "cpu") else x, dtype=np.float64)
                        for x in entity.get_dofs_limit())
        loaded = {}
        for joint in entity.joints:
            kind = {int(gs.JOINT_TYPE.REVOLUTE): "revolute", int(gs.JOINT_TYPE.PRISMATIC): "prismatic"}.get(
                int(joint.type))
            if kind is not None:
                loaded[joint.name] = (kind, int(joint.dofs_idx_local[0]))
        if set(loaded) != set(expected):
            problems.append(f"movable joints {sorted(loaded)} loaded, {sorted(expected)} in the file")
        for name in sorted(set(loaded) & set(expected)):
            joint, (kind, dof) = expected[name], loaded[name]
            if kind not in _TYPES[joint.type]:
                problems.append(f"joint '{name}' loaded as {kind}, file says {joint.type}")
            if joint.limited and (mismatch := limit_mismatch(joint, lower[dof], upper[dof], 1e-5)):
                problems.append(mismatch)
        rest = np.array([min(max(0.0, lower[d]), upper[d]) if math.isfinite(lower[d]) else 0.0
                         for d in range(len(lower))])
        for name, (_, dof) in sorted(loaded.items()):
            span = (lower[dof], upper[dof]) if math.isfinite(lower[dof]) and math.isfinite(upper[dof]) else (
                -math.pi, math.pi)
            for value in (span[0], (span[0] + span[1]) / 2, span[1]):
                q = rest.copy()
                q[dof] = value
                entity.set_dofs_position(q, zero_velocity=True)
                for _ in range(steps):
                    scene.step()
                positions = np.asarray(entity.get_links_pos().cpu(), dtype=np.float64)
                if not np.isfinite(positions).all():
                    problems.append(f"link positions not finite after {steps} steps from joint '{name}' = {value:.4g}")
                    break
        detail = "; ".join(problems) if problems else (
            f"{len(loaded)} movable joints, limits match, {entity.n_geoms} collision geoms, "
            f"{3 * len(loaded) * steps} steps")
        return Check("load_genesis", not problems, detail)
    finally:
        scene.destroy()
