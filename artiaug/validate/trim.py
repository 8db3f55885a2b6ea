"""Joint limits trimmed to where contact begins, for assets whose own geometry collides within their range.

Where the data itself collides (a laptop lid closing a little through its base,
a refrigerator door swinging into its neighbour at the end of its range), no
change of shape is asked for: the range is cut back to where contact begins,
and the asset records how much it gave up. A part that rests at its stop deeper
in its neighbour than the reference's does (a handle folded down into the
bucket's wall) settles: its rest pose, and the limit with it, moves into the
range to where that contact ends (:func:`settle`).
"""

from __future__ import annotations

from artiaug.asset import Asset
from artiaug.simready import Hull, reposed
from artiaug.validate.memory import piece_model
from artiaug.validate.report import ValidateConfig
from artiaug.validate.run import StartDepths, contact_free_limits, excesses, model_diagonal

Limits = dict[str, tuple[float, float]]
"""Joint name -> (lower, upper), radians or metres."""


def trim_limits(asset: Asset, pieces: list[Hull], piece_link: list[str], config: ValidateConfig,
                reference: StartDepths | None = None, keep: Limits | None = None, rounds: int = 3,
                share: float = 1.0) -> Limits:
    """The joints of ``asset`` (with collision ``pieces`` in the object frame at rest, each on the link
    named in ``piece_link``) whose ranges must be trimmed, with their new limits.

    Each round trims every failing joint to where contact begins, beyond ``share`` of the tolerance
    (see :func:`~artiaug.validate.run.contact_free_limits`); rounds repeat while the narrower
    sweep finds more (a finer grid, other contexts). ``keep`` (joint -> range) is never
    trimmed into: contact there is the shape's to correct, not the range's.
    """
    limits: Limits = {}
    for _ in range(rounds):
        current = asset.with_limits(limits)
        found = contact_free_limits(piece_model(current, pieces, piece_link).model, config, reference, share)
        changed = {}
        for name, (lo, hi) in found.items():
            j = current.joint(name)
            if keep and name in keep:
                lo, hi = max(j.lower, min(lo, keep[name][0])), min(j.upper, max(hi, keep[name][1]))
            if (lo, hi) != (j.lower, j.upper):
                changed[name] = (lo, hi)
        if not changed:
            break
        limits.update(changed)
    return limits


def trim_record(before: Asset, after: Asset) -> dict[str, dict]:
    """Joint -> its limits in ``before`` and ``after`` and the share of the range given up, for every
    joint whose limits differ."""
    out = {}
    for j in after.joints:
        old = before.joint(j.name)
        if (j.lower, j.upper) == (old.lower, old.upper):
            continue
        width = old.upper - old.lower
        out[j.name] = {"limits": [old.lower, old.upper], "trimmed": [j.lower, j.upper],
                       "given_up": float(1 - (j.upper - j.lower) / width) if width > 0 else 0.0}
    return out


AT_STOP = 0.01
"""A joint rests at its stop when its rest (0) is within this share of its range of a limit."""


def _reposed(asset: Asset, pieces: list[Hull], piece_link: list[str], name: str, value: float
             ) -> tuple[Asset, list[Hull]]:
    """``asset`` and its ``pieces`` with the rest of joint ``name`` moved to ``value``, the limit it
    rested at moved to the new rest (see :meth:`Asset.reposed`)."""
    out, moved = reposed(asset, pieces, piece_link, name, value)
    j = out.joint(name)
    limits = (0.0, j.upper) if value > 0 else (j.lower, 0.0)
    return out.with_limits({name: limits}), moved


def settle(asset: Asset, pieces: list[Hull], piece_link: list[str], config: ValidateConfig,
           reference: StartDepths, most: float = 0.1, steps: int = 10) -> tuple[Asset, list[Hull], dict[str, float]]:
    """Joints resting at their stop whose starting poses are deeper in contact than the reference's
    (the ``rest`` check), settled: the rest moved into the range, by ``most`` of it at most in
    ``steps`` steps, to the first value where no starting pose of a sweep exceeds the reference's
    depth by more than half the tolerance, and the limit it rested at with it.

    Returns the asset, its pieces (object frame at rest, moved with their links) and joint ->
    the value its rest moved to (radians or metres), for the joints settled.
    """
    import mujoco

    settled: dict[str, float] = {}

    def failing(current: Asset, hulls: list[Hull]) -> set[str]:
        pm = piece_model(current, hulls, piece_link)
        data = mujoco.MjData(pm.model)
        mujoco.mj_kinematics(pm.model, data)
        margin = 0.5 * config.tolerance * model_diagonal(pm.model, data)  # as validation measures it
        bodies = set()
        for e in excesses(pm.model, config, reference, margin, sweeps=False):
            bodies.update(pm.model.body(int(pm.model.geom_bodyid[g])).name for g in e.contact.geoms)
        return bodies

    bodies = failing(asset, pieces)
    for joint in [j for j in asset.joints if j.limited and j.upper > j.lower]:
        if not bodies:
            break
        width = joint.upper - joint.lower
        if not bodies & set(asset.subtree(joint.child)):
            continue
        if abs(joint.lower) <= AT_STOP * width:
            sense = 1.0
        elif abs(joint.upper) <= AT_STOP * width:
            sense = -1.0
        else:
            continue
        for k in range(1, steps + 1):
            trial, hulls = _reposed(asset, pieces, piece_link, joint.name, sense * k * most * width / steps)
            left = failing(trial, hulls)
            if not left & set(asset.subtree(joint.child)):
                asset, pieces, bodies = trial, hulls, left
                settled[joint.name] = sense * k * most * width / steps
                break
    return asset, pieces, settled
