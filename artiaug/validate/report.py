"""Validation settings and results (plain dataclasses, JSON-ready through :func:`dataclasses.asdict`)."""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass, field
from typing import Literal, get_args

from artiaug.asset import Joint
from artiaug.errors import ValidationError, check_number

Contacts = Literal["geoms", "bodies"]
"""How penetration is measured: every pair of collision meshes, or the deepest contact per body pair."""

Others = Literal["limits", "rest"]
"""Where the other joints sit while one joint sweeps: at rest and at their limits (and states), or at rest only."""


@dataclass(frozen=True)
class ValidateConfig:
    """Settings of :func:`~artiaug.validate.validate_asset`.

    Attributes:
        steps: joint values per sweep, limits included (a continuous joint sweeps one turn).
        tolerance: new penetration allowed, as a fraction of the object's bounding-box diagonal.
        dynamics_steps: ``mj_step`` calls of the driven dynamics check.
        pybullet: also load the asset in PyBullet (DIRECT mode).
        sapien: also load the asset in SAPIEN 3 (CPU physics, no renderer; an optional dependency).
        genesis: also load the asset in Genesis (its CPU backend, or a GPU; an optional dependency).
        contacts: ``geoms`` measures every pair of collision meshes against its own
            rest state (pieces that were not touching at rest count from zero);
            ``bodies`` only the deepest contact of each body pair, a looser check
            under which a new contact shallower than an old one goes unseen.
        states: extra states of the other joints while one sweeps, as fractions of
            their range (0 lower, 1 upper), each joint alone and all together; the
            limits themselves are always checked.
        others: ``limits`` sweeps each joint with the other joints at rest, then each alone at
            each of its limits (and ``states``), then all together, so a contact that only a
            combination of states makes (an eyeglasses' two legs both folded) fails, and
            trimming gives up range on one of its joints; ``rest`` sweeps each joint with the
            others at rest only, so such a contact is left out, and every range is kept.
        neighbours: with ``others`` ``limits``, the other joints set alone at their limits while one
            sweeps are the ``neighbours`` whose moving parts lie nearest the swept one's at rest (all of
            them where there are no more), so the sweeps' cost grows with the joints, not their square.
            The far joints are still set, all together, at each limit.
        seat: with a reference, the seat check fails a sample in which two bodies that touch at rest
            in the reference are farther apart than the tolerance at rest: a part lifted off what it
            rests on (a handle out of its ears) has nothing to penetrate, so no other check sees it.
        rest_limit: without a reference, the rest check fails a body pair penetrating deeper
            than this share of the diagonal at rest (the 61 shared originals reach 2.9%, as
            hinge barrels sit in their knuckles; a part buried in another goes deeper).
    """

    steps: int = 64
    tolerance: float = 0.01
    dynamics_steps: int = 300
    pybullet: bool = True
    sapien: bool = False
    genesis: bool = False
    contacts: Contacts = "geoms"
    states: tuple[float, ...] = ()
    others: Others = "limits"
    neighbours: int = 8
    seat: bool = True
    rest_limit: float = 0.05

    def __post_init__(self) -> None:
        check_number(self.steps, "steps", at_least=2)  # both limits, at least
        check_number(self.tolerance, "tolerance", above=0.0)
        check_number(self.dynamics_steps, "dynamics_steps", at_least=1)
        check_number(self.rest_limit, "rest_limit", above=0.0)
        check_number(self.neighbours, "neighbours", at_least=0)
        if any(not 0.0 <= s <= 1.0 for s in self.states):
            raise ValidationError(f"articulation states {list(self.states)} are not fractions of the range",
                                  element="states", fix="use values between 0 (lower limit) and 1 (upper limit)")
        if self.contacts not in get_args(Contacts):
            raise ValidationError(f"unknown contact measure '{self.contacts}'", element="--contacts",
                                  fix="use geoms or bodies")
        if self.others not in get_args(Others):
            raise ValidationError(f"unknown state of the other joints '{self.others}'", element="[validate] others",
                                  fix="use limits or rest")
        if self.sapien and importlib.util.find_spec("sapien") is None:
            raise ValidationError("SAPIEN is not installed", element="--sapien",
                                  fix="pip install 'artiaug[sapien]', or validate without --sapien")
        if self.genesis and importlib.util.find_spec("genesis") is None:
            raise ValidationError("Genesis is not installed", element="--genesis",
                                  fix="pip install 'artiaug[genesis]', or validate without --genesis")


def limit_mismatch(joint: Joint, lower: float, upper: float, tolerance: float) -> str | None:
    """How the limits a simulator loaded for a limited ``joint`` differ from the file's, or ``None``."""
    if abs(joint.lower - lower) <= tolerance and abs(joint.upper - upper) <= tolerance:
        return None
    return f"joint '{joint.name}' limits [{lower:.4g}, {upper:.4g}], file [{joint.lower:.4g}, {joint.upper:.4g}]"


@dataclass
class Penetration:
    """The deepest new penetration found for one body pair.

    Attributes:
        body_a, body_b: MuJoCo body names (links fused by fixed joints take their parent's name).
        depth: metres beyond the depth this pair already has in the sweep's rest state.
        fraction: ``depth`` over the object's bounding-box diagonal.
        joint: the swept joint; ``value`` its value (radians or metres).
        context: the other joints' state, e.g. ``rest`` or ``joint_1=upper``.
    """

    body_a: str
    body_b: str
    depth: float
    fraction: float
    joint: str
    value: float
    context: str


@dataclass
class Check:
    """One check of one asset: ``name`` (load_mujoco, sweep, rest, dynamics, load_mjcf, load_pybullet, load_sapien,
    load_genesis), outcome,
    details."""

    name: str
    passed: bool
    detail: str = ""


@dataclass
class AssetReport:
    """Everything validation found about one asset folder.

    Attributes:
        rest_contacts: body pairs already penetrating at rest, with their depth as a
            fraction of the diagonal (allowed to stay, reported so a self-penetrating
            original is visible).
        worst: the deepest new penetration over all sweeps, passing or not.
        failures: every pair whose new penetration exceeds the tolerance (worst per pair).
        start_failures: with a reference, every body pair whose contact in a sweep's starting
            pose is deeper than the reference's same contact by more than the tolerance
            (``depth`` is the excess over the reference's).
        seats: with a reference, every body pair in contact in the reference's rest pose -> how far
            apart the two bodies are at rest here, as a share of the diagonal (0: still touching; at
            most :data:`~artiaug.validate.run.SEAT_REACH`), a part lifted off what it rests on.
        apd: average penetration depth: over every sweep state (each joint, context and
            step), the deepest contact beyond its allowance (0 where none), averaged, as a
            share of the diagonal (the paper's APD, which it quotes x 10^2).
    """

    path: str
    passed: bool = False
    checks: list[Check] = field(default_factory=list)
    diagonal: float = 0.0
    rest_contacts: dict[str, float] = field(default_factory=dict)
    worst: Penetration | None = None
    failures: list[Penetration] = field(default_factory=list)
    start_failures: list[Penetration] = field(default_factory=list)
    seats: dict[str, float] = field(default_factory=dict)
    apd: float = 0.0
    warnings: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def check(self, name: str) -> Check | None:
        return next((c for c in self.checks if c.name == name), None)

    def summary(self) -> str:
        """One line: which checks failed, and the worst failing pair."""
        failed = [c for c in self.checks if not c.passed]
        if not failed:
            return "ok"
        return "; ".join(f"{c.name}: {c.detail}" for c in failed)
