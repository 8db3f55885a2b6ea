"""Training the basis network: alternating coefficient solves (z-steps) and network updates (theta-steps).

Each z-step solves from no deformation and from the previous z-step's
coefficients and keeps the best fit, the previous coefficients included, so it
never leaves a pair worse off than the coefficients the theta-steps trained with.

Loss of a theta-step, for pairs (piece c, target points Q) with z fixed:
Chamfer(c deformed by Phi B_theta z, Q) + lambda_orth * L_orth + lambda_sp * L_sp
+ lambda_phy * L_phy, where L_orth is the mean squared dot product between
different (normalised) bases, L_sp the mean absolute basis entry and L_phy a
physics term given by the caller (:data:`Physics`: the penetration of the
shapes the pairs' deformations compose, :mod:`artiaug.physics`), linearised
once per epoch at its z-step: each theta-step adds its gradient with respect to
the cage offsets of the pairs in the batch, as an unbiased share of the whole.
Pure computation on arrays and tensors; the caller saves the weights.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from artiaug.deform import FIT_RIDGE, FIT_ROUNDS
from artiaug.deform.fit import PreparedPiece, deform, fit_coefficients, prepare_piece
from artiaug.deform.network import BasisNetwork
from artiaug.metrics import chamfer
from artiaug.simready import Hull

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings.

    Attributes:
        epochs: passes over the pairs; each starts with a z-step over all pairs.
        batch: pairs per theta-step.
        lr: Adam learning rate, halved every ``halve_every`` epochs.
        orthogonality, sparsity: weights of L_orth and L_sp.
        loss_points: points of each piece and target used in the Chamfer loss.
        solver_rounds, regularisation: see :func:`~artiaug.deform.fit.fit_coefficients`.
        seed: every random choice (sampling, batches, initial weights).
        freeze_encoder: train the decoder only and keep the point encoder as it is
            (fine-tuning: the pre-trained features stay, the bases adapt); the point
            codes are then computed once and each step runs the decoder only.
        physics: lambda_phy, the weight of the physics term (0: off; it needs a :data:`Physics`).
    """

    epochs: int = 20
    batch: int = 16
    lr: float = 1e-3
    halve_every: int = 10
    orthogonality: float = 1e-4
    sparsity: float = 1e-4
    loss_points: int = 1024
    solver_rounds: int = FIT_ROUNDS
    regularisation: float = FIT_RIDGE
    seed: int = 0
    freeze_encoder: bool = False
    physics: float = 0.0


Physics = Callable[[np.ndarray, np.ndarray], tuple[float, np.ndarray]]
"""(P, K, 42, 3) bases and (P, K) coefficients of every pair -> L_phy and its gradient (P, 42, 3)
with respect to each pair's cage offsets sum_k z_k B_k, in its piece's normalised frame."""


@dataclass
class TrainingPair:
    """A prepared source piece and its target (N, 3) points in the piece's normalised frame."""

    piece: PreparedPiece
    target: np.ndarray


@dataclass
class TrainLog:
    """Losses per epoch (``physics``: L_phy at each epoch's z-step, where there is a physics term)
    and the time taken."""

    chamfer: list[float] = field(default_factory=list)
    total: list[float] = field(default_factory=list)
    physics: list[float] = field(default_factory=list)
    seconds: float = 0.0


def prepare_pairs(pairs: list[tuple[Hull, np.ndarray]], points: int, seed: int) -> list[TrainingPair]:
    """(piece, target metres) pairs -> pieces sampled, caged and weighted, targets in the piece's frame.

    A piece that appears in several pairs is prepared once.
    """
    rng = np.random.default_rng(seed)
    prepared: dict[bytes, PreparedPiece] = {}
    out = []
    for hull, target in pairs:
        key = np.ascontiguousarray(hull.vertices).tobytes()
        if key not in prepared:
            prepared[key] = prepare_piece(hull, points, rng)
        piece = prepared[key]
        out.append(TrainingPair(piece, piece.frame.to_unit(np.asarray(target, np.float64))))
    return out


def encode_pieces(network: BasisNetwork, pieces: list[PreparedPiece], device: torch.device,
                  batch: int = 32) -> torch.Tensor:
    """(P, width) point codes of every piece, no gradients."""
    network.eval()
    out = []
    with torch.no_grad():
        for i in range(0, len(pieces), batch):
            pts = np.stack([p.points for p in pieces[i:i + batch]])
            out.append(network.encode(torch.tensor(pts, dtype=torch.float32, device=device)))
    return torch.cat(out) if out else torch.zeros((0, network.config.bottleneck), device=device)


def predict_bases(network: BasisNetwork, pieces: list[PreparedPiece], device: torch.device,
                  batch: int = 32, codes: torch.Tensor | None = None) -> np.ndarray:
    """(P, K, 42, 3) bases of every piece, no gradients; ``codes`` (P, width) reuses their
    :func:`encode_pieces` codes (same ``batch``) where they are already known."""
    if codes is None:
        codes = encode_pieces(network, pieces, device, batch)
    out = []
    with torch.no_grad():
        for i in range(0, len(pieces), batch):
            cage = torch.tensor(np.stack([p.cage for p in pieces[i:i + batch]]), dtype=torch.float32, device=device)
            out.append(network.decode(codes[i:i + batch], cage).double().cpu().numpy())
    return np.concatenate(out) if out else np.zeros((0, network.config.bases, 42, 3))


