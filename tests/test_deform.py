"""Cages, mean value coordinates, the coefficient solver and the basis network."""

from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from artiaug.deform.cage import fit_cage, template, winding_numbers
from artiaug.deform.corpus import SHAPES, make_corpus
from artiaug.deform.fit import (
    PreparedPiece,
    count_inverted,
    deform,
    fit_coefficients,
    prepare_piece,
    solve_coefficients,
)
from artiaug.deform.mvc import mean_value_coordinates, mean_value_coordinates_torch
from artiaug.deform.network import BasisNetwork, NetworkConfig, load_checkpoint, save_checkpoint, select_device
from artiaug.deform.train import TrainConfig, mean_fit, prepare_pairs, train
from artiaug.errors import ArtiaugError
from artiaug.metrics import chamfer
from artiaug.simready import Hull, convex_hull
from artiaug.stages.train import FINE_TUNE
from artiaug.synchronize import SyncConfig


def _cage() -> tuple[np.ndarray, np.ndarray]:
    vertices, faces = template()
    return vertices * np.array([0.3, 0.2, 0.05]) + np.array([1.0, -2.0, 0.5]), faces


def test_template_is_the_42_vertex_icosphere():
    vertices, faces = template()
    assert vertices.shape == (42, 3) and faces.shape == (80, 3)
    assert trimesh.Trimesh(vertices, faces, process=False).volume > 0


def test_mvc_rows_sum_to_one_and_reproduce_points():
    vertices, faces = _cage()
    rng = np.random.default_rng(0)
    inside = vertices.mean(0) + rng.uniform(-0.5, 0.5, (3000, 3)) * np.array([0.3, 0.2, 0.05])
    inside = inside[winding_numbers(inside, vertices, faces) > 0.5]
    w = mean_value_coordinates(inside, vertices, faces)
    assert np.abs(w.sum(1) - 1).max() < 1e-12
    assert np.abs(w @ vertices - inside).max() < 1e-9
    assert w.min() > -1e-12, "non-negative inside a convex cage"


def test_mvc_is_stable_near_faces_and_vertices():
    vertices, faces = _cage()
    centre = vertices.mean(0)
    tri = vertices[faces[7]]
    on_face = tri.mean(0)
    points = [on_face, vertices[3], (tri[0] + tri[1]) / 2]
    for eps in (1e-4, 1e-7, 1e-10):
        points += [on_face + eps * (centre - on_face), vertices[3] + eps * (centre - vertices[3])]
    points = np.array(points)
    w = mean_value_coordinates(points, vertices, faces)
    assert np.isfinite(w).all() and np.abs(w.sum(1) - 1).max() < 1e-12
    assert np.abs(w @ vertices - points).max() < 1e-8
    assert np.allclose(w[1], np.eye(42)[3])


def test_mvc_moving_one_cage_vertex_moves_nearby_points_smoothly():
    vertices, faces = _cage()
    t = np.linspace(0.1, 0.95, 40)[:, None]
    line = vertices[5] * t + vertices.mean(0) * (1 - t)
    w = mean_value_coordinates(line, vertices, faces)
    moved = vertices.copy()
    moved[5] += np.array([0.0, 0.0, 0.01])
    shift = (w @ moved - line)[:, 2]
    assert (np.diff(shift) > 0).all(), "points nearer the moved vertex move more"
    assert np.abs(np.diff(shift, 2)).max() < 0.1 * shift.max(), "and without jumps"


def test_mvc_torch_matches_numpy_and_has_gradients():
    vertices, faces = _cage()
    rng = np.random.default_rng(1)
    pts = vertices.mean(0) + rng.uniform(-0.6, 0.6, (2, 200, 3)) * np.array([0.3, 0.2, 0.05])
    cages = np.stack([vertices, vertices * 1.1])  # the second one shifted: many points fall outside it
    t_cages = torch.tensor(cages, requires_grad=True)
    w = mean_value_coordinates_torch(torch.tensor(pts), t_cages, torch.tensor(faces))
    for b in range(2):
        assert np.abs(w[b].detach().numpy() - mean_value_coordinates(pts[b], cages[b], faces)).max() < 1e-10
        assert np.abs(w[b].detach().numpy() @ cages[b] - pts[b]).max() < 1e-9, "linear precision outside too"
    (w @ t_cages).square().sum().backward()
    assert torch.isfinite(t_cages.grad).all() and t_cages.grad.abs().sum() > 0


@pytest.mark.parametrize("kind", sorted(SHAPES))
def test_cage_encloses_corpus_pieces(kind: str):
    rng = np.random.default_rng(0)
    for pair in make_corpus(30, seed=3):
        if pair.kind == kind:
            cage = fit_cage(pair.source)
            assert (winding_numbers(pair.source.vertices, cage.vertices, cage.faces) > 0.5).all()
    flat = convex_hull(rng.uniform(0, 1, (50, 3)) * [0.3, 0.2, 0.0], 1e-4)  # a 0.1 mm thin slab
    cage = fit_cage(flat)
    assert (winding_numbers(flat.vertices, cage.vertices, cage.faces) > 0.5).all()


