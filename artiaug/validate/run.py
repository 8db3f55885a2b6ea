"""Running the checks: MuJoCo load, joint sweeps with penetration measured against rest (and, given a
reference, starting poses against the reference's), driven dynamics, PyBullet load, optionally SAPIEN
load. Simulators are imported by this package alone (this module, :mod:`artiaug.validate.memory`,
:mod:`artiaug.validate.pybullet_check`, :mod:`artiaug.validate.sapien_check`), and by
:mod:`artiaug.correct`, which reads the posed bodies of the in-memory model."""

from __future__ import annotations

import time
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from artiaug.asset import Joint
from artiaug.errors import ValidationError
from artiaug.io.dataset import URDF_NAME
from artiaug.io.mjcf import MJCF_NAME
from artiaug.io.urdf import parse_xml, read_joints
from artiaug.validate.genesis_check import load_genesis
from artiaug.validate.mjcf_check import load_mjcf
from artiaug.validate.pybullet_check import load_pybullet
from artiaug.validate.report import AssetReport, Check, Penetration, ValidateConfig, limit_mismatch
from artiaug.validate.sapien_check import load_sapien


@dataclass(frozen=True)
class _Joint:
    """A movable MuJoCo joint: name, qpos address, dof address, range (lo, hi), continuous flag."""

    name: str
    qpos: int
    dof: int
    lower: float
    upper: float
    continuous: bool

    rest = 0.0
    """The value at which the geometry is stored (PartNet-Mobility models every part at 0), and so
    the pose whose contacts are by design, even where the limits exclude it."""

    @property
    def start(self) -> float:
        """The rest value clipped into the limits: where the driven dynamics begin."""
        return self.rest if self.continuous else float(np.clip(self.rest, self.lower, self.upper))

    @property
    def span(self) -> float:
        """The range, radians or metres (one turn for a continuous joint)."""
        return 2 * np.pi if self.continuous else self.upper - self.lower

    def values(self, steps: int) -> np.ndarray:
        """(steps,) joint values over the range (one full turn for a continuous joint)."""
        if self.continuous:
            return np.linspace(0.0, 2 * np.pi, steps)
        return np.linspace(self.lower, self.upper, steps)


def load_mujoco(urdf: Path):
    """Compile ``urdf`` with parent-child contacts enabled -> ``mujoco.MjModel``. Raises on failure.

    MuJoCo's asset cache is cleared first: it keys meshes by path, so a folder rewritten in
    place (a sample exported again after correction) would otherwise be checked with the
    meshes it had before.
    """
    import mujoco

    mujoco.mj_clearCache(mujoco.mj_getCache())
    spec = mujoco.MjSpec.from_file(str(urdf))
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_FILTERPARENT
    return spec.compile()


def movable_joints(model) -> list[_Joint]:
    """The hinge and slide joints of ``model``, in model order."""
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


def limits_as_filed(model, filed: list[Joint], tolerance: float = 1e-6) -> list[str]:
    """How the joints MuJoCo compiled into ``model`` move otherwise than the file's joints ``filed``
    allow: a limited joint compiled without its limits or with others, a joint the file locks (an
    empty range, read as fixed) that MuJoCo lets turn; empty where every joint moves as filed."""
    import mujoco

    compiled = {model.joint(j).name: j for j in range(model.njnt)
                if int(model.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))}
    problems = []
    for joint in filed:
        j = compiled.get(joint.name)
        if j is None:
            continue
        if joint.type == "fixed":
            problems.append(f"joint '{joint.name}' moves freely in MuJoCo, which reads an empty range as no limit; "
                            "the file locks it (give it a range, or make it fixed)")
        elif joint.limited and not model.jnt_limited[j]:
            problems.append(f"joint '{joint.name}' has no limits in MuJoCo, "
                            f"file [{joint.lower:.4g}, {joint.upper:.4g}]")
        elif joint.limited and (mismatch := limit_mismatch(joint, *map(float, model.jnt_range[j]), tolerance)):
            problems.append(mismatch)
    return problems


CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
"""(8, 3) the corners of a unit box about its centre."""


def _box_corners(model, data, g: int) -> np.ndarray:
    """(8, 3) world corners of geom ``g``'s own bounding box (``geom_aabb``) in ``data``'s pose, metres."""
    box = model.geom_aabb[g].astype(np.float64)
    return (box[:3] + CORNERS * box[3:]) @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]


def model_diagonal(model, data) -> float:
    """Bounding-box diagonal of every geom at the current pose, metres: a mesh by its vertices, a
    primitive (box, sphere, cylinder...) by the corners of its own bounding box (``geom_aabb``)."""
    import mujoco

    points = []
    for g in range(model.ngeom):
        if int(model.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_MESH):
            mesh = model.geom_dataid[g]
            start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
            verts = model.mesh_vert[start:start + count].astype(np.float64)
            points.append(verts @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g])
        elif int(model.geom_type[g]) != int(mujoco.mjtGeom.mjGEOM_PLANE):  # a plane is infinite
            points.append(_box_corners(model, data, g))
    if not points:
        return 0.0
    allp = np.concatenate(points)
    return float(np.linalg.norm(allp.max(0) - allp.min(0)))


