"""The physics term L_phy: exact offset gradients on a lid that swings into a post, and its pull in training."""


import numpy as np
import pytest
import torch

from artiaug.compose import compose, layout
from artiaug.correct import Kinematics, depth_gradients
from artiaug.deform.corpus import make_corpus
from artiaug.deform.network import BasisNetwork, NetworkConfig
from artiaug.deform.train import TrainConfig, predict_bases, prepare_pairs, train
from artiaug.io.dataset import load_object
from artiaug.physics import ShotPhysics
from artiaug.validate import ValidateConfig
from artiaug.validate.memory import piece_model
from artiaug.validate.run import deepest_by_state, excesses
from tests.conftest import HINGE_URDF, one_piece_per_visual, write_hinge
from tests.test_correct import POST

CONFIG = ValidateConfig(pybullet=False)


@pytest.fixture(scope="module")
def shot(tmp_path_factory: pytest.TempPathFactory) -> ShotPhysics:
    """The hinge with the post in the lid's sweep, one convex piece per visual, each caged."""
    urdf = HINGE_URDF.replace('<link name="body">\n', '<link name="body">\n    ' + POST + "\n")
    asset = load_object(write_hinge(tmp_path_factory.mktemp("post") / "post", urdf))
    return ShotPhysics.build(layout(asset, *one_piece_per_visual(asset)), 1e-3, CONFIG)


def test_offset_gradients_match_the_correction_s(shot: ShotPhysics):
    """Contracted with any offset directions, the (C, 3) gradients are the depth gradients of the linear
    family those directions span, which correction computes its own way."""
    rng = np.random.default_rng(0)
    shape = shot.field.cages.shape
    directions = [rng.normal(scale=0.01, size=shape) for _ in range(3)]
    offsets = directions[0]

    def displace(theta: np.ndarray) -> list[np.ndarray]:
        return shot.field.displacements(sum(t * d for t, d in zip(theta, directions, strict=True)))

    asset, pieces = compose(shot.lay, shot.field.displacements(offsets), shot.thickness, visuals=False)
    pm = piece_model(asset, pieces, shot.lay.piece_link)
    found = deepest_by_state(excesses(pm.model, CONFIG, shot.reference))
    assert found, "the lid must swing into the post"
    theirs = depth_gradients(pm, shot.lay, Kinematics.of(shot.lay, displace, 3), np.array([1.0, 0.0, 0.0]), found)
    ours = shot.kinematics.gradients(pm, shot.lay, offsets, found)
    along = np.stack([np.einsum("ecd,cd->e", ours, d.reshape(-1, 3)) for d in directions], axis=1)
    assert np.abs(theirs).max() > 0
    np.testing.assert_allclose(along, theirs, atol=1e-12 * np.abs(theirs).max() + 1e-15)


def test_a_step_down_the_gradient_lowers_the_penetration(shot: ShotPhysics):
    zero = np.zeros(shot.field.cages.shape)
    value, grad = shot.energy(zero)
    assert value > 0 and np.abs(grad).max() > 0
    step = 0.2 * value / float((grad**2).sum())  # a fifth of the way to zero, were it linear
    lower, _ = shot.energy(zero - step * grad)
    assert lower < value
    higher, _ = shot.energy(zero + step * grad)
    assert higher > value


def test_the_physics_term_pulls_the_bases():
    """A linear physics term L = sum_p <G_p, offsets_p> lowers, over an epoch of theta-steps, the offsets
    that the epoch's coefficients make along G several times more than training without it moves them."""
    pairs = prepare_pairs([(p.source, p.target) for p in make_corpus(8, seed=7)], 512, seed=0)
    rng = np.random.default_rng(1)
    direction = rng.normal(size=(len(pairs), 42, 3))
    seen: list[tuple[np.ndarray, np.ndarray]] = []

    def linear(bases: np.ndarray, z: np.ndarray) -> tuple[float, np.ndarray]:
        seen.append((bases, z))
        return float((direction * np.einsum("pk,pkvd->pvd", z, bases)).sum()), direction

    def drop(weight: float) -> float:
        torch.manual_seed(0)
        net = BasisNetwork(NetworkConfig(points=512))
        history = train(net, pairs, TrainConfig(epochs=1, batch=4, loss_points=256, physics=weight),
                        torch.device("cpu"), physics=linear)
        assert len(history.physics) == (1 if weight else 0)
        bases, z = seen[-1]
        after = predict_bases(net, [p.piece for p in pairs], torch.device("cpu"))
        return float((direction * np.einsum("pk,pkvd->pvd", z, bases - after)).sum())

    pulled = drop(1.0)
    assert len(seen) == 1
    seen.append(seen[0])  # the plain run's coefficients: the same first z-step
    assert pulled > 5 * abs(drop(0.0)) > 0
