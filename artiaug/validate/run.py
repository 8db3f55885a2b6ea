"""Running the checks: MuJoCo load, joint sweeps with penetration measured against rest, driven
dynamics, PyBullet load, optionally SAPIEN load. Only this module, :mod:`artiaug.validate.pybullet_check`
and :mod:`artiaug.validate.sapien_check` import simulators."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from artiaug.errors import ValidationError
from artiaug.io.dataset import URDF_NAME
from artiaug.validate.report import AssetReport, Check, Penetration, ValidateConfig


@dataclass(frozen=True)
class _Joint:
    """A movable MuJoCo joint: name, qpos address, dof address, range (lo, hi), continuous flag."""

    name: str
    qpos: int
    dof: int
    lower: float
    upper: float
    continuous: bool

    @property
    def rest(self) -> float:
        return float(np.clip(0.0, self.lower, self.upper))

    def values(self, steps: int) -> np.ndarray:
        """(steps,) joint values over the range (one full turn for a continuous joint)."""
        if self.continuous:
            return np.linspace(0.0, 2 * np.pi, steps)
        return np.linspace(self.lower, self.upper, steps)


def load_mujoco(urdf: Path):
    """Compile ``urdf`` with parent-child contacts enabled -> ``mujoco.MjModel``. Raises on failure."""
    import mujoco

    spec = mujoco.MjSpec.from_file(str(urdf))
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_FILTERPARENT
    return spec.compile()


def _joints(model) -> list[_Joint]:
    import mujoco

    hinge, slide = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
    out = []
    for j in range(model.njnt):
        jtype = int(model.jnt_type[j])
        if jtype not in (hinge, slide):
            continue
        limited = bool(model.jnt_limited[j])
        lo, hi = (float(v) for v in model.jnt_range[j]) if limited else (0.0, 0.0)
        out.append(_Joint(model.joint(j).name, int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j]), lo, hi,
                          continuous=not limited and jtype == hinge))
    return out


def _diagonal(model, data) -> float:
    """Bounding-box diagonal of every mesh geom at the current pose, metres."""
    import mujoco

    points = []
    for g in range(model.ngeom):
        if int(model.geom_type[g]) != int(mujoco.mjtGeom.mjGEOM_MESH):
            continue
        mesh = model.geom_dataid[g]
        start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        verts = model.mesh_vert[start:start + count].astype(np.float64)
        points.append(verts @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g])
    if not points:
        return 0.0
    allp = np.concatenate(points)
    return float(np.linalg.norm(allp.max(0) - allp.min(0)))


def _pair_depths(model, data, qpos: np.ndarray) -> dict[tuple[int, int], float]:
    """Set ``qpos``, run kinematics and collision -> {(geom a, geom b): deepest penetration, metres}.

    Pairs are geoms, not bodies, so that a part made of convex pieces is
    measured piece by piece (see :class:`_Baseline`). Pairs within one body are
    left out.
    """
    import mujoco

    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    mujoco.mj_collision(model, data)
    depths: dict[tuple[int, int], float] = {}
    for c in data.contact[: data.ncon]:
        depth = -float(c.dist)
        if depth <= 0 or model.geom_bodyid[c.geom1] == model.geom_bodyid[c.geom2]:
            continue
        pair = (min(int(c.geom1), int(c.geom2)), max(int(c.geom1), int(c.geom2)))
        if depth > depths.get(pair, 0.0):
            depths[pair] = depth
    return depths


def _body_depths(model, data, qpos: np.ndarray) -> dict[tuple[int, int], float]:
    """Like :func:`_pair_depths`, but only the deepest contact of each body pair (keyed by the
    pair of the two bodies' first geoms)."""
    out: dict[tuple[int, int], float] = {}
    for pair, depth in _pair_depths(model, data, qpos).items():
        a, b = _body_pair(model, pair)
        key = (int(model.body_geomadr[a]), int(model.body_geomadr[b]))
        out[key] = max(out.get(key, 0.0), depth)
    return out


def _body_pair(model, pair: tuple[int, int]) -> tuple[int, int]:
    a, b = sorted((int(model.geom_bodyid[pair[0]]), int(model.geom_bodyid[pair[1]])))
    return a, b


@dataclass
class _Baseline:
    """What a sweep state is measured against: the contacts of its rest state.

    A geom pair keeps its own rest depth. A pair that was not in contact at rest,
    but whose two geoms were both part of the rest contact between their two
    bodies (a hinge barrel turning in its knuckle, one blade sliding on the
    other), may reach the deepest rest depth of those bodies. Any other pair
    counts from zero.
    """

    pairs: dict[tuple[int, int], float]
    bodies: dict[tuple[int, int], float]
    members: dict[tuple[int, int], set[int]]

    @classmethod
    def of(cls, model, depths: dict[tuple[int, int], float]) -> _Baseline:
        bodies: dict[tuple[int, int], float] = {}
        members: dict[tuple[int, int], set[int]] = {}
        for pair, depth in depths.items():
            key = _body_pair(model, pair)
            bodies[key] = max(bodies.get(key, 0.0), depth)
            members.setdefault(key, set()).update(pair)
        return cls(depths, bodies, members)

    def allowance(self, model, pair: tuple[int, int]) -> float:
        if pair in self.pairs:
            return self.pairs[pair]
        key = _body_pair(model, pair)
        touching = self.members.get(key, set())
        return self.bodies[key] if pair[0] in touching and pair[1] in touching else 0.0


def _contexts(joints: list[_Joint], swept: _Joint,
              states: tuple[float, ...] = ()) -> list[tuple[str, dict[int, float]]]:
    """States of the other joints for one sweep: at rest, each one alone at each limit (and at each of
    ``states``, fractions of its range), all at each limit (and state)."""
    others = [j for j in joints if j is not swept and not j.continuous]
    levels = [("lower", 0.0), ("upper", 1.0), *((f"{s:g}", s) for s in states if s not in (0.0, 1.0))]

    def value(j: _Joint, s: float) -> float:
        return j.lower + s * (j.upper - j.lower)

    contexts: list[tuple[str, dict[int, float]]] = [("rest", {})]
    for j in others:
        contexts.extend((f"{j.name}={label}", {j.qpos: value(j, s)}) for label, s in levels)
    if len(others) > 1:
        contexts.extend((f"others={label}", {j.qpos: value(j, s) for j in others}) for label, s in levels)
    return contexts


def sweep(model, config: ValidateConfig, report: AssetReport) -> None:
    """Sweep every movable joint in every context; record rest contacts, the worst and failing pairs."""
    import mujoco

    data = mujoco.MjData(model)
    joints = _joints(model)
    rest = model.qpos0.copy()
    for j in joints:
        rest[j.qpos] = j.rest
    measure = _pair_depths if config.contacts == "geoms" else _body_depths
    diagonal = report.diagonal
    tol = config.tolerance * diagonal

    def body(b: int) -> str:
        return model.body(b).name or "world"

    report.rest_contacts = {}
    for pair, d in measure(model, data, rest).items():
        a, b = _body_pair(model, pair)
        key = f"{body(a)}|{body(b)}"
        report.rest_contacts[key] = max(report.rest_contacts.get(key, 0.0), d / diagonal)
    worst: dict[tuple[int, int], Penetration] = {}
    overall: Penetration | None = None
    for j in joints:
        for label, fixed in _contexts(joints, j, config.states):
            base = rest.copy()
            for adr, value in fixed.items():
                base[adr] = value
            base[j.qpos] = j.rest
            baseline = _Baseline.of(model, measure(model, data, base))
            for value in j.values(config.steps):
                q = base.copy()
                q[j.qpos] = value
                for pair, depth in measure(model, data, q).items():
                    new = depth - baseline.allowance(model, pair)
                    if new <= 0:
                        continue
                    bodies = _body_pair(model, pair)
                    p = Penetration(body(bodies[0]), body(bodies[1]), new, new / diagonal, j.name, float(value),
                                    label)
                    if overall is None or new > overall.depth:
                        overall = p
                    if new > tol and (bodies not in worst or new > worst[bodies].depth):
                        worst[bodies] = p
    report.worst = overall
    report.failures = sorted(worst.values(), key=lambda p: -p.depth)
    if report.failures:
        f = report.failures[0]
        detail = (f"{len(report.failures)} body pair(s) penetrate; worst {f.body_a}|{f.body_b} "
                  f"{f.fraction:.2%} of diagonal at {f.joint}={f.value:.4g} ({f.context})")
    else:
        worst_text = f"{overall.fraction:.2%}" if overall else "0%"
        detail = f"{len(joints)} joint(s), worst new penetration {worst_text} of diagonal"
    report.checks.append(Check("sweep", not report.failures, detail))


def dynamics(model, config: ValidateConfig, report: AssetReport) -> None:
    """Drive every joint through its range with a PD force for ``config.dynamics_steps`` steps."""
    import mujoco

    data = mujoco.MjData(model)
    joints = _joints(model)
    for j in joints:
        data.qpos[j.qpos] = j.rest
    period = config.dynamics_steps * model.opt.timestep
    omega = 2 * np.pi * 8 / period  # servo bandwidth well above the sweep frequency
    problems: list[str] = []
    span = max([1.0] + [j.upper - j.lower for j in joints])
    # effective inertia of each dof at qpos0, so one servo bandwidth suits light and heavy parts
    inertia = {j.dof: 1.0 / max(float(model.dof_invweight0[j.dof]), 1e-12) for j in joints}
    reached = {j.name: (j.rest, j.rest) for j in joints}
    for step in range(config.dynamics_steps):
        t = step * model.opt.timestep
        phase = 0.5 - 0.5 * np.cos(2 * np.pi * t / period)  # 0 -> 1 -> 0
        data.qfrc_applied[:] = 0.0
        for j in joints:
            target = phase * 2 * np.pi if j.continuous else j.lower + phase * (j.upper - j.lower)
            err = target - data.qpos[j.qpos]
            data.qfrc_applied[j.dof] = inertia[j.dof] * (omega**2 * err - 2 * omega * data.qvel[j.dof])
        mujoco.mj_step(model, data)
        for j in joints:
            reached[j.name] = (min(reached[j.name][0], data.qpos[j.qpos]), max(reached[j.name][1], data.qpos[j.qpos]))
        if not (np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()):
            problems.append(f"NaN in the state at step {step}")
            break
        if np.abs(data.qvel).max(initial=0.0) > 1e3 * span / period:
            problems.append(f"velocity blew up to {np.abs(data.qvel).max():.3g} at step {step}")
            break
    for w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL):
        count = int(data.warning[w].number)
        if count:
            problems.append(f"{w.name} x{count}")
    spans = {j.name: 2 * np.pi if j.continuous else max(j.upper - j.lower, 1e-12) for j in joints}
    coverage = ", ".join(f"{name} {(hi - lo) / spans[name]:.0%}" for name, (lo, hi) in reached.items())
    detail = "; ".join(problems) if problems else (f"{config.dynamics_steps} steps, finite and bounded; "
                                                   f"range covered: {coverage or 'no movable joints'}")
    report.checks.append(Check("dynamics", not problems, detail))


