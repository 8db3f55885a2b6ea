"""A MuJoCo model of an asset's collision pieces built in memory, without writing any file.

It has the bodies, joints and collision geoms that MuJoCo compiles from the
asset's exported ``mobility.urdf`` (links welded by fixed joints share one body,
named after the part's top link; the root part is the world body), so the sweeps
of :mod:`artiaug.validate.run` measure it exactly as they measure the exported
folder. Masses are placeholders: the model serves kinematics and collision only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artiaug.asset import Asset
from artiaug.ingest import parts
from artiaug.simready import Hull
from artiaug.transforms import apply, invert


@dataclass
class PieceModel:
    """A compiled collision model and which piece each geom is.

    Attributes:
        model: ``mujoco.MjModel`` (parent-child contacts enabled).
        geom_piece: (ngeom,) int64, the piece index of each geom.
        joint_names: qpos address -> joint name, for every hinge and slide joint.
    """

    model: object
    geom_piece: np.ndarray
    joint_names: dict[int, str]

    def joint_values(self, qpos: np.ndarray) -> dict[str, float]:
        """Joint name -> value (radians or metres) of a (nq,) state."""
        return {name: float(qpos[adr]) for adr, name in self.joint_names.items()}


def _quat(rotation: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (w, x, y, z) of a (3, 3) rotation."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return np.array([w, x, y, z])


def piece_model(asset: Asset, pieces: list[Hull], piece_link: list[str]) -> PieceModel:
    """The :class:`PieceModel` of ``asset`` with ``pieces`` (object frame at rest, metres), each on the
    link named in ``piece_link``; joint limits and axes as in ``asset``. A piece without faces is
    the convex hull of its vertices, which MuJoCo computes, as it does for every mesh it collides."""
    import mujoco

    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_FILTERPARENT
    frames = asset.link_transforms()
    tree = parts(asset)
    bodies = {}
    order: list[int] = []
    for index, part in enumerate(tree):
        if part.joint is None:
            body = spec.worldbody
        else:
            joint = asset.joint(part.joint)
            parent = next(i for i, p in enumerate(tree) if index in p.children)
            local = invert(frames[tree[parent].top]) @ frames[part.top]
            body = bodies[parent].add_body(name=part.top, pos=local[:3, 3], quat=_quat(local[:3, :3]))
            body.mass, body.inertia, body.explicitinertial = 1.0, [1e-4, 1e-4, 1e-4], True
            kind = mujoco.mjtJoint.mjJNT_SLIDE if joint.type == "prismatic" else mujoco.mjtJoint.mjJNT_HINGE
            added = body.add_joint(name=joint.name, type=kind, axis=joint.axis / np.linalg.norm(joint.axis))
            if joint.limited:
                added.limited = mujoco.mjtLimited.mjLIMITED_TRUE
                added.range = [joint.lower, joint.upper]
        bodies[index] = body
        to_top = invert(frames[part.top])
        for m, (hull, link) in enumerate(zip(pieces, piece_link, strict=True)):
            if link not in part.links:
                continue
            name = f"piece{m}"
            mesh = spec.add_mesh(name=name, uservert=apply(to_top, hull.vertices).reshape(-1).tolist())
            if len(hull.faces):
                mesh.userface = np.asarray(hull.faces).reshape(-1).tolist()
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name)
            order.append(m)
    model = spec.compile()
    # geoms are numbered body by body in the compiled model; map them back through their mesh names
    geom_piece = np.array([int(model.mesh(model.geom_dataid[g]).name.removeprefix("piece"))
                           for g in range(model.ngeom)], dtype=np.int64)
    names = {int(model.jnt_qposadr[j]): model.joint(j).name for j in range(model.njnt)
             if int(model.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))}
    return PieceModel(model, geom_piece, names)