@dataclass(frozen=True)
class Contact:
    """The deepest contact of one pair of collision geoms in one state.

    Attributes:
        geoms: the two geom ids, smaller first.
        depth: penetration, metres (positive: overlapping).
        normal: (3,) unit contact normal in the world frame, pointing from ``geoms[0]`` to ``geoms[1]``.
    """

    geoms: tuple[int, int]
    depth: float
    normal: np.ndarray


def geom_contacts(model, data, qpos: np.ndarray) -> dict[tuple[int, int], Contact]:
    """Set ``qpos``, run kinematics and collision -> {(geom a, geom b): deepest :class:`Contact`}.

    Pairs are geoms, not bodies, so that a part made of convex pieces is
    measured piece by piece (see :class:`_Baseline`). Pairs within one body are
    left out.
    """
    import mujoco

    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    mujoco.mj_collision(model, data)
    found: dict[tuple[int, int], Contact] = {}
    if not data.ncon:
        return found
    contacts = data.contact
    depth = -np.asarray(contacts.dist, dtype=np.float64)
    g1, g2 = np.asarray(contacts.geom1), np.asarray(contacts.geom2)
    keep = (depth > 0) & (model.geom_bodyid[g1] != model.geom_bodyid[g2])
    frames = np.asarray(contacts.frame)
    for i in np.flatnonzero(keep)[np.argsort(-depth[keep], kind="stable")]:  # deepest first
        a, b = int(g1[i]), int(g2[i])
        pair = (min(a, b), max(a, b))
        if pair not in found:
            normal = frames[i, :3].astype(np.float64)
            found[pair] = Contact(pair, float(depth[i]), normal if a < b else -normal)
    return found


def body_contacts(model, data, qpos: np.ndarray) -> dict[tuple[int, int], Contact]:
    """Like :func:`geom_contacts`, but only the deepest contact of each body pair (keyed by the
    pair of the two bodies' first geoms)."""
    out: dict[tuple[int, int], Contact] = {}
    for pair, contact in geom_contacts(model, data, qpos).items():
        a, b = _body_pair(model, pair)
        key = (int(model.body_geomadr[a]), int(model.body_geomadr[b]))
        if key not in out or contact.depth > out[key].depth:
            out[key] = contact
    return out


def _body_pair(model, pair: tuple[int, int]) -> tuple[int, int]:
    a, b = sorted((int(model.geom_bodyid[pair[0]]), int(model.geom_bodyid[pair[1]])))
    return a, b


PairKey = tuple[str, int, str, int]
"""A geom pair named so that another asset of the same structure names it alike: (body, rank of the
geom among its body's geoms) for each geom, in name order."""


def pair_key(model, pair: tuple[int, int]) -> PairKey:
    """The :data:`PairKey` of geom ``pair`` in ``model``."""
    ends = []
    for g in pair:
        body = int(model.geom_bodyid[g])
        ends.append((model.body(body).name or "world", g - int(model.body_geomadr[body])))
    (a, ra), (b, rb) = sorted(ends)
    return a, ra, b, rb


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
    def of(cls, model, contacts: dict[tuple[int, int], Contact]) -> _Baseline:
        bodies: dict[tuple[int, int], float] = {}
        members: dict[tuple[int, int], set[int]] = {}
        for pair, contact in contacts.items():
            key = _body_pair(model, pair)
            bodies[key] = max(bodies.get(key, 0.0), contact.depth)
            members.setdefault(key, set()).update(pair)
        return cls({p: c.depth for p, c in contacts.items()}, bodies, members)

    def allowance(self, model, pair: tuple[int, int]) -> float:
        if pair in self.pairs:
            return self.pairs[pair]
        key = _body_pair(model, pair)
        touching = self.members.get(key, set())
        return self.bodies[key] if pair[0] in touching and pair[1] in touching else 0.0


def _body_boxes(model, qpos: np.ndarray) -> np.ndarray:
    """(nbody, 2, 3) world bounding box (lower, upper corner) of each body's own collision geoms in state
    ``qpos``, metres; a body with none has its subtree's, or its origin where that has none either (the
    world body's box is never used)."""
    import mujoco

    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    boxes = np.full((model.nbody, 2, 3), [[np.inf], [-np.inf]])
    for g in range(model.ngeom):
        points = _box_corners(model, data, g)
        b = int(model.geom_bodyid[g])
        boxes[b] = [np.minimum(boxes[b, 0], points.min(0)), np.maximum(boxes[b, 1], points.max(0))]
    for b in range(model.nbody - 1, 0, -1):  # children come after their parents
        if not np.isfinite(boxes[b]).all():
            kids = [c for c in range(b + 1, model.nbody) if model.body_parentid[c] == b and np.isfinite(boxes[c]).all()]
            if kids:
                boxes[b] = [np.min([boxes[c, 0] for c in kids], 0), np.max([boxes[c, 1] for c in kids], 0)]
            else:  # nothing to collide below it: the body's origin
                boxes[b] = [data.xpos[b], data.xpos[b]]
    return boxes


