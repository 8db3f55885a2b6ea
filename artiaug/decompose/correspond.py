"""Correspondence by transfer: the pieces of a reference part, carried onto the matched part of
another object of the same kinematic group.

Both parts are normalised to their own axis-aligned bounding box in the object
frame at rest (PartNet-Mobility stores every object of a category in one shared
orientation, though not one handedness, so the best of the eight axis
reflections is applied to the other part), every surface sample of the
reference part is labelled with the piece it lies on, and every surface sample
of the other part takes the piece of its nearest reference sample. Pure
computation; arrays are float64, metres unless they are said to be normalised.
"""

from __future__ import annotations

import logging
import re
from collections import Counter
from dataclasses import dataclass

import numpy as np

from artiaug.decompose.convex import plane_equations, signed_distance_bound
from artiaug.metrics import mean_distance
from artiaug.simready import Hull

_PART_SUFFIX = re.compile(r"(-\d+)?(\.\d+)?$")


MIN_COUNTERPART = 4
"""Fewest points a counterpart must have to be fitted; :func:`transfer` tops every piece up to more, so
only a correspondence written by hand or damaged falls short, and the pair is then left out with a warning."""

log = logging.getLogger(__name__)


def too_few(target: np.ndarray, reference: str, other: str, piece: int, consequence: str) -> bool:
    """True (with a warning that names the pair, the piece, ``consequence`` and the fix) where the
    counterpart ``target`` (N, 3) of ``reference``'s piece in ``other`` has under :data:`MIN_COUNTERPART`
    points."""
    if len(target) >= MIN_COUNTERPART:
        return False
    log.warning("%s -> %s: piece %d has %d counterpart points; %s (rerun 'artiaug decompose' on this work "
                "folder)", reference, other, piece, len(target), consequence)
    return True


def part_label(visual_name: str | None) -> str | None:
    """PartNet-Mobility part name of a ``<visual name>``: ``blade-5`` and ``blade-5.2`` -> ``blade``."""
    return None if visual_name is None else _PART_SUFFIX.sub("", visual_name)


