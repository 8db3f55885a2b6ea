"""Physics-aware correction: a sample's parameters moved until its parts stop passing through each other.

A sample of every mode is a deformation linear in a parameter vector θ (P,):
the global code of ``synchronized`` sampling, the per-piece codes of
``independent`` sampling, the per-link scale factors (less one) of ``scaling``.
So are its collision pieces and its joint pivots at rest, and, for a fixed
joint state, their posed positions (rotations do not depend on θ; pivots and
vertices move linearly). Correction works in that space, so a corrected sample
stays in the family it was drawn from and keeps its textures, topology and
joint attachment.

**The energy.** The sample's pieces are compiled into an in-memory MuJoCo model
(:mod:`artiaug.validate.memory`) and swept exactly as ``validate`` sweeps the
exported folder (:func:`artiaug.validate.run.excesses`): every joint through
its range in ``steps`` states, the other joints at rest, at each limit and at
the category's extra states; each contact is measured against its sweep's
starting pose, and each starting pose against the reference's; two bodies
that touch at rest in the reference and are apart in the sample count their
distance as an excess (a seat). E(θ) is the
sum of squared excesses beyond ``margin`` times the tolerance. MuJoCo's
convex-convex depth is the exact penetration depth d = max_{x∈A} n·x − min_{y∈B} n·y
along its contact normal n, whose derivative (envelope theorem) is
n·(∂x*/∂θ − ∂y*/∂θ) at the two support points. Since posed positions are
affine in θ, these derivatives are exact (see :class:`Kinematics`); where a
child turned about its hinge is turned back (``unturn``), they hold that
turn fixed at the current θ.

**The steps.** Gauss-Newton on E, aiming each excess below the margin (``aim``)
so that it crosses it, each step also pulled towards the drawn θ₀ (``anchor``):
it minimises the linearised squared excesses plus ``damping`` times the squared
distance from θ₀ in the shape metric (the pieces' mean squared vertex
displacement, a quadratic form in θ − θ₀), so the correction ends at the
clear code nearest the draw it can find rather than wherever its path led;
a step is halved until E decreases. A fixed pull would balance the excesses
short of clearing them, so where a step stalls the pull is relaxed (``relax``,
a penalty continuation). Where no halving lowers E (MuJoCo's contact
normal is not always the penetration direction, so the step can point the
wrong way), the step follows a forward-difference gradient of E as MuJoCo
measures it instead (``probe``). It stops when no contact exceeds the margin,
after ``steps`` iterations, or when neither step lowers E. Where that leaves
contacts (the code space has a few dimensions, and a deformation far out may
have no clear shape nearby), the sample retreats along the segment from θ to
θ = 0, which is the reference itself, its joint ranges going back to the
reference's with it: bisection finds a share s of θ whose deepest excess is
within the margin, or no deeper than halfway from the reference's own (which
validation passes) to the tolerance, the largest it can tell apart, so the
sample keeps as much of its deformation as the physics allows. A share below
``min_share`` is not taken: so close to its reference, the sample would be a
copy of it, not a new shape, and a new code is the better answer.

Pure computation besides the MuJoCo collision queries; object frame, metres.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from artiaug.compose import Layout, attach, compose
from artiaug.errors import ArtiaugError
from artiaug.validate import ValidateConfig
from artiaug.validate.memory import PieceModel, piece_model
from artiaug.validate.run import Excess, StartDepths, StateKey, excesses, excesses_until, start_depths

AT_MARGIN = 0.1
"""With ``anchor``, a contact within this share of the margin beyond it counts as at the margin: the
pull towards the drawn θ settles an excess onto the margin from above instead of through it."""

STALL = 0.9
"""A step that leaves more than this share of the energy has stalled: the pull towards the drawn θ is relaxed."""

RELAX_FLOOR = 1e-4
"""The least share of its weight that relaxing leaves the pull towards the drawn θ."""

Displace = Callable[[np.ndarray], list[np.ndarray]]
"""θ (P,) -> per part (N_p, 3) displacements of :class:`~artiaug.compose.Layout` points, metres; linear."""


@dataclass(frozen=True)
class CorrectConfig:
    """Settings of the correction.

    Attributes:
        enabled: correct samples that fail validation (off: keep the first draw as it is).
        steps: Gauss-Newton iterations at most (the paper takes 10 gradient steps at test time).
        margin: the aim, as a share of the validation tolerance: every excess below
            ``margin`` x tolerance, so the exported sample passes with room to spare.
        retreat: where the steps leave contacts, scale θ towards 0 (the reference) by bisection,
            ``retreat`` halvings at most (0: never), keeping at least ``min_share`` of θ.
        min_share: the least share of θ a retreat keeps; below it the sample stays failed.
        damping: weight of the change of shape against the squared excesses, relative to the
            mean squared gradient: of the distance from the drawn θ (``anchor``), else of the step.
        anchor: pull every step towards the drawn θ, not only keep the step short.
        aim: each step aims every excess at ``aim`` x the margin, so that it crosses the margin in
            a step or two instead of approaching it from above (1: aim at the margin itself).
        jam: a sample whose only failure after correction is a part that jams in the driven
            dynamics, on contacts the sweep allows, is corrected once more to ``jam`` x the margin.
        relax: where a step stalls (leaves more than :data:`STALL` of the energy) or no halving of
            it lowers the energy, the pull towards the drawn θ is weakened by this factor, down to
            :data:`RELAX_FLOOR` of its weight (1: never). A fixed pull balances the excesses it
            resists short of clearing them; relaxing it as the steps stall is a penalty
            continuation that ends at a clear code when one is near.
        probe: where no halving of the Gauss-Newton step lowers the energy, step instead along a
            forward-difference gradient of the energy itself (P + 1 sweeps), probing each
            parameter by ``probe`` x its unit of shape (0: stop there).
    """

    enabled: bool = True
    steps: int = 10
    margin: float = 0.5
    damping: float = 0.1
    retreat: int = 8
    min_share: float = 0.5
    aim: float = 0.5
    jam: float = 0.25
    relax: float = 0.1
    probe: float = 1e-2
    anchor: bool = True

    def __post_init__(self) -> None:
        if (self.steps < 0 or not 0.0 <= self.margin < 1.0 or self.damping < 0 or self.retreat < 0
                or not 0.0 < self.min_share <= 1.0 or not 0.0 <= self.aim <= 1.0
                or not 0.0 < self.jam <= 1.0 or not 0.0 < self.relax <= 1.0 or self.probe < 0):
            raise ArtiaugError(f"correction steps {self.steps}, margin {self.margin}, damping {self.damping}",
                               element="[correct]",
                               fix="use steps >= 0, 0 <= margin < 1, damping >= 0, retreat >= 0, "
                                   "0 < min_share <= 1, 0 <= aim <= 1, 0 < jam <= 1, 0 < relax <= 1 and probe >= 0")


@dataclass
class CollisionField:
    """A linear sample family restricted to the rows of a layout that collision work reads.

    Every piece's vertices, every frame origin, axis point, anchor and slot wall move exactly as
    ``displace`` moves them; the visual rows stay at zero (:func:`~artiaug.compose.compose` with
    ``visuals=False`` does not read them, given every limited joint's limits). A
    trial θ then costs a product with a few hundred rows instead of the whole
    object's field.

    Attributes:
        sizes: per part, its number of layout points N_p.
        rows: per part, (R_p,) the rows read.
        responses: per part, (P, R_p, 3) displacement of those rows per unit of each parameter, metres.
    """

    sizes: list[int]
    rows: list[np.ndarray]
    responses: list[np.ndarray]

    @classmethod
    def of(cls, lay: Layout, displace: Displace, params: int) -> CollisionField:
        rows = []
        for pp in lay.parts:
            pieces = [np.arange(r.start, r.stop) for r in pp.piece_rows.values()]
            frames = [*pp.origin_rows.values(), *pp.anchor_rows.values(),
                      *(r for ends in pp.axis_rows.values() for r in ends),
                      *(r for slots in pp.slots.values() for slot in slots for r in (*slot.lower, *slot.upper))]
            rows.append(np.unique(np.concatenate([*pieces, np.array(frames, dtype=np.int64)])))
        units = [displace(np.eye(params)[k]) for k in range(params)]
        responses = [np.stack([u[p][r] for u in units]) if params else np.zeros((0, len(r), 3))
                     for p, r in enumerate(rows)]
        return cls([len(pp.points) for pp in lay.parts], rows, responses)

    def __call__(self, theta: np.ndarray) -> list[np.ndarray]:
        out = []
        for n, rows, response in zip(self.sizes, self.rows, self.responses, strict=True):
            d = np.zeros((n, 3))
            d[rows] = np.einsum("p,prd->rd", theta, response)
            out.append(d)
        return out


def rest_tree(lay: Layout) -> tuple[list[np.ndarray], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Of ``lay`` undeformed: per piece its (V_m, 3) vertices (object frame, metres), the (M,) part of each
    piece, the (n_parts,) parent part (-1 for the root), the (n_parts, 3) origin of each part's top frame
    (zero for the root, whose frame is the object frame) and the (n_parts, 3, 3) rotation of that frame."""
    n = len(lay.parts)
    pieces = [np.zeros((0, 3))] * len(lay.pieces)
    piece_part = np.zeros(len(lay.pieces), dtype=np.int64)
    parent = np.full(n, -1, dtype=np.int64)
    origins = np.zeros((n, 3))
    for p, pp in enumerate(lay.parts):
        for c in pp.part.children:
            parent[c] = p
        for m, rows in pp.piece_rows.items():
            pieces[m], piece_part[m] = pp.points[rows], p
        if pp.part.joint is not None:
            origins[p] = pp.points[pp.origin_rows[pp.part.top]]
    return pieces, piece_part, parent, origins, np.stack([lay.frames[pp.part.top][:3, :3] for pp in lay.parts])


def posed_parts(model, data, qpos: np.ndarray, bodies: list[int], rotations: np.ndarray
                ) -> tuple[list[np.ndarray], np.ndarray]:
    """Each part's rotation from rest (3, 3) and its frame origin (3,) in state ``qpos``: the parts' MuJoCo
    ``bodies`` (:func:`part_bodies`) posed in ``data``, their rest rotations ``rotations`` (n_parts, 3, 3)."""
    import mujoco

    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    turns = [data.xmat[b].reshape(3, 3) @ r.T for b, r in zip(bodies, rotations, strict=True)]
    return turns, data.xpos[bodies].copy()


@dataclass
class Kinematics:
    """How the collision pieces and the part frames of a layout move with θ.

    Attributes:
        pieces: per piece (V_m, 3) raw vertices at θ = 0 (the reference's), object frame, metres.
        piece_responses: per piece (P, V_m, 3) displacement per unit of each parameter.
        origins: (n_parts, 3) origin of each part's top frame at θ = 0.
        origin_responses: (n_parts, P, 3); zero for the root part, whose frame is the object frame.
        piece_part: (M,) part of each piece.
        parent: (n_parts,) parent part (-1 for the root).
        rotations: (n_parts, 3, 3) rest rotation of each part's top frame.
        metric: (P, P) the Gram matrix of the pieces' vertex responses, scaled to a mean diagonal of
            1 (and kept positive definite): Δθᵀ G Δθ measures how far a change of θ moves the shape.
    """

    pieces: list[np.ndarray]
    piece_responses: list[np.ndarray]
    origins: np.ndarray
    origin_responses: np.ndarray
    piece_part: np.ndarray
    parent: np.ndarray
    rotations: np.ndarray
    metric: np.ndarray

    @classmethod
    def of(cls, lay: Layout, displace: Displace, params: int) -> Kinematics:
        """The kinematics of ``lay`` under ``displace``, for ``params`` parameters."""
        responses = [attach(lay, displace(np.eye(params)[k])) for k in range(params)]
        pieces, piece_part, parent, origins, rotations = rest_tree(lay)
        piece_responses = [np.zeros((params, 0, 3))] * len(lay.pieces)
        origin_responses = np.zeros((len(lay.parts), params, 3))
        for p, pp in enumerate(lay.parts):
            for m, rows in pp.piece_rows.items():
                piece_responses[m] = np.stack([r[p][rows] for r in responses]) if params else piece_responses[m]
            if pp.part.joint is not None:
                row = pp.origin_rows[pp.part.top]
                origin_responses[p] = [r[p][row] for r in responses]
        flat = np.concatenate([r.reshape(params, -1) for r in piece_responses] + [np.zeros((params, 0))], axis=1)
        gram = flat @ flat.T
        scale = float(np.trace(gram)) / max(params, 1)
        metric = gram / scale + 1e-6 * np.eye(params) if scale > 0 else np.eye(params)
        return cls(pieces, piece_responses, origins, origin_responses, piece_part, parent, rotations, metric)

    @property
    def params(self) -> int:
        return self.origin_responses.shape[1]

    def piece(self, m: int, theta: np.ndarray) -> np.ndarray:
        """(V_m, 3) raw vertices of piece ``m`` at rest for ``theta``."""
        return self.pieces[m] + np.einsum("p,pvd->vd", theta, self.piece_responses[m])

    def origin(self, p: int, theta: np.ndarray) -> np.ndarray:
        return self.origins[p] + theta @ self.origin_responses[p]


def _states(found: list[Excess]) -> frozenset[StateKey]:
    """The sweep states in which ``found`` has excesses (its starting poses left out)."""
    return frozenset((e.joint, e.context, e.value) for e in found if not e.start)


def _reaches(ceiling: float, target: float) -> Callable[[list[Excess]], bool]:
    """A stop for :func:`~artiaug.validate.run.excesses_until`: True once the energy of the states seen,
    the sum of squared excesses beyond ``target`` metres, reaches ``ceiling``."""
    spent = 0.0

    def stop(state: list[Excess]) -> bool:
        nonlocal spent
        spent += sum((e.new - target) ** 2 for e in state)
        return spent >= ceiling

    return stop


def part_bodies(pm: PieceModel, lay: Layout) -> list[int]:
    """The MuJoCo body of each part of ``lay``: the world body for the root, else the body named after its top."""
    return [0 if pp.part.joint is None else int(pm.model.body(pp.part.top).id) for pp in lay.parts]


def depth_gradients(pm: PieceModel, lay: Layout, kin: Kinematics, theta: np.ndarray,
                    found: list[Excess]) -> np.ndarray:
    """(E, P) derivative of each excess's depth with respect to θ, at ``theta``.

    For contact normal n from piece a to piece b, the depth is max_{x∈A} n·x − min_{y∈B} n·y
    over the posed vertices (for a seat, two pieces apart along n, their distance is its negative);
    a posed vertex of part c is x = A_c (v − o_c) + t_c with A_c
    the part's rotation from rest and t_c its frame origin in the state, so
    ∂x/∂θ = A_c (∂v/∂θ − ∂o_c/∂θ) + ∂t_c/∂θ, with ∂t_c/∂θ = ∂t_p/∂θ + A_p (∂o_c/∂θ − ∂o_p/∂θ)
    down the part tree (p the parent part).
    """
    import mujoco

    model = pm.model
    data = mujoco.MjData(model)
    bodies = part_bodies(pm, lay)
    out = np.zeros((len(found), kin.params))
    for i, e in enumerate(found):
        turn, at = posed_parts(model, data, e.qpos, bodies, kin.rotations)
        dt: dict[int, np.ndarray] = {0: np.zeros((kin.params, 3))}
        for p in range(1, len(kin.parent)):  # parents come before children
            q = int(kin.parent[p])
            dt[p] = dt[q] + (kin.origin_responses[p] - kin.origin_responses[q]) @ turn[q].T
        grad = np.zeros(kin.params)
        for side, g in ((1.0, e.contact.geoms[0]), (-1.0, e.contact.geoms[1])):
            m = int(pm.geom_piece[g])
            p = int(kin.piece_part[m])
            posed = (kin.piece(m, theta) - kin.origin(p, theta)) @ turn[p].T + at[p]
            k = int(np.argmax(side * posed @ e.contact.normal))
            jac = (kin.piece_responses[m][:, k] - kin.origin_responses[p]) @ turn[p].T + dt[p]
            grad += side * jac @ e.contact.normal
        out[i] = -grad if e.seat else grad  # a seat's distance is the depth's negative
    return out


@dataclass
class Correction:
    """What correcting one sample did.

    Attributes:
        params: (P,) the corrected parameters; ``limits`` the joint limits that go with them.
        iterations: Gauss-Newton steps taken.
        energy: E(θ) before and after, m^2 (sum of squared excesses beyond the margin).
        excess: the deepest excess beyond the allowance before and after, as a share of the diagonal.
        clear: True if no contact exceeds the margin afterwards.
        scale: the share of the stepped θ kept by the retreat towards the reference (1: none).
        seconds: wall time.
        history: E(θ) at the start and after each step taken (and the retreat), m^2.
    """

    params: np.ndarray
    limits: dict[str, tuple[float, float]] = field(default_factory=dict)
    iterations: int = 0
    energy: tuple[float, float] = (0.0, 0.0)
    excess: tuple[float, float] = (0.0, 0.0)
    clear: bool = False
    scale: float = 1.0
    seconds: float = 0.0
    history: list[float] = field(default_factory=list)


@dataclass
class Corrector:
    """Corrects the samples of one reference layout (see the module docstring).

    Attributes:
        lay: the reference layout; ``displace`` the sample family on the rows collision work reads
            (:class:`CollisionField`); ``kinematics`` its kinematics.
        validate: the sweep settings (the same as validation's).
        thickness: the pieces' minimum thickness, metres.
        config: the correction settings.
        reference: the starting-pose contacts of the reference itself (θ = 0).
        admissible: whether a θ may be taken (the family's own check, such as no flipped triangle).
        own_excess: the reference's deepest excess (metres) at its own limits of each set of joints,
            filled as retreats ask for it.
    """

    lay: Layout
    displace: Displace
    kinematics: Kinematics
    validate: ValidateConfig
    thickness: float
    config: CorrectConfig
    reference: StartDepths
    admissible: Callable[[np.ndarray], bool] = lambda theta: True
    unturn: bool = False
    own_excess: dict[tuple[str, ...], float] = field(default_factory=dict, init=False, repr=False)

    @classmethod
    def build(cls, lay: Layout, displace: Displace, params: int, validate: ValidateConfig, thickness: float,
              config: CorrectConfig | None = None, reference: StartDepths | None = None,
              admissible: Callable[[np.ndarray], bool] | None = None, unturn: bool = False) -> Corrector:
        """The corrector of ``lay``'s samples, composed with ``unturn`` (see :func:`~artiaug.compose.compose`);
        ``reference`` defaults to the starting-pose contacts of ``lay`` undeformed."""
        if reference is None:
            zero = [np.zeros_like(pp.points) for pp in lay.parts]
            reference = start_depths(piece_model(*compose(lay, zero, thickness, visuals=False),
                                                 lay.piece_link).model, validate)
        field = CollisionField.of(lay, displace, params)
        return cls(lay, field, Kinematics.of(lay, field, params), validate, thickness,
                   config or CorrectConfig(), reference, admissible or (lambda theta: True), unturn)

    def _evaluate(self, theta: np.ndarray, limits: dict[str, tuple[float, float]], target: float,
                  stop: Callable[[list[Excess]], bool] | None = None, first: frozenset[StateKey] = frozenset()
                  ) -> tuple[PieceModel, list[Excess] | None, float]:
        """The model of ``theta``, its excesses and energy; given ``stop`` (see
        :func:`~artiaug.validate.run.excesses_until`, ``first`` the states to measure first), the
        excesses are ``None`` and the energy infinite where the sweep stopped."""
        asset, pieces = compose(self.lay, self.displace(theta), self.thickness, limits=limits, visuals=False,
                                unturn=self.unturn)
        pm = piece_model(asset, pieces, self.lay.piece_link)
        margin = target * (1.0 + (AT_MARGIN if self.config.anchor else 0.0))
        found = (excesses(pm.model, self.validate, self.reference, margin=margin) if stop is None
                 else excesses_until(pm.model, self.validate, self.reference, margin, stop, first))
        if found is None:
            return pm, None, float("inf")
        return pm, found, float(sum((e.new - target) ** 2 for e in found))

    def _line_search(self, theta: np.ndarray, step: np.ndarray, energy: float, found: list[Excess],
                     limits: dict[str, tuple[float, float]], target: float, halvings: int = 6
                     ) -> tuple[np.ndarray, PieceModel, list[Excess], float] | None:
        """θ + ``step``, halved until the energy falls below ``energy`` (that of θ, whose excesses are
        ``found``) and the family admits it (its own check, dearer, last): the new θ, its model,
        excesses and energy; None if no halving does. A trial's sweep stops as soon as its energy
        reaches ``energy``, measuring first the states where θ's excesses are."""
        first = _states(found)
        for _ in range(halvings):
            trial = theta + step
            t_pm, t_found, t_energy = self._evaluate(trial, limits, target, _reaches(energy, target), first)
            if t_found is not None and t_energy < energy and self.admissible(trial):
                return trial, t_pm, t_found, t_energy
            step = step / 2
        return None

    def _probe_step(self, theta: np.ndarray, energy: float, limits: dict[str, tuple[float, float]],
                    target: float) -> np.ndarray:
        """A step (P,) down the forward-difference gradient of the energy as MuJoCo measures it, in the
        shape metric, twice as long as would clear the energy were the excesses linear in θ (the
        line search halves it), so that they cross the margin.

        Used where the contact normals mislead the Gauss-Newton direction: MuJoCo's convex solver
        does not always return the penetration direction (``benchmarks/results/gradients.json``).
        Each parameter is probed by ``probe`` x the change of it that moves the shape by one unit of
        the metric (whose mean diagonal is 1).
        """
        metric = self.kinematics.metric
        h = self.config.probe / np.sqrt(np.diag(metric))
        grad = np.array([(self._evaluate(theta + h[k] * np.eye(len(theta))[k], limits, target)[2] - energy) / h[k]
                         for k in range(len(theta))])
        direction = -np.linalg.solve(metric, grad)
        slope = float(grad @ direction)
        # E = sum of squared excesses, linear in θ along the direction: E(t) = E (1 - t/T)^2, T = 2E/-slope
        return direction * (4.0 * energy / -slope) if slope < 0 else np.zeros_like(theta)

    def correct(self, theta: np.ndarray, limits: dict[str, tuple[float, float]],
                margin: float | None = None) -> Correction:
        """Move ``theta`` (P,) until no contact of the sample with these joint ``limits`` (every limited
        joint, radians or metres) exceeds its allowance by more than the margin (``margin``, a share
        of the tolerance, else the configured one); a retreat takes the limits back towards the
        reference's with the shape."""
        start = time.perf_counter()
        diagonal = self.lay.asset.bbox_diagonal()
        target = (self.config.margin if margin is None else margin) * self.validate.tolerance * diagonal
        theta = np.asarray(theta, np.float64).copy()
        drawn = theta.copy()
        pm, found, energy = self._evaluate(theta, limits, target)
        before = (energy, max((e.new for e in found), default=0.0) / diagonal)
        history = [energy]
        steps = tries = 0
        pull = 1.0  # the share of its weight the pull towards the drawn θ keeps (see ``relax``)
        while found and steps < self.config.steps and tries < 2 * self.config.steps:
            tries += 1
            grads = depth_gradients(pm, self.lay, self.kinematics, theta, found)
            residual = np.array([e.new - self.config.aim * target for e in found])
            mu = pull * self.config.damping * max(float((grads**2).sum()) / max(grads.shape[1], 1), 1e-30)
            rhs = grads.T @ residual + (mu * self.kinematics.metric @ (theta - drawn) if self.config.anchor else 0.0)
            step = -np.linalg.solve(grads.T @ grads + mu * self.kinematics.metric, rhs)
            taken = self._line_search(theta, step, energy, found, limits, target)
            if taken is None and self.config.relax < 1 and pull > RELAX_FLOOR:
                pull = max(pull * self.config.relax, RELAX_FLOOR)
                continue
            if taken is None and self.config.probe > 0:
                taken = self._line_search(theta, self._probe_step(theta, energy, limits, target),
                                          energy, found, limits, target, halvings=8)
            if taken is None:
                break
            if taken[3] > STALL * energy:
                pull = max(pull * self.config.relax, RELAX_FLOOR)
            theta, pm, found, energy = taken
            history.append(energy)
            steps += 1
        scale = 1.0
        if found and self.config.retreat:
            own = {j.name: (j.lower, j.upper) for j in self.lay.asset.joints if j.name in limits}

            def blend(share: float) -> dict[str, tuple[float, float]]:
                return {n: (o[0] + share * (limits[n][0] - o[0]), o[1] + share * (limits[n][1] - o[1]))
                        for n, o in own.items()}

            key = tuple(sorted(own))
            if key not in self.own_excess:
                _, at_zero, _ = self._evaluate(np.zeros_like(theta), own, 0.0)
                self.own_excess[key] = max((e.new for e in at_zero), default=0.0)
            tolerance = self.validate.tolerance * diagonal
            floor = self.own_excess[key]  # the reference's own, below the tolerance
            floor = max(target, 0.5 * (floor + tolerance)) if floor < tolerance else target
            lo, hi = 0.0, 1.0  # bisection below min_share is not needed: such a share is not taken
            first = _states(found)
            for _ in range(self.config.retreat):
                if hi <= self.config.min_share:
                    break
                mid = 0.5 * (lo + hi)
                t_pm, t_found, t_energy = self._evaluate(mid * theta, blend(mid), target,
                                                         lambda state: any(e.new > floor for e in state), first)
                if t_found is not None and self.admissible(mid * theta):
                    lo = mid
                    best = (t_pm, t_found, t_energy)
                else:
                    hi = mid
            if lo >= self.config.min_share:
                pm, found, energy = best
                theta, scale, limits = lo * theta, lo, blend(lo)
                history.append(energy)
        after = (energy, max((e.new for e in found), default=0.0) / diagonal)
        return Correction(theta, dict(limits), steps, (before[0], after[0]), (before[1], after[1]), not found,
                          scale, time.perf_counter() - start, history)
