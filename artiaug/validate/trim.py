"""Joint limits trimmed to where contact begins, for assets whose own geometry collides within their range.

Where the data itself collides (a laptop lid closing a little through its base,
a refrigerator door swinging into its neighbour at the end of its range), no
change of shape is asked for: the range is cut back to where contact begins,
and the asset records how much it gave up.
"""

from __future__ import annotations

from artiaug.asset import Asset
from artiaug.simready import Hull
from artiaug.validate.memory import piece_model
from artiaug.validate.report import ValidateConfig
from artiaug.validate.run import StartDepths, contact_free_limits

Limits = dict[str, tuple[float, float]]
"""Joint name -> (lower, upper), radians or metres."""


def trim_limits(asset: Asset, pieces: list[Hull], piece_link: list[str], config: ValidateConfig,
                reference: StartDepths | None = None, keep: Limits | None = None, rounds: int = 3) -> Limits:
    """The joints of ``asset`` (with collision ``pieces`` in the object frame at rest, each on the link
    named in ``piece_link``) whose ranges must be trimmed, with their new limits.

    Each round trims every failing joint to where contact begins (see
    :func:`~artiaug.validate.run.contact_free_limits`); rounds repeat while the narrower
    sweep finds more (a finer grid, other contexts). ``keep`` (joint -> range) is never
    trimmed into: contact there is the shape's to correct, not the range's.
    """
    limits: Limits = {}
    for _ in range(rounds):
        current = asset.with_limits(limits)
        found = contact_free_limits(piece_model(current, pieces, piece_link).model, config, reference)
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