def neighbours(model, joints: list[_Joint], count: int) -> dict[str, list[_Joint]]:
    """For each joint, the ``count`` other limited joints whose moving bodies lie nearest its own at rest
    (distance between their bounding boxes; all of them where there are no more), in model order."""
    limited = [j for j in joints if not j.continuous]
    if len(limited) <= count + 1:
        return {j.name: [o for o in limited if o is not j] for j in joints}
    rest = model.qpos0.copy()
    for j in joints:
        rest[j.qpos] = j.rest
    boxes = _body_boxes(model, rest)
    body = {j.name: int(model.jnt_bodyid[model.joint(j.name).id]) for j in joints}
    out = {}
    for j in joints:
        a = boxes[body[j.name]]
        gap = {o.name: float(np.linalg.norm(np.maximum(0.0, np.maximum(a[0] - boxes[body[o.name], 1],
                                                                      boxes[body[o.name], 0] - a[1]))))
               for o in limited if o is not j}
        nearest = set(sorted(gap, key=lambda n: gap[n])[:count])
        out[j.name] = [o for o in limited if o.name in nearest]
    return out


def _contexts(joints: list[_Joint], swept: _Joint, config: ValidateConfig, near: list[_Joint]
              ) -> list[tuple[str, dict[int, float]]]:
    """States of the other joints for one sweep: at rest; with ``config.others`` ``limits``, also each of
    the ``near`` ones (:func:`neighbours`) alone at each limit (and at each of ``config.states``, fractions
    of its range), and all the others together at each limit (and state)."""
    if config.others == "rest":
        return [("rest", {})]
    states = config.states
    others = [j for j in joints if j is not swept and not j.continuous]
    levels = [("lower", 0.0), ("upper", 1.0), *((f"{s:g}", s) for s in states if s not in (0.0, 1.0))]

    def value(j: _Joint, s: float) -> float:
        return j.lower + s * (j.upper - j.lower)

    contexts: list[tuple[str, dict[int, float]]] = [("rest", {})]
    for j in near:
        contexts.extend((f"{j.name}={label}", {j.qpos: value(j, s)}) for label, s in levels)
    if len(others) > 1:
        contexts.extend((f"others={label}", {o.qpos: value(o, s) for o in others}) for label, s in levels)
    return contexts


@dataclass(frozen=True)
class Excess:
    """A contact deeper than it may be.

    Attributes:
        contact: the contact.
        allowance: metres it may reach: its sweep's rest depth (a sweep state), or the
            reference's depth of the same pair in the same starting pose (a starting pose).
        base: (nq,) the sweep's starting pose, shared by every excess of the sweep, so that an object
            with contacts in many states does not hold a state for each.
        at: the qpos address of the swept joint.
        joint: the swept joint; ``value`` its value; ``context`` the other joints' state.
        start: True for a sweep's starting pose measured against the reference.
        seat: True for two bodies in contact in the reference's rest pose and apart in this one:
            ``contact`` is then their nearest two geoms, its depth their distance (metres, positive)
            and its normal from the first to the second (see :func:`seat_contacts`).
    """

    contact: Contact
    allowance: float
    base: np.ndarray
    at: int
    joint: str
    value: float
    context: str
    start: bool = False
    seat: bool = False

    @property
    def qpos(self) -> np.ndarray:
        """(nq,) the state: the starting pose with the swept joint at ``value``."""
        q = self.base.copy()
        q[self.at] = self.value
        return q

    @property
    def new(self) -> float:
        """Metres beyond the allowance."""
        return self.contact.depth - self.allowance


StartDepths = dict[tuple[str, str], dict[PairKey, float]]
"""The contacts of each sweep's starting pose: (swept joint, context) -> {pair: depth, metres}."""


Note = Callable[[str], None]
"""Told what a long check is doing now (``sweeping joint_3``), for a progress display."""


def _measure(config: ValidateConfig) -> Callable[..., dict[tuple[int, int], Contact]]:
    return geom_contacts if config.contacts == "geoms" else body_contacts


def _starts(model, joints: list[_Joint], config: ValidateConfig) -> Iterator[tuple[_Joint, str, np.ndarray]]:
    """Every sweep's starting pose: (swept joint, context label, (nq,) qpos with the swept joint at rest)."""
    rest = model.qpos0.copy()
    for j in joints:
        rest[j.qpos] = j.rest
    near = neighbours(model, joints, config.neighbours)
    for j in joints:
        for label, fixed in _contexts(joints, j, config, near[j.name]):
            base = rest.copy()
            for adr, value in fixed.items():
                base[adr] = value
            yield j, label, base


def start_depths(model, config: ValidateConfig) -> StartDepths:
    """The :data:`StartDepths` of ``model`` (a reference, for :func:`excesses`)."""
    import mujoco

    data = mujoco.MjData(model)
    measure = _measure(config)
    return {(j.name, label): {pair_key(model, p): c.depth for p, c in measure(model, data, base).items()}
            for j, label, base in _starts(model, movable_joints(model), config)}