def test_solver_recovers_a_deformation_in_the_span_of_the_bases():
    rng = np.random.default_rng(0)
    hull = convex_hull(rng.uniform(-1, 1, (200, 3)) * [0.5, 0.2, 0.1], 0.0)
    piece = prepare_piece(hull, 2048, rng)
    bases = rng.normal(0, 0.05, (16, 42, 3))
    truth = rng.normal(0, 0.5, 16)
    target = deform(piece, bases, truth)
    z = solve_coefficients(piece.points, piece.weights, bases, target, rounds=10, regularisation=1e-8)
    assert chamfer(deform(piece, bases, z), target) < 1e-3 * chamfer(piece.points, target)


def test_solver_stays_bounded_with_degenerate_bases():
    rng = np.random.default_rng(0)
    piece = prepare_piece(convex_hull(rng.uniform(-1, 1, (100, 3)), 0.0), 512, rng)
    bases = np.zeros((16, 42, 3))
    bases[0] = 1e-9  # one nearly-zero translation, the rest nothing
    z = solve_coefficients(piece.points, piece.weights, bases, piece.points + 0.3)
    assert np.isfinite(z).all() and np.abs(z).max() < 1e9


def _mirroring_wedge(rng: np.random.Generator) -> tuple[PreparedPiece, np.ndarray, np.ndarray]:
    """A wedge piece, bases whose first coefficient at 1 mirrors its cage in x (every triangle flips),
    and its mirrored samples as the target."""
    wedge = np.array([[-1.0, -1, -1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1], [-0.8, 0.9, 0.9]])
    piece = prepare_piece(convex_hull(wedge, 0.0), 1024, rng)
    bases = np.zeros((16, 42, 3))
    bases[0, :, 0] = -2 * piece.cage[:, 0]
    return piece, bases, piece.points * [-1, 1, 1]


def _inverted(piece: PreparedPiece, bases: np.ndarray, z: np.ndarray) -> int:
    moved = piece.hull.vertices + piece.hull_weights @ np.einsum("k,kvd->vd", z, bases)
    return count_inverted(piece.hull.vertices, moved, piece.hull.faces)


def test_fitted_coefficients_never_invert_the_piece():
    piece, bases, mirrored = _mirroring_wedge(np.random.default_rng(2))
    free = solve_coefficients(piece.points, piece.weights, bases, mirrored, rounds=20, regularisation=1e-9)
    assert _inverted(piece, bases, free) > 0
    z = fit_coefficients(piece, bases, mirrored, rounds=20, regularisation=1e-9)
    assert _inverted(piece, bases, z) == 0


def test_a_warm_start_is_never_worse_and_never_inverts():
    rng = np.random.default_rng(3)
    piece = prepare_piece(convex_hull(rng.uniform(-1, 1, (200, 3)) * [0.5, 0.2, 0.1], 0.0), 1024, rng)
    linear = [piece.cage @ np.eye(9)[k].reshape(3, 3) for k in range(9)]  # cage vertices mapped linearly
    bases = np.stack(linear + [np.broadcast_to(np.eye(3)[d], (42, 3)) for d in range(3)])  # (12, 42, 3)
    truth = np.concatenate([(np.diag([1.5, -0.4, 0.6]) + 0.3 * rng.normal(size=(3, 3))).ravel(), [0.4, 0, -0.2]])
    target = deform(piece, bases, truth)
    cold = fit_coefficients(piece, bases, target)
    warm = fit_coefficients(piece, bases, target, start=truth)
    assert chamfer(deform(piece, bases, warm), target) <= chamfer(deform(piece, bases, truth), target) + 1e-15
    assert chamfer(deform(piece, bases, warm), target) < 0.1 * chamfer(deform(piece, bases, cold), target), \
        "this large deformation is out of reach of the solve from no deformation, not of the warm one"

    piece, bases, mirrored = _mirroring_wedge(rng)
    flipping = np.eye(16)[0]
    assert _inverted(piece, bases, flipping) > 0
    assert _inverted(piece, bases, fit_coefficients(piece, bases, mirrored, start=flipping)) == 0


