"""Checking an asset's MJCF (``model.xml``) against its URDF: both must compile to the same object.

MuJoCo compiles both files; the URDF with every link kept a body of its own (``fusestatic`` off), as
the MJCF writes them. The same bodies under the same parents, the same masses and inertias, the same
joints with the same types, axes, limits and damping, the same number of collision geoms on each body,
and every body and collision geom in the same place at each end of the joints' ranges. Numbers are
compared to the 6 significant digits MuJoCo writes MJCF with.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from artiaug.io.dataset import URDF_NAME
from artiaug.io.mjcf import MJCF_NAME
from artiaug.validate.report import Check

RTOL, ATOL = 1e-5, 1e-6
"""Relative tolerance of masses, inertias, limits and damping; absolute tolerance of limits and axes."""


def _compile_urdf(urdf: Path):
    import mujoco

    spec = mujoco.MjSpec.from_file(str(urdf))
    spec.compiler.fusestatic = False
    return spec.compile()


def mjcf_differences(urdf_model, mjcf_model) -> list[str]:
    """How the compiled ``mjcf_model`` differs from the compiled ``urdf_model`` (empty: none)."""
    import mujoco

    u, m = urdf_model, mjcf_model

    def bodies(model) -> list[tuple[str, str]]:
        return [(model.body(b).name, model.body(int(model.body_parentid[b])).name) for b in range(model.nbody)]

    if bodies(m) != bodies(u):
        return [f"bodies {bodies(m)} against the URDF's {bodies(u)}"]
    joints = [u.joint(j).name for j in range(u.njnt)]
    if [m.joint(j).name for j in range(m.njnt)] != joints:
        return [f"joints {[m.joint(j).name for j in range(m.njnt)]} against the URDF's {joints}"]
    problems = []
    # the world body (0) never moves: what a URDF link named "world" gives it is of no account
    for what, a, b in (("masses", m.body_mass[1:], u.body_mass[1:]),
                       ("inertias", m.body_inertia[1:], u.body_inertia[1:]),
                       ("joint limits", m.jnt_range, u.jnt_range), ("joint axes", m.jnt_axis, u.jnt_axis),
                       ("damping", m.dof_damping, u.dof_damping)):
        if not np.allclose(a, b, rtol=RTOL, atol=ATOL if what != "inertias" else 1e-12):
            worst = int(np.argmax(np.abs(a - b).reshape(len(a), -1).max(axis=1)))
            problems.append(f"{what} differ (at {worst}: {a[worst]} against the URDF's {b[worst]})")
    if not (np.array_equal(m.jnt_type, u.jnt_type) and np.array_equal(m.jnt_limited, u.jnt_limited)):
        problems.append("joint types or limitedness differ")

    def colliding(model) -> np.ndarray:
        return (model.geom_contype != 0) | (model.geom_conaffinity != 0)

    per_body = [np.bincount(model.geom_bodyid[colliding(model)], minlength=model.nbody) for model in (m, u)]
    if not np.array_equal(*per_body):
        problems.append(f"collision geoms per body {per_body[0].tolist()} against the URDF's {per_body[1].tolist()}")
        return problems
    a, b = mujoco.MjData(m), mujoco.MjData(u)
    allowed = 1e-5 * max(float(u.stat.extent), 1e-3)  # metres: 6 digits of the object's size, with room
    for end in (0, 1):
        q = np.where(u.jnt_limited, u.jnt_range[:, end], 0.0)
        a.qpos[u.jnt_qposadr], b.qpos[u.jnt_qposadr] = q, q
        mujoco.mj_kinematics(m, a)
        mujoco.mj_kinematics(u, b)
        gap = max(np.abs(a.xpos - b.xpos).max(initial=0.0),
                  np.abs(a.geom_xpos[colliding(m)] - b.geom_xpos[colliding(u)]).max(initial=0.0))
        if gap > allowed:
            problems.append(f"with every joint at its {('lower', 'upper')[end]} limit a body or collision geom "
                            f"lies {gap:.3g} m from where the URDF puts it")
    return problems


def load_mjcf(folder: Path) -> Check:
    """The ``load_mjcf`` check of ``folder``'s ``model.xml``: MuJoCo compiles it, and to the object its
    URDF compiles to (:func:`mjcf_differences`)."""
    import mujoco

    try:
        model = mujoco.MjModel.from_xml_path(str(Path(folder) / MJCF_NAME))
    except (ValueError, mujoco.FatalError) as exc:
        return Check("load_mjcf", False, f"MuJoCo does not compile {MJCF_NAME}: {str(exc).strip().splitlines()[0]}")
    try:
        urdf = _compile_urdf(Path(folder) / URDF_NAME)
    except (ValueError, mujoco.FatalError) as exc:
        return Check("load_mjcf", False, f"the URDF it is checked against does not compile: {exc}")
    problems = mjcf_differences(urdf, model)
    return Check("load_mjcf", not problems, "; ".join(problems) or (
        f"{model.nbody} bodies, {model.njnt} joints, {int((model.geom_contype != 0).sum())} collision geoms, "
        "as the URDF"))