def excesses(model, config: ValidateConfig, reference: StartDepths | None = None,
             margin: float = 0.0, sweeps: bool = True) -> list[Excess]:
    """Every contact, over every sweep of every joint, deeper than its allowance plus ``margin`` metres.

    A sweep state is measured against its starting pose (:class:`_Baseline`); with a
    ``reference``, each starting pose is also measured against the reference's
    depth of the same pair in the same starting pose. Without ``sweeps``, only the
    starting poses are measured.
    """
    return [e for _, found in sorted(_by_state(model, config, reference, margin, sweeps), key=lambda s: s[0])
            for e in found]


StateKey = tuple[str, str, float]
"""A sweep state: (swept joint, context label, the joint's value)."""


def excesses_until(model, config: ValidateConfig, reference: StartDepths | None, margin: float,
                   stop: Callable[[list[Excess]], bool], first: Collection[StateKey] = ()) -> list[Excess] | None:
    """:func:`excesses` (same excesses, same order), or ``None`` as soon as ``stop``, called with each
    state's excesses in turn, returns True: a search that only needs to know whether a shape is better
    than another stops measuring the worse one there. The starting poses come first, then the
    states in ``first`` (where the other shape was deepest, so the stop comes early), then the rest."""
    chunks = []
    for index, found in _by_state(model, config, reference, margin, True, first):
        if stop(found):
            return None
        chunks.append((index, found))
    return [e for _, found in sorted(chunks, key=lambda s: s[0]) for e in found]


def _by_state(model, config: ValidateConfig, reference: StartDepths | None, margin: float, sweeps: bool,
              first: Collection[StateKey] = (), progress: Note | None = None) -> Iterator[tuple[int, list[Excess]]]:
    """(index of the state in :func:`excesses`' order, its excesses) for every starting pose, then every
    sweep state, those in ``first`` ahead of the others; ``progress`` is told of each joint swept."""
    import mujoco

    data = mujoco.MjData(model)
    measure = _measure(config)
    later: list[tuple[int, _Joint, str, np.ndarray, _Baseline, float]] = []
    index = 0
    seats = seat_pairs(reference) if reference is not None and config.seat else set()
    if seats:
        mujoco.mj_kinematics(model, data)
        reach = SEAT_REACH * model_diagonal(model, data)
    for j, label, base in _starts(model, movable_joints(model), config):
        contacts = measure(model, data, base)
        found = []
        if reference is not None:
            theirs = reference.get((j.name, label), {})
            for pair, contact in contacts.items():
                allowed = theirs.get(pair_key(model, pair), 0.0)
                if contact.depth > allowed + margin:
                    found.append(Excess(contact, allowed, base, j.qpos, j.name, j.rest, label, start=True))
        if seats and label == "rest":  # the rest pose, once: every joint's first starting pose is it
            found.extend(Excess(c, 0.0, base, j.qpos, j.name, j.rest, label, start=True, seat=True)
                         for c in seat_contacts(model, data, base, seats, reach).values() if c.depth > margin)
            seats = set()
        yield index, found
        index += 1
        if not sweeps:
            continue
        baseline = _Baseline.of(model, contacts)
        for value in j.values(config.steps):
            later.append((index, j, label, base, baseline, float(value)))
            index += 1
    swept = None
    for i, j, label, base, baseline, value in sorted(later, key=lambda s: (s[1].name, s[2], s[5]) not in first):
        if progress is not None and j is not swept:
            swept = j
            progress(f"sweeping {j.name}")
        q = base.copy()
        q[j.qpos] = value
        found = []
        for pair, contact in measure(model, data, q).items():
            allowed = baseline.allowance(model, pair)
            if contact.depth > allowed + margin:
                found.append(Excess(contact, allowed, base, j.qpos, j.name, value, label))
        yield i, found


def sweep_states(model, config: ValidateConfig) -> int:
    """How many states :func:`excesses` sweeps (every joint, context and step), starting poses left out."""
    joints = movable_joints(model)
    near = neighbours(model, joints, config.neighbours)
    return sum(len(_contexts(joints, j, config, near[j.name])) for j in joints) * config.steps


def deepest_by_state(found: list[Excess]) -> list[Excess]:
    """The deepest of ``found`` in each state (each swept joint, context and value; a starting
    pose apart from the sweep state at the same value)."""
    deepest: dict[tuple[str, str, float, bool], Excess] = {}
    for e in found:
        key = (e.joint, e.context, e.value, e.start)
        if key not in deepest or e.new > deepest[key].new:
            deepest[key] = e
    return list(deepest.values())


def seat_pairs(reference: StartDepths) -> set[tuple[str, str]]:
    """The body pairs (names, in order) in contact in the reference's rest pose."""
    return {(a, b) if a < b else (b, a) for (_, label), depths in reference.items() if label == "rest"
            for a, _, b, _ in depths if a != b}


