"""Cages: a 42-vertex, 80-face icosphere fitted around each convex piece.

The template sphere is stretched to the piece's principal extents (so an
elongated piece gets cage vertices along its whole length, not bunched at its
middle), and each cage vertex is placed on the ray from the piece's centre
through it, a margin outside the piece's surface. For a convex piece every ray
from an interior centre leaves the piece exactly once, so the cage is
star-shaped around the centre; the fit checks that every piece vertex is
inside (winding number) and widens the margin until it is.

Arrays are float64 metres in the frame of the piece (the object frame at rest).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from artiaug.decompose.convex import plane_equations
from artiaug.simready import Hull

CAGE_SUBDIVISIONS = 1  # icosphere level 1: 42 vertices, 80 faces (the paper's template)


@dataclass(frozen=True)
class Cage:
    """A closed, outward-oriented triangle cage: ``vertices`` (42, 3) metres, ``faces`` (80, 3) int64."""

    vertices: np.ndarray
    faces: np.ndarray


@cache
def template() -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere (42, 3) vertices and (80, 3) outward faces."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=CAGE_SUBDIVISIONS)
    vertices = np.asarray(sphere.vertices, dtype=np.float64)
    vertices.setflags(write=False)
    faces = np.asarray(sphere.faces, dtype=np.int64)
    faces.setflags(write=False)
    return vertices, faces


def winding_numbers(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(N,) generalised winding number of (N, 3) points w.r.t. a closed outward mesh (1 inside, 0 outside).

    Sum of the signed solid angles of the faces (Van Oosterom and Strackee) over 4 pi.
    """
    a = vertices[faces[:, 0]][None] - points[:, None]
    b = vertices[faces[:, 1]][None] - points[:, None]
    c = vertices[faces[:, 2]][None] - points[:, None]
    la, lb, lc = (np.linalg.norm(v, axis=2) for v in (a, b, c))
    numerator = np.einsum("nfi,nfi->nf", a, np.cross(b, c))
    denominator = (la * lb * lc + np.einsum("nfi,nfi->nf", a, b) * lc + np.einsum("nfi,nfi->nf", b, c) * la
                   + np.einsum("nfi,nfi->nf", c, a) * lb)
    return (2 * np.arctan2(numerator, denominator)).sum(axis=1) / (4 * np.pi)


def _ray_exit(centre: np.ndarray, directions: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """(D,) distance from ``centre`` along each unit direction to the surface of a convex solid."""
    normal, offset = planes[:, :3], planes[:, 3]
    facing = directions @ normal.T  # (D, F)
    gap = offset - normal @ centre  # (F,) >= 0 for an interior centre
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(facing > 1e-12, gap[None] / facing, np.inf)
    return t.min(axis=1)


def fit_cage(piece: Hull, margin: float = 0.05, max_tries: int = 8) -> Cage:
    """Cage around a convex ``piece``, ``margin`` x the piece's diagonal outside its surface.

    The margin doubles until every piece vertex has winding number above 0.5.
    """
    unit, faces = template()
    points = piece.vertices
    centre = points.mean(axis=0)
    centred = points - centre
    _, vecs = np.linalg.eigh(centred.T @ centred)
    axes = vecs.T  # rows: principal directions
    if np.linalg.det(axes) < 0:  # a rotation, so the template's faces stay outward
        axes[0] *= -1
    extent = np.ptp(centred @ axes.T, axis=0)
    diagonal = float(np.linalg.norm(extent)) or 1.0
    stretched = (unit * np.maximum(extent, 1e-3 * diagonal)) @ axes
    directions = stretched / np.linalg.norm(stretched, axis=1, keepdims=True)
    radius = _ray_exit(centre, directions, plane_equations(piece))
    radius = np.where(np.isfinite(radius), radius, np.linalg.norm(centred, axis=1).max())
    gap = margin * diagonal
    for _ in range(max_tries):
        vertices = centre + directions * (radius + gap)[:, None]
        if (winding_numbers(points, vertices, faces) > 0.5).all():
            return Cage(vertices, faces.copy())
        gap *= 2
    return Cage(vertices, faces.copy())
