"""The procedural transfer corpus: convex part-like pieces and the deformations real parts show.

Each pair is a convex source piece and a target point set: the same kind of
shape with other proportions (a slab gets thicker, a strip longer, a bar
tapers or bends, a box rounds its corners, a disc widens, a ring segment opens),
placed a little elsewhere. All random choices come from the generator passed in.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from artiaug.decompose.convex import sample_surface
from artiaug.simready import Hull, convex_hull

Shape = Callable[[np.random.Generator, dict], np.ndarray]


def _box(rng: np.random.Generator, p: dict) -> np.ndarray:
    return _corners() * p["size"]


def _corners() -> np.ndarray:
    return np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])


def _rounded_box(rng: np.random.Generator, p: dict) -> np.ndarray:
    sphere = rng.normal(size=(400, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    r = p["round"] * p["size"].min()
    inner = _corners() * np.maximum(p["size"] - 2 * r, 1e-3)
    return (inner[:, None, :] + r * sphere[None]).reshape(-1, 3)


def _cylinder(rng: np.random.Generator, p: dict) -> np.ndarray:
    angle = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    ring = np.column_stack([np.cos(angle), np.sin(angle)])
    top = np.column_stack([ring * p["size"][:2] / 2, np.full(48, p["size"][2] / 2)])
    bottom = np.column_stack([ring * p["size"][:2] / 2 * p["taper"], np.full(48, -p["size"][2] / 2)])
    return np.concatenate([top, bottom])


def _tapered_bar(rng: np.random.Generator, p: dict) -> np.ndarray:
    c = _corners() * p["size"]
    c[c[:, 0] > 0, 1:] *= p["taper"]
    return c


def _ring_segment(rng: np.random.Generator, p: dict) -> np.ndarray:
    angle = np.linspace(0, p["arc"], 24)
    radius = p["size"][0] / 2
    tube = p["size"][2] / 2
    points = []
    for r in (radius - tube, radius + tube):
        for z in (-tube, tube):
            points.append(np.column_stack([r * np.cos(angle), r * np.sin(angle), np.full_like(angle, z)]))
    return np.concatenate(points)


SHAPES: dict[str, Shape] = {"box": _box, "rounded_box": _rounded_box, "cylinder": _cylinder,
                            "tapered_bar": _tapered_bar, "ring_segment": _ring_segment}


def _params(kind: str, rng: np.random.Generator) -> dict:
    """Proportions of a part-like piece: slabs, strips, bars, blocks."""
    profile = rng.choice(["slab", "strip", "bar", "block"])
    long, mid, thin = {"slab": (1.0, rng.uniform(0.4, 1.0), rng.uniform(0.02, 0.1)),
                       "strip": (1.0, rng.uniform(0.1, 0.3), rng.uniform(0.02, 0.1)),
                       "bar": (1.0, rng.uniform(0.05, 0.2), rng.uniform(0.05, 0.2)),
                       "block": (1.0, rng.uniform(0.5, 1.0), rng.uniform(0.3, 1.0))}[profile]
    size = np.array([long, mid, thin]) * rng.uniform(0.05, 0.5)
    return {"size": size, "round": rng.uniform(0.1, 0.45), "taper": rng.uniform(0.5, 1.0),
            "arc": rng.uniform(0.5, 2.0)}


def _vary(p: dict, rng: np.random.Generator) -> dict:
    """The same piece with other proportions: per-axis growth, taper, rounding and arc changes."""
    q = dict(p)
    q["size"] = p["size"] * np.exp(rng.normal(0, 0.25, 3))
    q["taper"] = float(np.clip(p["taper"] * np.exp(rng.normal(0, 0.2)), 0.3, 1.0))
    q["round"] = float(np.clip(p["round"] + rng.normal(0, 0.08), 0.05, 0.45))
    q["arc"] = float(np.clip(p["arc"] * np.exp(rng.normal(0, 0.2)), 0.3, 2.5))
    return q


def _bend(points: np.ndarray, amount: float) -> np.ndarray:
    """Bend along x: z += amount * x^2 / length (a bar curving, a blade arching)."""
    length = max(float(np.ptp(points[:, 0])), 1e-9)
    out = points.copy()
    out[:, 2] += amount * (points[:, 0] ** 2) / length
    return out


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@dataclass(frozen=True)
class Pair:
    """A convex ``source`` piece and the (M, 3) ``target`` points it should deform onto, metres."""

    source: Hull
    target: np.ndarray
    kind: str


def make_pair(rng: np.random.Generator, target_points: int = 2048) -> Pair:
    """One random corpus pair (see the module docstring)."""
    kind = str(rng.choice(list(SHAPES)))
    p = _params(kind, rng)
    q = _vary(p, rng)
    rotation = _rotation(rng)
    source = convex_hull(SHAPES[kind](rng, p) @ rotation.T, 1e-4)
    shape = convex_hull(SHAPES[kind](rng, q), 1e-4)
    points, _ = sample_surface(shape.vertices, shape.faces, target_points, rng)
    if rng.random() < 0.3:
        points = _bend(points, rng.uniform(-0.3, 0.3))
    offset = rng.normal(0, 0.05, 3) * float(np.linalg.norm(p["size"]))
    return Pair(source, points @ rotation.T + offset, kind)


def make_corpus(count: int, seed: int, target_points: int = 2048) -> list[Pair]:
    """``count`` pairs, all drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    return [make_pair(rng, target_points) for _ in range(count)]
