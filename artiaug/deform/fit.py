"""Pieces ready for deformation, and the coefficients that deform a piece onto a target.

A deformation of piece c with bases B (K, 42, 3) and coefficients z (K,) moves
its cage by sum_k z_k B_k and every point x = Phi(x) t_c with it:
x' = x + Phi(x) (sum_k z_k B_k). For fixed nearest-neighbour matches the
Chamfer objective is linear least squares in z, so a few rounds of matching and
solving are exact for the matches found. Everything here is in the piece's
normalised frame (see :func:`artiaug.deform.network.normalise`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from artiaug.decompose.convex import sample_surface
from artiaug.deform import FIT_RIDGE, FIT_ROUNDS
from artiaug.deform.cage import Cage, fit_cage
from artiaug.deform.mvc import mean_value_coordinates
from artiaug.deform.network import Frame, normalise
from artiaug.metrics import chamfer
from artiaug.simready import Hull

DEGENERATE_QUALITY = 1e-3
"""Triangles below this :func:`triangle_quality` (width under a thousandth of their length) count as degenerate."""


@dataclass(frozen=True)
class PreparedPiece:
    """A convex piece in its normalised frame.

    Attributes:
        frame: normalisation (metres <-> unit frame).
        points: (N, 3) surface samples, normalised.
        cage: (42, 3) cage vertices, normalised.
        weights: (N, 42) mean value coordinates of ``points`` in the cage.
        faces: (80, 3) cage faces.
        hull: the piece's own triangles, normalised, and ``hull_weights`` (V, 42)
            the coordinates of its vertices, to check a deformation keeps them oriented.
    """

    frame: Frame
    points: np.ndarray
    cage: np.ndarray
    weights: np.ndarray
    faces: np.ndarray
    hull: Hull
    hull_weights: np.ndarray


def caged(piece: Hull) -> tuple[Frame, Hull, Cage]:
    """``piece`` (metres) normalised: its frame, the piece in it, and its cage in it."""
    frame = normalise(piece.vertices)
    unit = Hull(frame.to_unit(piece.vertices), piece.faces)
    return frame, unit, fit_cage(unit)


def prepare_piece(piece: Hull, count: int, rng: np.random.Generator) -> PreparedPiece:
    """Sample ``count`` surface points of ``piece``, fit its cage, compute the coordinates."""
    frame, unit, cage = caged(piece)
    points, _ = sample_surface(unit.vertices, unit.faces, count, rng)
    return PreparedPiece(frame, points, cage.vertices, mean_value_coordinates(points, cage.vertices, cage.faces),
                         cage.faces, unit, mean_value_coordinates(unit.vertices, cage.vertices, cage.faces))


def displacement_basis(weights: np.ndarray, bases: np.ndarray) -> np.ndarray:
    """(N, 3, K) point displacement per unit coefficient: Phi (N, 42) applied to bases (K, 42, 3)."""
    return np.einsum("nv,kvd->ndk", weights, bases)


def solve_coefficients(points: np.ndarray, weights: np.ndarray, bases: np.ndarray, target: np.ndarray,
                       rounds: int = FIT_ROUNDS, regularisation: float = FIT_RIDGE,
                       start: np.ndarray | None = None) -> np.ndarray:
    """(K,) coefficients that deform ``points`` (N, 3) onto ``target`` (M, 3), both normalised.

    Each round matches every deformed point to its nearest target point and
    every target point to its nearest deformed point, then solves the
    ridge-regularised least squares for z (``regularisation`` x the mean
    diagonal of the normal matrix), so a degenerate basis cannot make z explode.
    The first round matches the points deformed by ``start`` (K,), default no deformation.
    """
    a = displacement_basis(weights, bases)  # (N, 3, K)
    k = a.shape[2]
    z = np.zeros(k) if start is None else np.asarray(start, np.float64)
    target_tree = cKDTree(target)
    for _ in range(rounds):
        moved = points + a @ z
        forward = target_tree.query(moved)[1]
        backward = cKDTree(moved).query(target)[1]
        rows = np.concatenate([a, a[backward]]).reshape(-1, k)
        rhs = np.concatenate([target[forward] - points, target - points[backward]]).reshape(-1)
        normal = rows.T @ rows
        ridge = regularisation * max(float(np.trace(normal)) / k, 1e-12)
        z = np.linalg.solve(normal + ridge * np.eye(k), rows.T @ rhs)
    return z


def fit_coefficients(piece: PreparedPiece, bases: np.ndarray, target: np.ndarray, rounds: int = FIT_ROUNDS,
                     regularisation: float = FIT_RIDGE, points: int | None = None, tries: int = 6,
                     start: np.ndarray | None = None) -> np.ndarray:
    """(K,) coefficients deforming ``piece`` onto normalised ``target`` without inverting its triangles.

    :func:`solve_coefficients` on the first ``points`` samples (all by default);
    while the result flips or collapses a triangle of the piece, the ridge
    weight grows tenfold (up to ``tries`` times), pulling z towards no
    deformation, which inverts nothing. Given ``start`` (K,), coefficients known
    to fit well (the last training epoch's), the solve is also run from there,
    and of the solutions that invert nothing, ``start`` itself included, the one
    with the lowest Chamfer distance is kept: a training z-step then never
    leaves a pair worse off than its previous coefficients, where a solve from
    no deformation alone can fall into a poorer local minimum of the matching.
    """
    n = points or len(piece.points)
    pts, w = piece.points[:n], piece.weights[:n]

    def keeps_orientation(z: np.ndarray) -> bool:
        moved = piece.hull.vertices + piece.hull_weights @ np.einsum("k,kvd->vd", z, bases)
        return count_inverted(piece.hull.vertices, moved, piece.hull.faces) == 0

    found, ridge = np.zeros(bases.shape[0]), regularisation
    for _ in range(tries):
        z = solve_coefficients(pts, w, bases, target, rounds, ridge)
        if keeps_orientation(z):
            found = z
            break
        ridge *= 10
    if start is None:
        return found
    warm = solve_coefficients(pts, w, bases, target, rounds, regularisation, start)
    candidates = [found] + [z for z in (start, warm) if keeps_orientation(z)]
    return min(candidates, key=lambda z: chamfer(deform(piece, bases, z, pts, w), target))


def deform(piece: PreparedPiece, bases: np.ndarray, z: np.ndarray, points: np.ndarray | None = None,
           weights: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) normalised points of the piece (or of ``points`` with their ``weights``) deformed by z."""
    pts = piece.points if points is None else points
    w = piece.weights if weights is None else weights
    return pts + w @ np.einsum("k,kvd->vd", z, bases)


def count_inverted(vertices: np.ndarray, moved: np.ndarray, faces: np.ndarray, tolerance: float = 1e-12,
                   min_quality: float = DEGENERATE_QUALITY) -> int:
    """Triangles whose normal flips or whose area collapses (below ``tolerance`` x the mean area) when
    (V, 3) ``vertices`` move to ``moved``.

    Triangles already degenerate before the move (:func:`triangle_quality` under
    ``min_quality``: convex hulls triangulate coplanar points with zero-area
    faces) have no reliable orientation and are not counted.
    """
    return FlipCheck.of(vertices, faces, tolerance, min_quality).count(moved)


def _doubled_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) cross products of two edges of each triangle: the normal times twice the area."""
    o = vertices[faces[:, 0]]
    a, b = vertices[faces[:, 1]] - o, vertices[faces[:, 2]] - o
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


@dataclass(frozen=True)
class FlipCheck:
    """:func:`count_inverted` with the rest side worked out once, for many moves of one mesh.

    Attributes:
        faces: (F, 3) the triangles that count: not degenerate at rest.
        normals: (F, 3) their rest normals times twice their area.
        floor: twice the area under which a moved triangle has collapsed (m^2).
    """

    faces: np.ndarray
    normals: np.ndarray
    floor: float

    @classmethod
    def of(cls, vertices: np.ndarray, faces: np.ndarray, tolerance: float = 1e-12,
           min_quality: float = DEGENERATE_QUALITY) -> FlipCheck:
        faces = np.asarray(faces, np.int64).reshape(-1, 3)
        normals = _doubled_normals(vertices, faces)
        area = np.linalg.norm(normals, axis=1)
        floor = tolerance * max(float(area.mean()) if len(area) else 0.0, 1e-300)
        ok = (area > floor) & (triangle_quality(vertices, faces) >= min_quality)
        return cls(faces[ok], normals[ok], floor)

    def count(self, moved: np.ndarray) -> int:
        """Triangles that (V, 3) ``moved`` vertices flip or collapse."""
        after = _doubled_normals(moved, self.faces)
        flipped = np.einsum("ij,ij->i", self.normals, after) <= 0
        collapsed = np.linalg.norm(after, axis=1) <= self.floor
        return int((flipped | collapsed).sum())


def triangle_quality(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) twice the area over the squared longest edge: sqrt(3)/2 for an equilateral triangle,
    near 0 for a sliver (whose normal flips under the slightest smooth deformation)."""
    tri = vertices[faces]
    doubled = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    longest = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2).max(axis=1)
    return doubled / np.maximum(longest**2, 1e-300)
