"""Per-category settings: ``pipelines/<category>.toml`` over defaults, resolved once per run.

A file may hold any of these tables (every key optional)::

    [augment]    shots, per_shape, seed, blend, hinge, axis_span, unturn, wire, plate, min_quality, max_redraws,
                 sheet, attempts, trim, min_kept, trim_margin, form
    [correct]    any field of CorrectConfig (enabled, steps, margin, aim, ...)
    [decompose]  any field of DecomposeConfig: CoACD's arguments by CoACD's names (threshold,
                 max_convex_hull, preprocess_resolution, ...), and any other of them in a
                 [decompose.coacd] table (preprocess_mode, decimate, ...), passed through
    [train]      epochs, max_pairs, lr, freeze_encoder, physics
    [sync]       any field of SyncConfig (code_dim, components, covariance_reg, spread, ...)
    [validate]   steps, tolerance, contacts, states (fractions of each other joint's range
                 at which it sits while one joint sweeps, besides its limits), others
                 ("limits" or "rest": where the other joints sit while one sweeps), neighbours
                 (how many of the nearest other joints sit alone at their limits), pybullet,
                 sapien (every sample also loaded in SAPIEN 3; needs ``artiaug[sapien]``)

A category with no file runs on the defaults; the articulation states then
come from the joints' limits alone. The resolved settings are written beside
the samples so a run can be repeated.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal

from artiaug.correct import CorrectConfig
from artiaug.decompose.convex import DecomposeConfig
from artiaug.errors import ArtiaugError, check_number, check_seed
from artiaug.synchronize import SyncConfig
from artiaug.validate import ValidateConfig

Mode = Literal["synchronized", "independent", "scaling"]
"""How samples are drawn: global codes through the synchronized maps, each piece its own code, or
random per-link scaling (the baseline)."""


@dataclass(frozen=True)
class TrainSettings:
    """Fine-tuning: epochs, most (piece, counterpart) pairs, Adam learning rate, whether the encoder stays fixed,
    and ``physics``, the weight of the physics term L_phy (0: off; see :mod:`artiaug.physics`).

    ``artiaug train`` fine-tunes with the same defaults (:data:`artiaug.stages.train.FINE_TUNE` is built from them).
    """

    epochs: int = 8
    max_pairs: int = 200
    lr: float = 1e-3
    freeze_encoder: bool = True
    physics: float = 0.0

    def __post_init__(self) -> None:
        check_number(self.epochs, "epochs", at_least=1)
        check_number(self.max_pairs, "max_pairs", at_least=1)
        check_number(self.lr, "lr", above=0.0)
        check_number(self.physics, "physics", at_least=0.0)


@dataclass(frozen=True)
class Settings:
    """Everything one ``augment`` run depends on.

    Attributes:
        category: the category.
        shots: training objects (the first ``shots`` of the largest kinematic group, by id).
        per_shape: samples drawn per training object.
        seed: every random choice of training, synchronization and sampling.
        blend: width of the blend between the fields of neighbouring pieces, as a
            fraction of the part's bounding-box diagonal.
        hinge: radius of the region around each revolute joint where the child part follows its
            parent's field (so a handle's ends stay fitted in their ears), as a fraction of the
            object's diagonal; 0 turns it off.
        axis_span: a revolute child whose visuals span at least this share of their diagonal along
            its axis (a handle between its ears, a lid along its hinge) has its sample's axis run
            through the two points where the parent's field takes the ends of that span, so it
            stays seated at both ends; 0 keeps every axis's direction.
        unturn: a revolute child that a sample's deformation turns about its hinge (the blade of an
            open pair of scissors carried towards a shut pair's) is turned back, so the sample stores
            it at its reference's rest angle relative to its parent, where its limits apply.
        wire: a wire-like moving part (a bucket's wire handle: :func:`artiaug.compose.wire_like`)
            moves by the affine map nearest what its pieces' field gives it, its ends blended into
            the field of the ears they sit in (``hinge``), so it keeps its form instead of waving or
            kinking where its many small pieces meet; and a draw whose wire's size against its parent
            or aspect (arch height over width) falls outside the range of the reference's and its
            reconstructions of the shots, widened by 10% (:class:`artiaug.fidelity.WireRange`), is
            drawn again.
        plate: a plate-like part (thin along one axis: a laptop's lid and base, a door, a scissor leg:
            :func:`artiaug.compose.plate_normal`) moves across its plane by the affine function of
            position nearest what its pieces' field gives it, so it stays flat (it may tilt and thicken)
            instead of bowing or denting; in its plane it keeps the field's change of shape.
        min_quality: triangles of the visual meshes and pieces whose quality (twice the area
            over the squared longest edge; 0.87 equilateral) exceeds this must not flip.
        max_redraws: new codes drawn for one sample while it would flip such a triangle (or put a
            wire out of proportion, see ``wire``).
        sheet: samples shown on each reference's contact sheet.
        attempts: attempts per reference at most, as a multiple of ``per_shape``: a sample that
            still fails after correction is kept under ``rejected/`` and a new code is drawn.
        trim: joint ranges of a sample that reach past its reference's and meet contact there
            are trimmed to where contact begins, and so, after correction, are any ranges of a
            sample still failing, if every trimmed joint keeps at least ``min_kept`` of its
            reference's range (recorded in the sample's ``meta.json``).
        min_kept: see ``trim``.
        trim_margin: a trim counts contact as begun at the correction's margin (its share of the
            validation tolerance), not at the tolerance itself: a trimmed range then passes with the
            same room to spare as a corrected shape, and a reference whose own range is trimmed
            (where the data itself collides) hands its samples that room, instead of ranges that
            end where the reference is a hair within the tolerance and most samples a hair beyond.
        form: reject a sample whose moving part is more distorted, or farther from its joint, than
            every reconstruction of the shots from its reference (:class:`artiaug.fidelity.FormLimits`);
            random scaling, which has no reconstructions, is not held to it. Off by default: on
            near-flat parts (laptop lids) the shots' reconstructions are so nearly affine that it
            rejects shapes no one would (see docs/experiments.md).
        damping_time: seconds in which each joint's damping slows what it carries to 1/e of its speed
            (:attr:`artiaug.simready.SimReadyConfig.damping_time`); 0 for none.
        mjcf: also write each sample (and each reference's export) as MJCF, ``model.xml`` beside its
            URDF (:mod:`artiaug.io.mjcf`); ``--format urdf,mjcf``.
        animations: samples per reference, the first ones, that get a sweep animation (an animated
            GIF of every movable joint going through its range) beside the reference's own; 0 for none.
        source: the settings file read, ``None`` for defaults.
    """

    category: str
    shots: int = 5
    per_shape: int = 40
    seed: int = 0
    blend: float = 0.1
    hinge: float = 0.02
    axis_span: float = 0.25
    unturn: bool = True
    wire: bool = True
    plate: bool = True
    min_quality: float = 0.05
    max_redraws: int = 10
    sheet: int = 15
    attempts: int = 4
    trim: bool = True
    min_kept: float = 0.5
    trim_margin: bool = True
    form: bool = False
    damping_time: float = 1.0
    mjcf: bool = False
    animations: int = 3
    decompose: DecomposeConfig = field(default_factory=DecomposeConfig)
    train: TrainSettings = field(default_factory=TrainSettings)
    sync: SyncConfig = field(default_factory=SyncConfig)
    validate: ValidateConfig = field(default_factory=ValidateConfig)
    correct: CorrectConfig = field(default_factory=CorrectConfig)
    source: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def trim_share(self) -> float:
        """The share of the validation tolerance beyond which a trim counts contact as begun (see
        ``trim_margin``), whether correction is on or not, so that a sample drawn with correction off
        starts from the same reference as one drawn with it."""
        return self.correct.margin if self.trim_margin else 1.0


def pipelines_dir() -> Path | None:
    """The folder of category files: inside the installed package, or the repository's pipelines/."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "pipelines", here.parent / "pipelines"):
        if candidate.is_dir():
            return candidate
    return None


def _typed(default: Any, value: Any, key: str, path: Path, table: str) -> Any:
    """``value`` as the type of ``default`` (an int where a float is expected, a list for a tuple)."""
    def bad() -> ArtiaugError:
        kind = "finite float" if isinstance(default, float) else type(default).__name__
        return ArtiaugError(f"'{key}' = {value!r} is not a {kind}", path=path,
                            element=f"[{table}]", fix=f"write it like the default, {default!r}")

    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise bad()
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise bad()
        return float(value)
    if isinstance(default, int) or default is None:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad()
        return value
    if isinstance(default, tuple):
        if not isinstance(value, list) or not all(isinstance(v, int | float) and math.isfinite(v) for v in value):
            raise bad()
        return tuple(float(v) for v in value)
    if not isinstance(value, type(default)):
        raise bad()
    return value


def _values(defaults: Any, values: dict[str, Any], path: Path, name: str) -> dict[str, Any]:
    """The ``[name]`` table's ``values``, each checked against the field of that name in the
    dataclass instance ``defaults`` and given its type."""
    known = {f.name for f in fields(defaults)}
    for key in values:
        if key not in known:
            raise ArtiaugError(f"unknown setting '{key}'", path=path, element=f"[{name}]",
                               fix=f"use one of {', '.join(sorted(known))}")
    return {key: _typed(getattr(defaults, key), value, key, path, name) for key, value in values.items()}


TABLES = {"decompose": DecomposeConfig, "train": TrainSettings, "sync": SyncConfig, "validate": ValidateConfig,
          "correct": CorrectConfig}
"""The settings file's tables besides ``[augment]``, each the dataclass it fills."""


def with_setting(settings: Settings, key: str, text: str, element: str = "--grid") -> Settings:
    """``settings`` with one setting changed: ``key`` an ``[augment]`` field (``blend``) or ``table.field``
    (``sync.spread``), ``text`` its value written as in a settings file (``3``, ``1e-5``, ``true``),
    checked and typed as the file's would be."""
    table, _, name = key.rpartition(".")
    if table and table not in TABLES:
        raise ArtiaugError(f"unknown table '{table}' in '{key}'", element=element,
                           fix=f"use augment fields or {', '.join(TABLES)}")
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        raise ArtiaugError(f"'{key}' = {text!r} is not a value", element=element,
                           fix="write a number or true/false") from None
    where = Path(element)
    if not table:
        if name in ("category", "source", *TABLES):
            raise ArtiaugError(f"'{name}' cannot be set here", element=element, fix="use another setting")
        return replace(settings, **_values(settings, {name: value}, where, "augment"))
    section = getattr(settings, table)
    typed = _values(section, {name: value}, where, table)
    try:
        return replace(settings, **{table: replace(section, **typed)})
    except ArtiaugError as exc:  # a config's own check of its values
        raise ArtiaugError(str(exc), element=element, fix="see the settings in the README") from exc


def load_settings(category: str, path: Path | None = None, **overrides: Any) -> Settings:
    """Settings of ``category``: ``path`` (or ``pipelines/<category>.toml`` when it exists) over defaults,
    then ``overrides`` (augment-level fields given on the command line; ``None`` values ignored)."""
    if path is None:
        folder = pipelines_dir()
        found = [p for p in folder.glob("*.toml") if p.stem.lower() == category.lower()] if folder else []
        path = found[0] if found else None
    settings = Settings(category=category)
    if path is not None:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise ArtiaugError(f"cannot read settings ({exc.strerror or exc})", path=path,
                               fix="check the path") from exc
        except tomllib.TOMLDecodeError as exc:
            raise ArtiaugError(f"not valid TOML ({exc})", path=path, fix="fix the syntax") from exc
        for key in data:
            if key not in (*TABLES, "augment"):
                raise ArtiaugError(f"unknown table [{key}]", path=path, element=f"[{key}]",
                                   fix=f"use {', '.join(['augment', *TABLES])}")
        change: dict[str, Any] = {"source": str(path)}
        for key, cls in TABLES.items():
            if key in data:
                values = _values(cls(), data[key], path, key)
                try:
                    change[key] = cls(**values)
                except ArtiaugError as exc:  # a config's own check of its values
                    raise ArtiaugError(str(exc), path=path, element=f"[{key}]",
                                       fix="see the settings in the README") from exc
        top = data.get("augment", {})
        for key in top:
            if key in ("category", "source", *TABLES):
                raise ArtiaugError(f"'{key}' cannot be set here", path=path, element="[augment]",
                                   fix="set it on the command line or in its own table")
        change.update(_values(settings, top, path, "augment"))
        settings = replace(settings, **change)
    settings = replace(settings, **{k: v for k, v in overrides.items() if v is not None})
    if settings.attempts < 1 or not 0.0 < settings.min_kept <= 1.0:
        raise ArtiaugError(f"attempts {settings.attempts}, min_kept {settings.min_kept}", element="[augment]",
                           fix="use at least 1 attempt per sample and a min_kept in (0, 1]")
    check_number(settings.animations, "animations", at_least=0)
    check_number(settings.damping_time, "damping_time", at_least=0.0)
    if settings.shots < 2 or settings.per_shape < 1:
        raise ArtiaugError(f"shots {settings.shots}, per_shape {settings.per_shape}", element="--shots/--per-shape",
                           fix="use at least 2 shots and 1 sample per shape")
    check_seed(settings.seed)
    return settings
