"""Mean value coordinates for closed triangle cages (Ju, Schaefer and Warren 2005), in numpy and torch.

For a point x and a cage with vertices (V, 3) and faces (F, 3), the
coordinates w (V,) are non-negative inside the cage, sum to one, and reproduce
x exactly: x = w @ vertices (linear precision). Points on a cage face get that
face's barycentric coordinates and points on a cage vertex get that vertex, so
the coordinates stay finite up to and on the cage.

Shapes: points (N, 3), cage vertices (V, 3), faces (F, 3), coordinates (N, V);
the torch version takes a leading batch dimension on points and vertices.
"""

from __future__ import annotations

import numpy as np

EPS = 1e-10


def _corner_to_vertex(faces: np.ndarray, count: int) -> np.ndarray:
    """(3F, V) 0/1 matrix taking per-face-corner values to per-vertex sums."""
    out = np.zeros((faces.size, count))
    out[np.arange(faces.size), faces.reshape(-1)] = 1.0
    return out


def mean_value_coordinates(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(N, V) float64 mean value coordinates of (N, 3) ``points`` in the cage (``vertices``, ``faces``).

    The cage must be closed and its faces oriented consistently (either way).
    """
    x = np.asarray(points, dtype=np.float64)
    p = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    n, nv = len(x), len(p)
    d = p[None, :, :] - x[:, None, :]  # (N, V, 3)
    dist = np.linalg.norm(d, axis=2)  # (N, V)
    out = np.zeros((n, nv))
    on_vertex = dist.min(axis=1) < EPS
    if on_vertex.any():
        out[np.flatnonzero(on_vertex), dist[on_vertex].argmin(axis=1)] = 1.0
    rest = np.flatnonzero(~on_vertex)
    if not len(rest):
        return out
    d, dist = d[rest], dist[rest]
    u = d / dist[:, :, None]  # unit vectors to each vertex
    ui = u[:, f]  # (N, F, 3, 3): corner k of face
    di = dist[:, f]  # (N, F, 3)
    # edge lengths on the unit sphere: l_k = |u_{k+1} - u_{k-1}|, theta_k = 2 asin(l_k / 2)
    nxt, prv = [1, 2, 0], [2, 0, 1]
    length = np.linalg.norm(ui[:, :, nxt] - ui[:, :, prv], axis=3)
    theta = 2 * np.arcsin(np.clip(length / 2, 0.0, 1.0))
    h = theta.sum(axis=2) / 2  # (N, F)
    on_face = np.pi - h < 1e-13
    weights = np.zeros((len(rest), nv))
    # points on a face: barycentric coordinates of that face (sin(theta_k) d_{k-1} d_{k+1})
    if on_face.any():
        pts, faces_hit = np.nonzero(on_face)
        first = np.unique(pts, return_index=True)[1]
        pts, faces_hit = pts[first], faces_hit[first]
        bary = np.sin(theta[pts, faces_hit]) * di[pts, faces_hit][:, prv] * di[pts, faces_hit][:, nxt]
        bary /= bary.sum(axis=1, keepdims=True)
        for k in range(3):
            np.add.at(weights, (pts, f[faces_hit, k]), bary[:, k])  # few points: a loop is fine
    inside = ~on_face.any(axis=1)
    idx = np.flatnonzero(inside)
    if len(idx):
        th, hh, uu, dd = theta[idx], h[idx][:, :, None], ui[idx], di[idx]
        sin_t = np.sin(th)
        # 1 + c_k directly: near a face c_k -> -1 and 1 - c_k^2 would cancel catastrophically
        one_plus_c = np.clip(2 * np.sin(hh) * np.sin(hh - th) / np.maximum(sin_t[:, :, nxt] * sin_t[:, :, prv], EPS),
                             0.0, 2.0)
        c = one_plus_c - 1
        det = np.sign(np.einsum("nfi,nfi->nf", uu[:, :, 0], np.cross(uu[:, :, 1], uu[:, :, 2])))[:, :, None]
        s = det * np.sqrt(one_plus_c * (2 - one_plus_c))
        skip = (np.abs(s) <= EPS).any(axis=2)  # x in the plane of the face, outside it: no contribution
        denom = dd * np.sin(th[:, :, nxt]) * s[:, :, prv]  # negative for faces seen from behind (outside)
        usable = np.abs(denom) > EPS
        w = (th - c[:, :, nxt] * th[:, :, prv] - c[:, :, prv] * th[:, :, nxt]) / np.where(usable, denom, EPS)
        w = np.where(usable, w, 0.0)
        w[skip] = 0.0
        acc = w.reshape(len(idx), -1) @ _corner_to_vertex(f, nv)  # sum each face corner into its vertex
        weights[idx] = acc / acc.sum(axis=1, keepdims=True)
    out[rest] = weights
    return out


def mean_value_coordinates_torch(points, vertices, faces):
    """Batched, differentiable mean value coordinates.

    Args:
        points: (B, N, 3) tensor.
        vertices: (B, V, 3) tensor, the cages.
        faces: (F, 3) long tensor shared by every cage.

    Returns:
        (B, N, V) tensor; same values as :func:`mean_value_coordinates`, with
        the on-vertex and on-face cases chosen by ``torch.where`` so gradients
        flow through the general formula elsewhere.
    """
    import torch

    b, n, _ = points.shape
    nv = vertices.shape[1]
    nxt, prv = [1, 2, 0], [2, 0, 1]
    d = vertices[:, None, :, :] - points[:, :, None, :]  # (B, N, V, 3)
    dist = d.norm(dim=3).clamp_min(EPS)
    u = d / dist[..., None]
    ui = u[:, :, faces]  # (B, N, F, 3, 3)
    di = dist[:, :, faces]  # (B, N, F, 3)
    length = (ui[:, :, :, nxt] - ui[:, :, :, prv]).norm(dim=4)
    theta = 2 * torch.asin((length / 2).clamp(0.0, 1.0))
    h = theta.sum(dim=3, keepdim=True) / 2
    sin_t = torch.sin(theta)
    one_plus_c = (2 * torch.sin(h) * torch.sin(h - theta)
                  / (sin_t[..., nxt] * sin_t[..., prv]).clamp_min(EPS)).clamp(0.0, 2.0)
    c = one_plus_c - 1
    det = torch.sign((ui[..., 0, :] * torch.cross(ui[..., 1, :], ui[..., 2, :], dim=-1)).sum(-1))[..., None]
    s = det * torch.sqrt((one_plus_c * (2 - one_plus_c)).clamp_min(0.0) + 1e-30)
    valid = (s.abs() > EPS).all(dim=3, keepdim=True)
    denom = di * torch.sin(theta[..., nxt]) * s[..., prv]
    usable = denom.abs() > EPS
    w = (theta - c[..., nxt] * theta[..., prv] - c[..., prv] * theta[..., nxt]) / torch.where(
        usable, denom, torch.full_like(denom, EPS))
    w = torch.where(valid & usable, w, torch.zeros_like(w))
    index = faces.reshape(-1).expand(b, n, -1)
    general = torch.zeros(b, n, nv, dtype=points.dtype, device=points.device).scatter_add(2, index, w.reshape(b, n, -1))
    general = general / general.sum(dim=2, keepdim=True)
    # on a face: that face's barycentric coordinates
    on_face = (torch.pi - h[..., 0]) < 1e-13  # (B, N, F)
    bary = sin_t * di[..., prv] * di[..., nxt]
    bary = bary / bary.sum(dim=3, keepdim=True).clamp_min(EPS)
    first = on_face & (on_face.cumsum(dim=2) == 1)
    face_w = torch.zeros_like(general).scatter_add(
        2, index, (bary * first[..., None]).reshape(b, n, -1))
    out = torch.where(on_face.any(dim=2, keepdim=True), face_w, general)
    # on a vertex: that vertex
    near = dist.min(dim=2)
    vertex_w = torch.nn.functional.one_hot(near.indices, nv).to(points.dtype)
    return torch.where((near.values <= EPS)[..., None], vertex_w, out)
