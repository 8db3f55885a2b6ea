"""Synchronization: one global code per training object that explains every piece's deformation.

For a reference object with pieces m = 1..M, each with bases W_m (3V, K) (cage
vertex displacements per unit coefficient, metres), and per-piece coefficients
y_m^i that deform piece m onto its counterpart in training object i, find maps
S_m (K, D) and codes z^i (D,) minimising

    E = sum_i sum_m || W_m S_m z^i - W_m y_m^i ||^2

by alternating least squares: with Z = [z^1 ... z^n] fixed, S_m = Y_m Z^+
(exact whatever W_m); with S fixed, every z^i solves the stacked, W-weighted
least squares over all pieces at once. Codes and maps can trade any invertible
D x D map G (z -> G z, S -> S G^-1); the gauge is fixed after every step by
whitening the codes (Z Z^T / n = I), which leaves E unchanged, so E never
increases and the iteration stops when it no longer drops.

A regularised Gaussian mixture over the codes then gives new codes to sample.
Pure computation on arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from artiaug.deform import FIT_RIDGE, FIT_ROUNDS
from artiaug.errors import ArtiaugError, check_number


@dataclass(frozen=True)
class SyncConfig:
    """Settings of :func:`synchronize` and :func:`fit_code_model`.

    Attributes:
        code_dim: D, the size of the global codes; ``None`` takes min(K, n) for n objects.
        iterations: most alternating rounds.
        tolerance: stop when E drops by less than this fraction of itself in a round.
        components: Gaussians in the mixture (at most one per code).
        covariance_reg: added to each covariance's diagonal; codes are whitened, so this
            is a fraction of their spread.
        spread: scale of the sampled codes' covariance (1: as fitted). A Gaussian fitted
            to a handful of codes mostly falls between them; 3 reaches beyond the shots.
            Laptop and Bucket, tuned by leave-one-shot-out (``artiaug tune``), take 5.
        ridge: relative Tikhonov weight of the least-squares solves, against rank loss.
        fit_ridge, fit_rounds: ridge weight and matching rounds of the per-piece
            coefficient fits y_m^i that the codes explain (see
            :func:`~artiaug.deform.fit.fit_coefficients`; training's by default). A
            lighter ridge with more rounds lets the weak basis directions that take
            a piece to another shot's proportions through; a fit that would invert
            the piece still raises it.
    """

    code_dim: int | None = None
    iterations: int = 200
    tolerance: float = 1e-10
    components: int = 1
    covariance_reg: float = 0.05
    spread: float = 3.0
    ridge: float = 1e-9
    fit_ridge: float = FIT_RIDGE
    fit_rounds: int = FIT_ROUNDS

    def __post_init__(self) -> None:
        if self.code_dim is not None:
            check_number(self.code_dim, "code_dim", at_least=1)
        for name in ("iterations", "components", "fit_rounds"):
            check_number(getattr(self, name), name, at_least=1)
        for name in ("tolerance", "covariance_reg", "ridge", "fit_ridge"):
            check_number(getattr(self, name), name, at_least=0.0)
        check_number(self.spread, "spread", above=0.0)


@dataclass
class Synchronization:
    """The result of :func:`synchronize`.

    Attributes:
        maps: (M, K, D) S_m per piece.
        codes: (n, D) z^i per training object, whitened (codes.T @ codes / n = I).
        energy: E after each round, metres^2.
        converged: whether E stopped dropping before the last allowed round.
        residual: (n, M) || W_m (S_m z^i - y_m^i) || per object and piece, metres.
    """

    maps: np.ndarray
    codes: np.ndarray
    energy: list[float] = field(default_factory=list)
    converged: bool = False
    residual: np.ndarray | None = None

    def coefficients(self, code: np.ndarray) -> np.ndarray:
        """(M, K) per-piece coefficients S_m z of a (D,) code."""
        return np.einsum("mkd,d->mk", self.maps, code)


def _whiten(codes: np.ndarray, maps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Codes (n, D) with Z Z^T / n = I and maps changed so every S_m z^i stays the same."""
    n = len(codes)
    _, s, vt = np.linalg.svd(codes / np.sqrt(n), full_matrices=False)  # codes / sqrt(n) = u s vt
    s = np.maximum(s, 1e-12 * max(s.max(), 1e-300))
    g = (vt.T / s) @ vt  # z -> z @ g whitens; maps take the inverse
    return codes @ g, np.einsum("mkd,de->mke", maps, np.linalg.inv(g))


def _energy(bases: np.ndarray, maps: np.ndarray, codes: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(n, M) || W_m (S_m z^i - y_m^i) ||^2."""
    diff = np.einsum("mkd,id->imk", maps, codes) - y  # (n, M, K)
    return (np.einsum("mjk,imk->imj", bases, diff) ** 2).sum(axis=2)


def synchronize(bases: np.ndarray, y: np.ndarray, config: SyncConfig | None = None,
                initial: np.ndarray | None = None) -> Synchronization:
    """Maps S_m and global codes z^i for ``bases`` (M, 3V, K) and coefficients ``y`` (n, M, K).

    ``bases`` are in metres per unit coefficient, so E weighs every piece by
    how far it really moves. Starts from ``initial`` codes (n, D), else from the
    leading right singular vectors of the stacked W_m y_m^i (which already
    minimise E when every W_m has full column rank).
    """
    config = config or SyncConfig()
    bases, y = np.asarray(bases, np.float64), np.asarray(y, np.float64)
    if bases.ndim != 3 or y.ndim != 3 or y.shape[1:] != (bases.shape[0], bases.shape[2]):
        raise ArtiaugError(f"synchronize: bases {bases.shape} and coefficients {y.shape} do not agree",
                           fix="pass bases (M, 3V, K) and coefficients (n, M, K)")
    if not (np.isfinite(bases).all() and np.isfinite(y).all()):
        raise ArtiaugError("synchronize: bases or coefficients are not finite", fix="rerun 'artiaug train'")
    n, m, k = y.shape
    d = min(config.code_dim or k, k, n)
    stacked = np.einsum("mjk,imk->imj", bases, y).reshape(n, -1)  # (n, M 3V)
    if initial is not None:
        codes = np.asarray(initial, np.float64)
        d = codes.shape[1]
    else:
        _, _, vt = np.linalg.svd(stacked.T, full_matrices=False)
        codes = vt[:d].T * np.sqrt(n)  # (n, D), whitened
    out = Synchronization(np.zeros((m, k, d)), codes)
    if not np.abs(stacked).max() > 0:  # nothing moves (e.g. every fit fell back to no deformation): S = 0
        out.energy, out.converged, out.residual = [0.0], True, np.zeros((n, m))
        return out
    for _ in range(config.iterations):
        # S-step: S_m = Y_m Z^+ (ridge-regularised), exact for any W_m
        gram = codes.T @ codes
        gram += config.ridge * max(np.trace(gram) / d, 1e-12) * np.eye(d)
        maps = np.einsum("imk,id->mkd", y, codes) @ np.linalg.inv(gram)
        # z-step: every code solves the stacked, W-weighted least squares over all pieces
        a = np.einsum("mjk,mkd->mjd", bases, maps).reshape(-1, d)
        normal = a.T @ a
        normal += config.ridge * max(np.trace(normal) / d, 1e-12) * np.eye(d)
        codes = np.linalg.solve(normal, a.T @ stacked.T).T
        codes, maps = _whiten(codes, maps)
        out.maps, out.codes = maps, codes
        out.energy.append(float(_energy(bases, maps, codes, y).sum()))
        if len(out.energy) >= 2 and out.energy[-2] - out.energy[-1] <= config.tolerance * max(out.energy[-2], 1e-300):
            out.converged = True
            break
    out.residual = np.sqrt(_energy(bases, out.maps, out.codes, y))
    return out


@dataclass
class CodeModel:
    """A Gaussian mixture over codes.

    Attributes:
        weights: (C,) mixture weights, summing to 1.
        means: (C, D) component means.
        covariances: (C, D, D) component covariances (regularised, spread applied).
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray

    def sample(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """(count, D) codes drawn from the mixture."""
        which = rng.choice(len(self.weights), size=count, p=self.weights)
        chol = np.linalg.cholesky(self.covariances)
        noise = rng.standard_normal((count, self.means.shape[1]))
        return self.means[which] + np.einsum("nij,nj->ni", chol[which], noise)


def fit_code_model(codes: np.ndarray, config: SyncConfig | None = None, seed: int = 0) -> CodeModel:
    """A regularised Gaussian mixture (scikit-learn, full covariances) over (n, D) ``codes``."""
    from sklearn.mixture import GaussianMixture

    config = config or SyncConfig()
    codes = np.asarray(codes, np.float64)
    components = max(1, min(config.components, len(codes) - 1 if len(codes) > 2 else 1))
    gmm = GaussianMixture(n_components=components, covariance_type="full", reg_covar=config.covariance_reg,
                          random_state=seed, n_init=4).fit(codes)
    return CodeModel(gmm.weights_ / gmm.weights_.sum(), gmm.means_, gmm.covariances_ * config.spread)
