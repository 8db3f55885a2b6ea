import numpy as np
import pytest

from artiaug.errors import ArtiaugError
from artiaug.synchronize import SyncConfig, fit_code_model, synchronize


def _problem(seed: int = 0, m: int = 6, k: int = 16, d: int = 3, n: int = 8, noise: float = 0.0):
    rng = np.random.default_rng(seed)
    bases = rng.normal(size=(m, 126, k))
    maps = rng.normal(size=(m, k, d))
    codes = rng.normal(size=(n, d))
    y = np.einsum("mkd,id->imk", maps, codes) + noise * rng.normal(size=(n, m, k))
    return bases, y


def test_recovers_a_low_rank_problem_exactly_up_to_the_gauge():
    bases, y = _problem()
    out = synchronize(bases, y, SyncConfig(code_dim=3))
    assert out.codes.shape == (8, 3) and out.maps.shape == (6, 16, 3)
    assert np.abs(np.einsum("mkd,id->imk", out.maps, out.codes) - y).max() < 1e-6
    assert out.residual.max() < 1e-5 and out.converged
    np.testing.assert_allclose(out.codes.T @ out.codes / 8, np.eye(3), atol=1e-9)  # gauge: whitened codes


def test_alternation_from_a_random_start_descends_to_the_optimum():
    bases, y = _problem(noise=0.05)
    best = synchronize(bases, y, SyncConfig(code_dim=3))
    start = np.random.default_rng(1).normal(size=(8, 3))
    out = synchronize(bases, y, SyncConfig(code_dim=3, iterations=500, tolerance=1e-12), initial=start)
    assert len(out.energy) > 3
    assert all(b <= a * (1 + 1e-9) for a, b in zip(out.energy, out.energy[1:], strict=False))  # never increases
    assert out.energy[-1] == pytest.approx(best.energy[-1], rel=1e-3)
    # the fit is better than using each object's own coefficients through a rank-3 bottleneck at random
    assert out.energy[-1] < out.energy[0]


def test_full_size_codes_reproduce_every_training_object():
    bases, y = _problem(d=5, n=5, noise=0.1)
    out = synchronize(bases, y)  # D = min(K, n) = 5: exact
    for i in range(5):
        np.testing.assert_allclose(out.coefficients(out.codes[i]), y[i], atol=1e-6)


def test_bad_shapes_and_nan_are_errors():
    bases, y = _problem()
    with pytest.raises(ArtiaugError, match="do not agree"):
        synchronize(bases, y[:, :3])
    y[0, 0, 0] = np.nan
    with pytest.raises(ArtiaugError, match="not finite"):
        synchronize(bases, y)


def test_code_model_is_regularised_and_seeded():
    codes = np.random.default_rng(0).normal(size=(4, 4))  # as many codes as dimensions
    model = fit_code_model(codes, SyncConfig(components=2, covariance_reg=0.05), seed=0)
    assert np.isclose(model.weights.sum(), 1.0)
    assert all(np.linalg.eigvalsh(c).min() >= 0.05 - 1e-9 for c in model.covariances)
    a = model.sample(2000, np.random.default_rng(3))
    b = model.sample(2000, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(a.mean(axis=0), model.weights @ model.means, atol=0.15)


def test_no_deformation_at_all_gives_zero_maps_not_nan():
    bases, y = _problem()
    out = synchronize(bases, np.zeros_like(y))
    assert np.isfinite(out.codes).all() and not out.maps.any() and out.converged
    np.testing.assert_array_equal(out.coefficients(out.codes[0]), 0.0)


def test_only_the_pieces_no_other_member_has_are_carried():
    """Reference "a" with members b and c and three pieces: piece 1 is absent from b only (it has a shape
    of its own, from a and c), piece 2 from b and c (no member but the reference has it: carried)."""
    from artiaug.stages.sync import Reference
    from artiaug.synchronize import CodeModel

    present = np.ones((3, 3), bool)
    present[1, 1] = present[1:, 2] = False
    model = CodeModel(np.ones(1), np.zeros((1, 3)), np.eye(3)[None])
    ref = Reference("a", ["a", "b", "c"], np.zeros((3, 16, 42, 3)), np.zeros((3, 42, 3)), np.zeros((80, 3), int),
                    np.zeros((3, 3)), np.ones(3), np.zeros((3, 3, 16)), np.zeros((3, 16, 3)), np.zeros((3, 3)),
                    model, present=present)
    assert ref.carried() == [2]
    alone = Reference("a", ["a"], *[np.zeros(0)] * 5, np.zeros((1, 3, 16)), np.zeros((3, 16, 3)), np.zeros((1, 3)),
                      model)
    assert alone.carried() == [] and alone.present.all()  # nothing to compare with: nothing is carried


def test_a_piece_a_member_lacks_moves_there_with_the_piece_it_sits_on():
    """A stud sits on a slab of the same link; a member has the slab but nothing of the stud. Towards that
    member the slab moves by a translation, and the stud's target is its samples moved by the same
    translation (the slab's field carries it); a piece alone on its link has no such target."""
    import trimesh

    from artiaug.deform.fit import prepare_piece
    from artiaug.simready import convex_hull
    from artiaug.stages.sync import carried_target

    def box(lo, hi):
        return convex_hull(trimesh.creation.box(bounds=[lo, hi]).vertices, 1e-6)

    hulls = [box([0, 0, 0], [1, 1, 0.2]), box([0.4, 0.4, 0.2], [0.6, 0.6, 0.3]), box([3, 0, 0], [4, 1, 1])]
    rng = np.random.default_rng(0)
    prepared = [prepare_piece(h, 256, rng) for h in hulls]
    bases = np.zeros((3, 3, 42, 3))
    for k in range(3):
        bases[:, k, :, k] = 1.0  # coefficient k moves every cage vertex along axis k (normalised units)
    shift = np.array([0.01, -0.02, 0.03])
    y = np.zeros((3, 3))
    y[0] = shift / prepared[0].frame.scale
    links = np.array([0, 0, 1])
    target = carried_target(1, prepared, bases, y, np.array([True, False, True]), hulls, links, blend=0.1)
    frame = prepared[1].frame
    moved = frame.to_metres(target) - frame.to_metres(prepared[1].points)
    np.testing.assert_allclose(moved, np.broadcast_to(shift, moved.shape), atol=1e-9)
    assert carried_target(2, prepared, bases, y, np.array([True, True, False]), hulls, links, blend=0.1) is None