def seat_contacts(model, data, qpos: np.ndarray, pairs: set[tuple[str, str]], reach: float
                  ) -> dict[tuple[str, str], Contact]:
    """Each body pair of ``pairs`` (names) whose collision geoms are apart in state ``qpos``, (nq,) ->
    the :class:`Contact` of its nearest two geoms with ``depth`` their distance, metres (at most
    ``reach``, where they are farther), and ``normal`` from the first geom to the second. A part
    lifted off what it rests on in the reference (a handle out of its ears, a lever above its body)
    has no contact to penetrate, so only this shows it."""
    import mujoco

    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    colliding = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    geoms: dict[str, list[int]] = {}
    for g in np.flatnonzero(colliding):
        geoms.setdefault(model.body(int(model.geom_bodyid[g])).name or "world", []).append(int(g))
    fromto = np.zeros(6)
    out = {}
    for a, b in sorted(pairs):
        nearest: tuple[float, int, int, np.ndarray] | None = None
        touching = False
        for ga in geoms.get(a, []):
            for gb in geoms.get(b, []):
                distance = mujoco.mj_geomDistance(model, data, ga, gb, reach, fromto)
                touching = distance <= 0.0
                if touching:
                    break
                if nearest is None or distance < nearest[0]:
                    nearest = (distance, ga, gb, fromto[3:] - fromto[:3])
            if touching:
                break
        if touching or nearest is None:
            continue
        distance, ga, gb, direction = nearest
        length = float(np.linalg.norm(direction))
        normal = direction / length if length > 0 else np.zeros(3)
        out[(a, b)] = Contact((min(ga, gb), max(ga, gb)), float(distance), normal if ga < gb else -normal)
    return out


def sweep(model, config: ValidateConfig, report: AssetReport, reference: StartDepths | None = None,
          progress: Note | None = None) -> None:
    """Sweep every movable joint in every context; record rest contacts, the worst and failing pairs.

    With a ``reference``, a starting pose whose contact is deeper than the reference's
    same contact, beyond the tolerance, fails the ``rest`` check, and (``config.seat``) two bodies
    that touch at rest in the reference and are farther apart than the tolerance here fail the
    ``seat`` check; ``report.seats`` has every such pair's distance. Without one, the rest
    contacts are listed in ``report.rest_contacts``, and the ``rest`` check fails only a
    body pair deeper than ``config.rest_limit``: a part inside another.
    """
    import mujoco

    data = mujoco.MjData(model)
    diagonal = report.diagonal
    tol = config.tolerance * diagonal

    def body(b: int) -> str:
        return model.body(b).name or "world"

    def penetration(e: Excess) -> Penetration:
        a, b = _body_pair(model, e.contact.geoms)
        return Penetration(body(a), body(b), e.new, e.new / diagonal, e.joint, e.value, e.context)

    joints = movable_joints(model)
    rest = model.qpos0.copy()
    for j in joints:
        rest[j.qpos] = j.rest
    if reference is not None:  # how far apart each seat is: measured here only where the sweep does not
        pairs = seat_pairs(reference)
        apart = {} if config.seat else seat_contacts(model, data, rest, pairs, SEAT_REACH * diagonal)
        report.seats = {f"{a}|{b}": apart[(a, b)].depth / diagonal if (a, b) in apart else 0.0
                        for a, b in sorted(pairs)}
    report.rest_contacts = {}
    for pair, c in _measure(config)(model, data, rest).items():
        a, b = _body_pair(model, pair)
        key = f"{body(a)}|{body(b)}"
        report.rest_contacts[key] = max(report.rest_contacts.get(key, 0.0), c.depth / diagonal)
    worst: dict[tuple[int, int], Penetration] = {}
    starts: dict[tuple[int, int], Penetration] = {}
    overall: Penetration | None = None
    deepest = 0.0  # the sum over sweep states of each one's deepest excess, for APD
    # state by state, in excesses()' order, keeping only what the report needs: an object whose parts
    # overlap in many states has millions of excesses over its sweeps
    for _, found in _by_state(model, config, reference, 0.0, True, progress=progress):
        deepest += max((e.new for e in found if not e.start), default=0.0)
        for e in found:
            p = penetration(e)
            bodies = _body_pair(model, e.contact.geoms)
            if e.seat:  # the seat check below
                report.seats["|".join(sorted((p.body_a, p.body_b)))] = e.contact.depth / diagonal
                continue
            if e.start:
                if e.new > tol and (bodies not in starts or p.depth > starts[bodies].depth):
                    starts[bodies] = p
                continue
            if overall is None or p.depth > overall.depth:
                overall = p
            if e.new > tol and (bodies not in worst or p.depth > worst[bodies].depth):
                worst[bodies] = p
    report.apd = deepest / max(sweep_states(model, config), 1) / diagonal if diagonal > 0 else 0.0
    report.worst = overall
    report.failures = sorted(worst.values(), key=lambda p: -p.depth)
    report.start_failures = sorted(starts.values(), key=lambda p: -p.depth)
    if report.failures:
        f = report.failures[0]
        detail = (f"{len(report.failures)} body pair(s) penetrate; worst {f.body_a}|{f.body_b} "
                  f"{f.fraction:.2%} of diagonal at {f.joint}={f.value:.4g} ({f.context})")
    else:
        worst_text = f"{overall.fraction:.2%}" if overall else "0%"
        detail = f"{len(joints)} joint(s), worst new penetration {worst_text} of diagonal"
    report.checks.append(Check("sweep", not report.failures, detail))
    if reference is not None:
        if report.start_failures:
            f = report.start_failures[0]
            detail = (f"{len(report.start_failures)} body pair(s) deeper than in the reference; worst "
                      f"{f.body_a}|{f.body_b} {f.fraction:.2%} of diagonal beyond it ({f.context} of {f.joint})")
        else:
            detail = "no pair deeper than in the reference beyond the tolerance"
        report.checks.append(Check("rest", not report.start_failures, detail))
        if config.seat:
            apart = _beyond(report.seats, config.tolerance)
            detail = (f"{apart} of diagonal apart at rest, touching in the reference" if apart else
                      f"{len(report.seats)} body pair(s) touching at rest in the reference still touch, within "
                      f"the tolerance")
            report.checks.append(Check("seat", not apart, detail))
    else:
        buried = _beyond(report.rest_contacts, config.rest_limit)
        detail = (f"{buried} of diagonal deep at rest (more than {config.rest_limit:.0%}: a part inside another)"
                  if buried else
                  f"deepest at rest {max(report.rest_contacts.values(), default=0.0):.2%} of diagonal "
                  f"(up to {config.rest_limit:.0%} is how hinges are modelled)")
        report.checks.append(Check("rest", not buried, detail))