def _fit(network: BasisNetwork, pairs: list[TrainingPair], device: torch.device, config: TrainConfig,
         codes: torch.Tensor | None = None, start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(P, K, 42, 3) bases and (P, K) fitted coefficients of every pair (``codes``: see :func:`predict_bases`;
    ``start`` (P, K): each pair's previous coefficients, see :func:`~artiaug.deform.fit.fit_coefficients`)."""
    bases = predict_bases(network, [p.piece for p in pairs], device, codes=codes)
    n = config.loss_points  # the samples are in random order: the first n are a random subset
    starts = [None] * len(pairs) if start is None else list(start)
    z = [fit_coefficients(p.piece, b, p.target, config.solver_rounds, config.regularisation, n, start=s)
         for p, b, s in zip(pairs, bases, starts, strict=True)]
    return bases, np.stack(z) if z else np.zeros((0, network.config.bases))


def mean_fit(network: BasisNetwork, pairs: list[TrainingPair], device: torch.device, config: TrainConfig) -> float:
    """Mean squared Chamfer distance of every pair after its coefficients are solved (normalised units)."""
    bases, z = _fit(network, pairs, device, config)
    out = [chamfer(deform(p.piece, b, zi), p.target) for p, b, zi in zip(pairs, bases, z, strict=True)]
    return float(np.mean(out)) if out else 0.0


def _chamfer_torch(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    d = torch.cdist(a, b) ** 2  # (B, N, M)
    return d.min(dim=2).values.mean(dim=1) + d.min(dim=1).values.mean(dim=1)


def regularisers(bases: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """L_orth and L_sp of (B, K, 42, 3) bases."""
    flat = bases.flatten(2)
    unit = flat / flat.norm(dim=2, keepdim=True).clamp_min(1e-9)
    gram = unit @ unit.transpose(1, 2)
    k = gram.shape[1]
    off = gram - torch.eye(k, device=gram.device)
    return (off**2).mean(), flat.abs().mean()


def train(network: BasisNetwork, pairs: list[TrainingPair], config: TrainConfig, device: torch.device,
          progress: Callable[[int, float], None] | None = None, physics: Physics | None = None) -> TrainLog:
    """Alternate z-steps and theta-steps for ``config.epochs`` epochs; ``progress(epoch, loss)`` after each;
    with ``physics`` and ``config.physics`` > 0, L_phy joins the loss."""
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    network.to(device)
    trained = network.decoder if config.freeze_encoder else network
    optimiser = torch.optim.Adam(trained.parameters(), lr=config.lr)
    codes = encode_pieces(network, [p.piece for p in pairs], device) if config.freeze_encoder else None
    schedule = torch.optim.lr_scheduler.StepLR(optimiser, step_size=max(config.halve_every, 1), gamma=0.5)
    history = TrainLog()
    start = time.perf_counter()
    solved = None
    for epoch in range(config.epochs):
        bases_now, solved = _fit(network, pairs, device, config, codes, solved)
        z = torch.tensor(solved, dtype=torch.float32, device=device)
        push, phy = None, 0.0
        if physics is not None and config.physics > 0:
            phy, grad = physics(bases_now, solved)
            history.physics.append(phy)
            push = torch.tensor(config.physics * grad, dtype=torch.float32, device=device)
        network.train()
        order = rng.permutation(len(pairs))
        losses, totals = [], []
        for i in range(0, len(order), config.batch):
            idx = order[i:i + config.batch]
            chunk = [pairs[j] for j in idx]
            rows = torch.as_tensor(idx, device=device)
            cage = torch.tensor(np.stack([p.piece.cage for p in chunk]), dtype=torch.float32, device=device)
            if codes is None:
                pts = torch.tensor(np.stack([p.piece.points for p in chunk]), dtype=torch.float32, device=device)
                bases = network(pts, cage)  # (B, K, 42, 3)
            else:
                bases = network.decode(codes[rows], cage)
            sub = [rng.choice(len(p.piece.points), config.loss_points, replace=False) for p in chunk]
            w = torch.tensor(np.stack([p.piece.weights[s] for p, s in zip(chunk, sub, strict=True)]),
                             dtype=torch.float32, device=device)
            src = torch.tensor(np.stack([p.piece.points[s] for p, s in zip(chunk, sub, strict=True)]),
                               dtype=torch.float32, device=device)
            tgt = torch.tensor(np.stack([p.target[rng.choice(len(p.target), config.loss_points)] for p in chunk]),
                               dtype=torch.float32, device=device)
            offsets = torch.einsum("bk,bkvd->bvd", z[rows], bases)
            moved = src + w @ offsets
            fit = _chamfer_torch(moved, tgt).mean()
            orth, sparse = regularisers(bases)
            loss = fit + config.orthogonality * orth + config.sparsity * sparse
            total = float(loss.detach()) + config.physics * phy
            if push is not None:  # the batch's share of the L_phy gradient, scaled to the whole
                loss = loss + len(pairs) / len(idx) * (push[rows] * offsets).sum()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            losses.append(float(fit.detach()))
            totals.append(total)
        schedule.step()
        history.chamfer.append(float(np.mean(losses)) if losses else 0.0)
        history.total.append(float(np.mean(totals)) if totals else 0.0)
        if progress:
            progress(epoch, history.chamfer[-1])
        log.debug("epoch %d: chamfer %.3g", epoch, history.chamfer[-1])
    history.seconds = time.perf_counter() - start
    return history