@dataclass(frozen=True)
class Box:
    """An axis-aligned box: ``centre`` (3,) and ``half`` (3,) half-extents, metres (never zero)."""

    centre: np.ndarray
    half: np.ndarray

    @classmethod
    def around(cls, points: np.ndarray, floor: float = 1e-3) -> Box:
        """Bounding box of (N, 3) ``points``; a half-extent below ``floor`` x the largest is raised to it."""
        lo, hi = points.min(0), points.max(0)
        half = (hi - lo) / 2
        return cls((lo + hi) / 2, np.maximum(half, max(floor * float(half.max()), 1e-12)))

    def normalise(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) metres -> (N, 3) in [-1, 1]^3 for points inside the box."""
        return (points - self.centre) / self.half


@dataclass(frozen=True)
class Transfer:
    """Where the pieces of a reference part land on another object's part.

    Attributes:
        indices: for each reference piece, (n_m,) int64 indices into the other
            part's surface samples; never empty (see ``primary``).
        primary: (M,) int64 number of samples for which piece m is the best
            piece; a piece with fewer than ``min_points`` is topped up with the
            samples nearest to it, and flagged.
        min_points: the top-up size.
    """

    indices: list[np.ndarray]
    primary: np.ndarray
    min_points: int

    @property
    def flagged(self) -> list[int]:
        """Pieces whose counterpart had to be topped up (empty or tiny)."""
        return [m for m, n in enumerate(self.primary) if n < self.min_points]


def own_piece(points: np.ndarray, pieces: list[Hull]) -> np.ndarray:
    """(N,) index of the piece whose surface each (N, 3) point of the part's surface lies on.

    The piece with the smallest absolute signed distance bound: a point on a cut
    between two overlapping pieces goes to the one whose boundary it is on.
    """
    scores = np.stack([signed_distance_bound(points, plane_equations(p)) for p in pieces], axis=1)
    return np.abs(scores).argmin(axis=1)


MIRRORS = np.array([[sx, sy, sz] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)], dtype=np.float64)


def best_mirror(reference: np.ndarray, target: np.ndarray, prefer_identity: float = 0.1,
                limit: int = 1024) -> np.ndarray:
    """(3,) axis signs that best overlay normalised ``target`` on normalised ``reference`` points.

    Objects of one category share an orientation but not a handedness: one pair
    of scissors moves its left blade, another its right one. Of the eight axis
    reflections the one with the lowest Chamfer distance wins; the identity is
    kept unless a reflection is better by more than ``prefer_identity`` (a share).
    """
    rng = np.random.default_rng(0)
    a = reference[rng.permutation(len(reference))[:limit]]
    b = target[rng.permutation(len(target))[:limit]]
    costs = np.array([mean_distance(a, b * m) for m in MIRRORS])
    best = int(costs.argmin())
    return MIRRORS[best] if costs[best] < (1 - prefer_identity) * costs[0] else MIRRORS[0]


def best_pose(reference: np.ndarray, candidates: list[np.ndarray], rest: int, mirror: np.ndarray,
              prefer_rest: float = 0.1, limit: int = 512) -> int:
    """Index of the candidate pose of a part that best overlays the reference's part at rest.

    PartNet-Mobility stores each object at its own rest angle: one bucket's handle
    up, another's folded down the side; one laptop shut, another open. Comparing
    shapes across such objects compares poses, and a deformation fitted across
    them learns to turn the part. So the other object's part is compared in the
    state closest to the reference's rest.

    Args:
        reference: (R, 3) samples of the reference's part at rest, normalised by the box of
            its object's root part (which no joint moves).
        candidates: per joint value tried, (N, 3) samples of the other object's part posed,
            normalised by the box of the other's root part.
        rest: the index of the candidate at the stored pose (0), kept unless another is better
            by more than ``prefer_rest`` (a share of its overlay distance).
        mirror: (3,) axis signs that overlay the other object's root part on the reference's
            (:func:`best_mirror`), applied to every candidate.
    """
    rng = np.random.default_rng(0)
    a = reference[rng.permutation(len(reference))[:limit]]
    costs = [mean_distance(a, points[rng.permutation(len(points))[:limit]] * mirror) for points in candidates]
    best = int(np.argmin(costs))
    return best if costs[best] < (1 - prefer_rest) * costs[rest] else rest


def refine_affine(reference: np.ndarray, target: np.ndarray, rounds: int = 8, damping: float = 0.01,
                  limit: int = 1024) -> np.ndarray:
    """(N, 3) ``target`` moved by the affine map that best overlays it on ``reference`` (ICP).

    Both point sets are normalised; each round matches nearest neighbours both
    ways and solves the least-squares affine map, pulled towards the identity
    by ``damping`` so that it cannot fold or collapse the part.
    """
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    a = reference[rng.permutation(len(reference))[:limit]]
    b = target[rng.permutation(len(target))[:limit]]
    ref_tree = cKDTree(a)
    transform = np.eye(4)
    for _ in range(rounds):
        moved = b @ transform[:3, :3].T + transform[:3, 3]
        to_ref = ref_tree.query(moved)[1]
        from_ref = cKDTree(moved).query(a)[1]
        src = np.concatenate([b, b[from_ref]])
        dst = np.concatenate([a[to_ref], a])
        x = np.concatenate([src, np.ones((len(src), 1))], axis=1)  # (P, 4)
        lam = damping * len(src)
        prior = np.eye(4)[:, :3]  # identity map as the prior for the (4, 3) solution
        solution = np.linalg.solve(x.T @ x + lam * np.eye(4), x.T @ dst + lam * prior)
        transform = np.eye(4)
        transform[:3, :3] = solution[:3].T
        transform[:3, 3] = solution[3]
    return target @ transform[:3, :3].T + transform[:3, 3]


def transfer(reference: np.ndarray, reference_piece: np.ndarray, pieces: int, target: np.ndarray,
             min_points: int = 16, anchors: list[np.ndarray] | None = None) -> Transfer:
    """Carry the pieces of a part onto another part, through their normalised surface samples.

    Args:
        reference: (R, 3) normalised surface samples of the reference part.
        reference_piece: (R,) piece of each reference sample (see :func:`own_piece`).
        pieces: number of pieces M of the reference part.
        target: (N, 3) normalised (and mirrored) surface samples of the other part.
        min_points: smallest counterpart before it is topped up.
        anchors: per piece, (V_m, 3) normalised points that stand for it where no reference
            sample lies on it (its hull's vertices: a piece buried inside another part has no
            outer surface).

    Each target sample goes to the piece of its nearest reference sample; a
    piece left with fewer than ``min(min_points, N)`` samples gets the target
    samples nearest to its own reference samples (or its anchors), so no
    counterpart is empty while the target is not.
    """
    from scipy.spatial import cKDTree

    nearest = cKDTree(reference).query(target)[1]
    best = reference_piece[nearest]
    primary = np.bincount(best, minlength=pieces).astype(np.int64)
    top_up = min(min_points, len(target))
    indices = []
    for m in range(pieces):
        own = np.flatnonzero(best == m)
        if len(own) < top_up:
            mine = reference[reference_piece == m]
            if not len(mine) and anchors is not None:
                mine = anchors[m]
            if len(mine):
                near = np.argsort(cKDTree(mine).query(target)[0])[:top_up]
                own = np.union1d(own, near)
        indices.append(own.astype(np.int64))
    return Transfer(indices, primary, min_points)


def majority(labels: np.ndarray, members: np.ndarray) -> str | None:
    """Most common non-empty label among ``labels[members]`` (``None`` if there is none)."""
    counts = Counter(str(labels[i]) for i in members if labels[i])
    return counts.most_common(1)[0][0] if counts else None