def _beyond(values: dict[str, float], limit: float) -> str:
    """The body pairs of ``values`` (``a|b`` -> a share of the diagonal) beyond ``limit``, each with its
    share ("" where none is)."""
    return ", ".join(f"{k} {v:.2%}" for k, v in values.items() if v > limit)


def contact_free_limits(model, config: ValidateConfig, reference: StartDepths | None = None, share: float = 1.0
                        ) -> dict[str, tuple[float, float]]:
    """Limits trimmed to where contact begins: for every joint whose sweep fails (beyond the tolerance)
    with the other joints at rest, the widest range about its start (rest clipped into the limits)
    over which no sweep state of it, in any context, penetrates beyond ``share`` of the tolerance
    (a range cut where its contact is rising, with that much room left below the tolerance).
    Where every failure needs the other joints away from rest (two legs that meet only when both
    fold), one trimmed joint clears it: only the joint whose own trim keeps the largest share of its
    range is trimmed, further towards its start where the other joints' sweeps still meet it beyond
    the tolerance (:func:`_clearing_range`). Joints that pass keep their limits, however near the
    tolerance their contact comes; a continuous joint is left as it is. A failing starting pose
    cannot be trimmed away and is left for validation to report, and so is a joint with no
    contact-free values about its start."""
    import mujoco

    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    tol = config.tolerance * model_diagonal(model, data)
    bad: dict[str, list[float]] = {}  # per swept joint, its states beyond the cut (share of the tolerance)
    beyond: set[str] = set()  # joints with a state beyond the tolerance
    alone: set[str] = set()  # joints that fail with the others at rest
    for e in excesses(model, config, reference, margin=share * tol):
        if not e.start:
            bad.setdefault(e.joint, []).append(e.value)
            if e.new > tol:
                beyond.add(e.joint)
                if e.context == "rest":
                    alone.add(e.joint)
    out = {}
    joints = {j.name: j for j in movable_joints(model)}
    for j in joints.values():
        if j.continuous or j.name not in beyond:
            continue
        values = j.values(config.steps)
        failing = np.isin(values, bad[j.name])
        s = j.start
        above = values[(values > s) & failing]
        below = values[(values < s) & failing]
        ok = values[~failing]
        upper = ok[(ok >= s) & (ok < above.min())].max(initial=s) if len(above) else j.upper
        lower = ok[(ok <= s) & (ok > below.max())].min(initial=s) if len(below) else j.lower
        if upper > lower:  # a range with nothing left to keep is for validation to report
            out[j.name] = (float(lower), float(upper))
    if alone & set(out) or not out:
        return {n: r for n, r in out.items() if n in alone}
    # contact only in combinations of states: the joint that keeps most of its range gives up the rest
    name = max(out, key=lambda n: (out[n][1] - out[n][0]) / joints[n].span)
    kept = _clearing_range(model, config, reference, tol, joints[name], out[name])
    return {name: kept} if kept is not None else {}


