"""Distribution metrics between generated and held-out objects (the paper's protocol).

Every object is a cloud of surface points at rest, centred on its bounding box
and scaled to a unit bounding-box diagonal. Distances between clouds are the
squared Chamfer distance (mean squared nearest distance both ways). Pure
computation.

- MMD: mean over test clouds of the distance to the nearest sample (lower is better).
- COV: share of test clouds that are the nearest test cloud of at least one sample (higher).
- 1-NNA: leave-one-out accuracy of the 1-nearest-neighbour classifier telling samples
  from test clouds, on equally many of each (50% is ideal, lower is better).
- JSD: Jensen-Shannon divergence between the occupancy of a voxel grid by all
  sample points and by all test points (lower is better).

COV over every sample grows with the number of samples (200 samples against 7
test clouds cover more than 7 would), so COV and 1-NNA are also taken
balanced, the usual protocol: as many samples as test clouds (the fewer of
the two, drawn from each), drawn at random :data:`DRAWS` times, with the mean
and the standard deviation over the draws.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from artiaug.asset import Asset
from artiaug.decompose.convex import sample_surface


def normalise(points: np.ndarray) -> np.ndarray:
    """(N, 3) points centred on their bounding box, scaled to a unit bounding-box diagonal."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    return (points - (lo + hi) / 2) / max(float(np.linalg.norm(hi - lo)), 1e-12)


def object_cloud(asset: Asset, count: int, rng: np.random.Generator) -> np.ndarray:
    """(count, 3) normalised surface points of every visual mesh of ``asset`` at rest, area-weighted."""
    meshes = [v.mesh for link in asset.links.values() for v in link.visuals if len(v.mesh.faces)]
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes])
    vertices = np.concatenate([m.vertices for m in meshes])
    faces = np.concatenate([m.faces + o for m, o in zip(meshes, offsets, strict=False)])
    points, _ = sample_surface(vertices, faces, count, rng)
    return normalise(points)


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Squared Chamfer distance between (N, 3) ``a`` and (M, 3) ``b``: the mean squared nearest
    distance from a to b plus that from b to a (squared units)."""
    return _chamfer(a, cKDTree(a), b, cKDTree(b))


def _chamfer(pa: np.ndarray, ta: cKDTree, pb: np.ndarray, tb: cKDTree) -> float:
    return float((tb.query(pa)[0] ** 2).mean() + (ta.query(pb)[0] ** 2).mean())


def mean_distance(a: np.ndarray, b: np.ndarray) -> float:
    """The mean nearest distance from (N, 3) ``a`` to (M, 3) ``b`` and from b to a, halved (not squared:
    in the points' units)."""
    return 0.5 * float(cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean())


def chamfer_matrix(a: list[np.ndarray], b: list[np.ndarray] | None = None) -> np.ndarray:
    """(|a|, |b|) squared Chamfer distances between every cloud of ``a`` and every cloud of ``b``; without
    ``b``, (|a|, |a|) between the clouds of ``a`` (each pair measured once)."""
    trees_a = [cKDTree(x) for x in a]
    if b is None:
        out = np.zeros((len(a), len(a)))
        for i, j in zip(*np.triu_indices(len(a), 1), strict=True):
            out[i, j] = _chamfer(a[i], trees_a[i], a[j], trees_a[j])
        return out + out.T
    trees_b = [cKDTree(x) for x in b]
    out = np.zeros((len(a), len(b)))
    for i, (pa, ta) in enumerate(zip(a, trees_a, strict=True)):
        for j, (pb, tb) in enumerate(zip(b, trees_b, strict=True)):
            out[i, j] = _chamfer(pa, ta, pb, tb)
    return out


def mmd(sample_test: np.ndarray) -> float:
    """MMD from (S, T) sample-to-test distances."""
    return float(sample_test.min(axis=0).mean())


def coverage(sample_test: np.ndarray) -> float:
    """COV from (S, T) sample-to-test distances."""
    return float(len(np.unique(sample_test.argmin(axis=1))) / sample_test.shape[1])


def one_nna(ss: np.ndarray, tt: np.ndarray, st: np.ndarray) -> float:
    """1-NNA from sample-sample (S, S), test-test (T, T) and sample-test (S, T) distances."""
    s, t = len(ss), len(tt)
    full = np.block([[ss, st], [st.T, tt]]).astype(np.float64)
    np.fill_diagonal(full, np.inf)
    nearest = full.argmin(axis=1)
    labels = np.r_[np.zeros(s, bool), np.ones(t, bool)]
    return float((labels[nearest] == labels).mean())


def jsd(samples: list[np.ndarray], test: list[np.ndarray], resolution: int = 28) -> float:
    """JSD between the voxel occupancy of all ``samples`` points and all ``test`` points (base-2 logs).

    Clouds are normalised, so they lie in [-0.5, 0.5]^3.
    """
    edges = np.linspace(-0.5, 0.5, resolution + 1)

    def occupancy(clouds: list[np.ndarray]) -> np.ndarray:
        counts = np.histogramdd(np.concatenate(clouds), bins=(edges, edges, edges))[0].ravel()
        return counts / max(counts.sum(), 1.0)

    p, q = occupancy(samples), occupancy(test)
    m = (p + q) / 2

    def kl(x: np.ndarray) -> float:
        nz = x > 0
        return float((x[nz] * np.log2(x[nz] / m[nz])).sum())

    return 0.5 * kl(p) + 0.5 * kl(q)


DRAWS = 100
"""Random draws the balanced COV and 1-NNA average over."""


@dataclass
class Scores:
    """The metrics of one set of samples against one test set.

    Attributes:
        mmd: over every sample; ``cov`` likewise (it grows with the number of samples).
        cov_balanced, nna: COV and 1-NNA of as many samples as test clouds (the fewer of the two, drawn
            from each), the mean over ``draws`` random draws; ``cov_sd``, ``nna_sd`` their standard
            deviations over the draws (shares, 0-1).
        jsd: over every sample's points; ``samples`` how many there were.
    """

    mmd: float
    cov: float
    nna: float
    jsd: float
    samples: int
    cov_balanced: float = 0.0
    cov_sd: float = 0.0
    nna_sd: float = 0.0
    draws: int = 0


def score(samples: list[np.ndarray], test: list[np.ndarray], rng: np.random.Generator, draws: int = DRAWS) -> Scores:
    """Every metric of ``samples`` against ``test`` (normalised clouds); the balanced ones over ``draws``
    draws from ``rng`` (one where there is nothing to draw: no more samples than test clouds and no
    more test clouds than samples)."""
    st = chamfer_matrix(samples, test)
    tt = chamfer_matrix(test)
    n = min(len(samples), len(test))
    draws = draws if len(samples) != len(test) else 1
    picks = [(np.sort(rng.permutation(len(samples))[:n]), np.sort(rng.permutation(len(test))[:n]))
             for _ in range(draws)]
    used = np.unique(np.concatenate([p for p, _ in picks]))
    ss = np.zeros((len(samples), len(samples)))
    ss[np.ix_(used, used)] = chamfer_matrix([samples[i] for i in used])
    cov = [coverage(st[np.ix_(p, t)]) for p, t in picks]
    nna = [one_nna(ss[np.ix_(p, p)], tt[np.ix_(t, t)], st[np.ix_(p, t)]) for p, t in picks]
    return Scores(mmd(st), coverage(st), float(np.mean(nna)), jsd(samples, test), len(samples),
                  float(np.mean(cov)), float(np.std(cov)), float(np.std(nna)), draws)