def test_a_lighter_synchronization_fit_reaches_a_weak_basis_direction():
    """A 10% stretch that only a weak basis gives: the default ridge damps it, a lighter one with more
    rounds (``[sync] fit_ridge``, ``fit_rounds``) does not."""
    rng = np.random.default_rng(4)
    piece = prepare_piece(convex_hull(rng.uniform(-1, 1, (200, 3)) * [0.5, 0.2, 0.1], 0.0), 1024, rng)
    weak = np.zeros((1, 42, 3))
    weak[0, :, 0] = 0.002 * piece.cage[:, 0]  # a stretch along x, at 1/25 of the other bases' scale
    bases = np.concatenate([rng.normal(0, 0.05, (15, 42, 3)), weak])
    target = piece.points * [1.1, 1, 1]
    default, lighter = SyncConfig(), SyncConfig(fit_ridge=1e-5, fit_rounds=30)

    def stretch(z: np.ndarray) -> float:
        return float(np.ptp(deform(piece, bases, z)[:, 0]) / np.ptp(piece.points[:, 0]) - 1)

    assert stretch(fit_coefficients(piece, bases, target, default.fit_rounds, default.fit_ridge)) < 0.06
    assert stretch(fit_coefficients(piece, bases, target, lighter.fit_rounds, lighter.fit_ridge)) > 0.09


def test_count_inverted():
    box = trimesh.creation.box()
    v, f = np.asarray(box.vertices), np.asarray(box.faces)
    assert count_inverted(v, v * [1.5, 1, 0.5], f) == 0
    folded = v.copy()
    folded[7] = [-0.4, -0.4, -0.4]  # one corner pushed through the box
    around = int((f == 7).any(axis=1).sum())
    assert 0 < count_inverted(v, folded, f) <= around
    assert count_inverted(v, v * [1, 1, 0], f) == 8, "the faces that are not along z collapse"
    sliver = np.array([[0.0, 0, 0], [1, 0, 0], [0.5, 1e-6, 0]])  # a hull face over three collinear points
    triangle = np.array([[0, 1, 2]])
    flipped = sliver * [1, -1, 1]
    assert count_inverted(sliver, flipped, triangle) == 0, "a degenerate triangle has no orientation to lose"
    assert count_inverted(sliver * [1, 1e5, 1], flipped * [1, 1e5, 1], triangle) == 1


def test_network_shapes_and_checkpoint(tmp_path: Path):
    net = BasisNetwork(NetworkConfig())
    out = net(torch.zeros(2, 4096, 3), torch.zeros(2, 42, 3))
    assert out.shape == (2, 16, 42, 3)
    save_checkpoint(tmp_path / "w.pt", net, {"seed": 0})
    again, record = load_checkpoint(tmp_path / "w.pt")
    assert record == {"seed": 0}
    assert all(torch.equal(a, b) for a, b in zip(net.state_dict().values(), again.state_dict().values(), strict=True))
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ArtiaugError, match="artiaug pretrain"):
        load_checkpoint(tmp_path / "bad.pt")
    assert select_device("auto").type in ("cpu", "cuda")


def test_training_lowers_the_fitted_chamfer():
    pairs = prepare_pairs([(p.source, p.target) for p in make_corpus(16, seed=5)], 512, seed=0)
    net = BasisNetwork(NetworkConfig(points=512))
    config = TrainConfig(epochs=12, batch=8, lr=1e-3, loss_points=256)
    untouched = np.mean([chamfer(p.piece.points, p.target) for p in pairs])
    before = mean_fit(net, pairs, torch.device("cpu"), config)
    history = train(net, pairs, config, torch.device("cpu"))
    assert len(history.chamfer) == 12 and history.chamfer[-1] < history.chamfer[0]
    after = mean_fit(net, pairs, torch.device("cpu"), config)
    assert after < before < 0.5 * untouched


def test_fine_tuning_keeps_the_encoder():
    pairs = prepare_pairs([(p.source, p.target) for p in make_corpus(8, seed=6)], 512, seed=0)
    net = BasisNetwork(NetworkConfig(points=512))
    encoder = [t.clone() for t in net.encoder.state_dict().values()]
    decoder = [t.clone() for t in net.decoder.state_dict().values()]
    config = TrainConfig(epochs=3, batch=4, lr=1e-3, loss_points=256, freeze_encoder=True)
    before = mean_fit(net, pairs, torch.device("cpu"), config)
    train(net, pairs, config, torch.device("cpu"))
    assert all(torch.equal(a, b) for a, b in zip(encoder, net.encoder.state_dict().values(), strict=True))
    assert not all(torch.equal(a, b) for a, b in zip(decoder, net.decoder.state_dict().values(), strict=True))
    assert mean_fit(net, pairs, torch.device("cpu"), config) < before
    assert FINE_TUNE.freeze_encoder and not TrainConfig().freeze_encoder


def test_corpus_is_deterministic():
    a, b = make_corpus(3, seed=9), make_corpus(3, seed=9)
    for x, y in zip(a, b, strict=True):
        assert x.kind == y.kind and np.array_equal(x.target, y.target)
        assert isinstance(x.source, Hull)