def _clearing_range(model, config: ValidateConfig, reference: StartDepths | None, tol: float, joint: _Joint,
                    first: tuple[float, float], halvings: int = 8) -> tuple[float, float] | None:
    """The widest range of ``joint`` between its start and the ``first`` trim, shrunk towards the start by
    bisection, with which no sweep state of any joint fails (the other joints' sweeps meet it at
    its new limits); None where even the least range tried fails."""
    index = model.joint(joint.name).id
    original = model.jnt_range[index].copy()

    def shrunk(share: float) -> tuple[float, float]:
        lo, hi = (joint.start + share * (v - joint.start) for v in first)
        return lo, hi

    def clear(share: float) -> bool:
        model.jnt_range[index] = shrunk(share)
        return not any(not e.start for e in excesses(model, config, reference, margin=tol))

    try:
        if clear(1.0):
            return first
        low, high = 0.0, 1.0
        for _ in range(halvings):
            mid = (low + high) / 2
            low, high = (mid, high) if clear(mid) else (low, mid)
        if low == 0.0:
            return None
        return shrunk(low)
    finally:
        model.jnt_range[index] = original


def _designed_pairs(model, config: ValidateConfig, qpos: np.ndarray) -> set[tuple[int, int]]:
    """Geom pairs that a sweep from ``qpos`` allows to touch (:class:`_Baseline`): pairs in contact in
    that state, and pairs of geoms that are both part of their bodies' contact there."""
    import mujoco

    data = mujoco.MjData(model)
    contacts = geom_contacts(model, data, qpos)
    baseline = _Baseline.of(model, contacts)
    members = sorted({g for pair in contacts for g in pair})
    return {(a, b) for i, a in enumerate(members) for b in members[i + 1:]
            if model.geom_bodyid[a] != model.geom_bodyid[b] and baseline.allowance(model, (a, b)) > 0}