def validate_asset(folder: Path, config: ValidateConfig | None = None) -> AssetReport:
    """Run every check on one exported folder (``folder/mobility.urdf``) and report all problems."""
    import mujoco

    config = config or ValidateConfig()
    folder = Path(folder)
    urdf = folder / URDF_NAME
    if not urdf.is_file():
        raise ValidationError(f"no {URDF_NAME} to validate", path=folder,
                              fix="give a folder written by 'artiaug convert'")
    start = time.perf_counter()
    report = AssetReport(path=str(folder))
    messages: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda msg: messages.append(str(msg).strip()))
    try:
        try:
            model = load_mujoco(urdf)
        except (ValueError, mujoco.FatalError) as exc:
            report.checks.append(Check("load_mujoco", False, str(exc).replace("\n", " ")))
            model = None
        if model is not None:
            report.checks.append(Check("load_mujoco", True, f"{model.nbody} bodies, {model.njnt} joints, "
                                                             f"{model.ngeom} geoms"))
            data = mujoco.MjData(model)
            mujoco.mj_kinematics(model, data)
            report.diagonal = _diagonal(model, data)
            sweep(model, config, report)
            dynamics(model, config, report)
    finally:
        mujoco.set_mju_user_warning(previous)
    report.warnings.extend(messages)
    if config.pybullet:
        from artiaug.validate.pybullet_check import load_pybullet

        report.checks.append(load_pybullet(urdf))
    if config.sapien:
        from artiaug.validate.sapien_check import load_sapien

        report.checks.append(load_sapien(urdf))
    report.passed = all(c.passed for c in report.checks)
    report.seconds = time.perf_counter() - start
    return report