def dynamics(model, config: ValidateConfig, report: AssetReport, progress: Note | None = None) -> None:
    """Drive each joint from its start towards each limit with a servo, the others held at their start.

    Each drive lasts ``config.dynamics_steps`` steps; the joint must come within
    :data:`REACH` of its range of the limit (a part that jams on another part
    fails, with where it stopped), and the state must stay finite and bounded.
    Contacts that the rest pose has by design (a hinge barrel in its knuckle, the
    pairs the sweep allows, see :class:`_Baseline`) are left out of the
    simulation; the others are made soft over the sweep's tolerance (constraint
    impedance rising from nothing at contact to MuJoCo's default at the tolerance's
    depth), so a part jams where it would pass through another by more than the
    sweep allows, not where it only grazes it.
    """
    import mujoco

    data = mujoco.MjData(model)
    joints = movable_joints(model)
    steps = config.dynamics_steps
    period = steps * model.opt.timestep
    omega = 2 * np.pi * 8 / period  # servo bandwidth well above the drive's own time scale
    span = max([1.0] + [j.span for j in joints])
    start, rest = model.qpos0.copy(), model.qpos0.copy()
    for j in joints:
        start[j.qpos], rest[j.qpos] = j.start, j.rest
    designed = _designed_pairs(model, config, rest) | _designed_pairs(model, config, start)
    contype, conaffinity, bodies = model.geom_contype, model.geom_conaffinity, model.geom_bodyid

    def discard(m, d, g1: int, g2: int) -> int:  # MuJoCo's own filter, less the designed pairs
        if bodies[g1] == bodies[g2] or not (contype[g1] & conaffinity[g2] or contype[g2] & conaffinity[g1]):
            return 1
        return int((min(g1, g2), max(g1, g2)) in designed)

    problems: list[str] = []
    stops: list[str] = []
    warnings = dict.fromkeys((mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
                              mujoco.mjtWarning.mjWARN_BADQVEL), 0)
    previous, solimp = mujoco.get_mjcb_contactfilter(), model.geom_solimp.copy()
    mujoco.set_mjcb_contactfilter(discard if designed else None)
    model.geom_solimp[:] = [mujoco.mjMINIMP, 0.95, config.tolerance * report.diagonal, 0.5, 2.0]
    qadr = np.array([o.qpos for o in joints], dtype=np.int64)
    dadr = np.array([o.dof for o in joints], dtype=np.int64)
    held = np.array([o.start for o in joints])
    wanted, force = np.zeros(model.nv), np.zeros(model.nv)
    # MuJoCo integrates joint damping implicitly (Euler unless told not to, and the implicit integrators):
    # it solves (M + h D) qacc = force, so the servo asks for (M + h D) times the acceleration it wants
    implicit = model.opt.integrator != mujoco.mjtIntegrator.mjINT_RK4 and not (
        model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
        and model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    damping = model.opt.timestep * model.dof_damping if implicit else np.zeros(model.nv)
    try:
        for k, j in enumerate(joints):
            goals = [("turn", 2 * np.pi)] if j.continuous else [("lower", j.lower), ("upper", j.upper)]
            if progress is not None:
                progress(f"driving {j.name}")
            for label, goal in goals:
                mujoco.mj_resetData(model, data)
                data.qpos[:] = start
                closest = j.start
                target = held.copy()
                for step in range(steps):
                    ramp = 0.5 - 0.5 * np.cos(np.pi * min(1.0, step / (0.6 * steps)))  # 0 -> 1, then held
                    target[k] = j.start + ramp * (goal - j.start)
                    # computed torque: the mass matrix times a PD acceleration, plus the bias forces (gravity,
                    # Coriolis) and less the passive ones (joint damping) of this very state (between the two
                    # halves of the step), so every joint follows at one bandwidth however heavy what it
                    # carries, and the servos of a chain do not fight
                    mujoco.mj_step1(model, data)
                    wanted[dadr] = omega**2 * (target - data.qpos[qadr]) - 2 * omega * data.qvel[dadr]
                    mujoco.mj_mulM(model, data, force, wanted)
                    data.qfrc_applied[:] = force + damping * wanted + data.qfrc_bias - data.qfrc_passive
                    mujoco.mj_step2(model, data)
                    if not (np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()):
                        problems.append(f"NaN in the state at step {step} driving {j.name} to {label}")
                        break
                    if np.abs(data.qvel).max(initial=0.0) > 1e3 * span / period:
                        problems.append(f"velocity blew up to {np.abs(data.qvel).max():.3g} at step {step} "
                                        f"driving {j.name} to {label}")
                        break
                    if abs(data.qpos[j.qpos] - goal) < abs(closest - goal):
                        closest = float(data.qpos[j.qpos])
                else:
                    if abs(closest - goal) > REACH * j.span:
                        stops.append(f"{j.name} driven to {label} {goal:.4g} stopped at {closest:.4g}")
                for w in warnings:
                    warnings[w] += int(data.warning[w].number)
    finally:
        mujoco.set_mjcb_contactfilter(previous)
        model.geom_solimp[:] = solimp
    problems.extend(f"{w.name} x{n}" for w, n in warnings.items() if n)
    problems.extend(stops)
    drives = sum(1 if j.continuous else 2 for j in joints)
    detail = "; ".join(problems) if problems else (
        f"{drives} drive(s) of {steps} steps, each joint within {REACH:.0%} of its range of every limit"
        if joints else "no movable joints")
    report.checks.append(Check("dynamics", not problems, detail))


REACH = 0.05
"""How close (share of its range) a driven joint must come to the limit it is driven to."""

SEAT_REACH = 0.1
"""How far apart (share of the diagonal) :func:`seat_contacts` measures two bodies; farther reads as this."""


def validate_asset(folder: Path, config: ValidateConfig | None = None,
                   reference: Path | StartDepths | None = None, progress: Note | None = None) -> AssetReport:
    """Run every check on one exported folder (``folder/mobility.urdf``) and report all problems.

    ``reference`` is the folder of the asset ``folder`` was made from (same links,
    joints and collision pieces), or its :func:`start_depths`: each sweep's starting
    pose must then penetrate no deeper than the reference's, beyond the tolerance
    (the ``rest`` check). ``progress`` is told which joint the sweep and the dynamics are at.
    """
    import mujoco

    config = config or ValidateConfig()
    folder = Path(folder)
    urdf = folder / URDF_NAME
    if not urdf.is_file():
        raise ValidationError(f"no {URDF_NAME} to validate", path=folder,
                              fix="give a folder written by 'artiaug convert'")
    if isinstance(reference, Path | str) and not (Path(reference) / URDF_NAME).is_file():
        raise ValidationError(f"no {URDF_NAME} in the reference", path=reference,
                              fix="give the folder of the asset this one was made from")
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
        theirs = reference if isinstance(reference, dict) else None
        if model is not None and isinstance(reference, Path | str):
            try:
                theirs = start_depths(load_mujoco(Path(reference) / URDF_NAME), config)
            except (ValueError, mujoco.FatalError) as exc:
                raise ValidationError(f"the reference does not load in MuJoCo ({exc})", path=reference,
                                      fix="validate the reference on its own first") from exc
        if model is not None and model.ngeom == 0:  # nothing to collide, see or simulate: not an asset
            report.checks.append(Check("load_mujoco", False, f"{model.nbody} bodies and no geometry at all"))
            model = None
        if model is not None:
            moved = limits_as_filed(model, read_joints(parse_xml(urdf), urdf))
            report.checks.append(Check("load_mujoco", not moved, "; ".join(moved) or (
                f"{model.nbody} bodies, {model.njnt} joints, {model.ngeom} geoms, limits as in the file")))
            data = mujoco.MjData(model)
            mujoco.mj_kinematics(model, data)
            report.diagonal = model_diagonal(model, data)
            sweep(model, config, report, theirs, progress)
            dynamics(model, config, report, progress)
        if (folder / MJCF_NAME).is_file():
            report.checks.append(load_mjcf(folder))
    finally:
        mujoco.set_mju_user_warning(previous)
    report.warnings.extend(messages)
    if config.pybullet:
        report.checks.append(load_pybullet(urdf))
    if config.sapien:
        report.checks.append(load_sapien(urdf))
    if config.genesis:
        report.checks.append(load_genesis(urdf))
    report.passed = all(c.passed for c in report.checks)
    report.seconds = time.perf_counter() - start
    return report
