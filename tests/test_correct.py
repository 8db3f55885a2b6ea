"""Physics-aware correction on a lid that swings into a post: exact depth gradients, a cleared sweep."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from artiaug.compose import compose, layout, scaling_displacements
from artiaug.correct import CollisionField, CorrectConfig, Corrector, Kinematics, depth_gradients
from artiaug.io.dataset import load_object
from artiaug.validate import ValidateConfig
from artiaug.validate.memory import piece_model
from artiaug.validate.run import excesses, excesses_until, geom_contacts
from tests.conftest import HINGE_URDF, one_piece_per_visual, write_hinge

CONFIG = ValidateConfig(pybullet=False)
POST = ('<visual name="post-3"><origin xyz="0.01 0.125 0.09"/><geometry>'
        '<mesh filename="textured_objs/box.obj" scale="0.02 0.08 0.02"/></geometry></visual>')
"""A post that the lid's far end runs into near the top edge: the lid clears it a fifth narrower."""


@pytest.fixture(scope="module")
def post(tmp_path_factory: pytest.TempPathFactory):
    """The hinge with :data:`POST` in the lid's sweep, one convex piece per visual, and a family that
    scales each link along each axis (θ: the six scale factors less one)."""
    urdf = HINGE_URDF.replace('<link name="body">\n', '<link name="body">\n    ' + POST + "\n")
    asset = load_object(write_hinge(tmp_path_factory.mktemp("post") / "post", urdf))
    pieces, owner = one_piece_per_visual(asset)
    lay = layout(asset, pieces, owner)
    names = [n for n in asset.links if asset.links[n].visuals]

    def displace(theta: np.ndarray) -> list[np.ndarray]:
        return scaling_displacements(lay, {n: 1.0 + theta[3 * i:3 * i + 3] for i, n in enumerate(names)})

    return lay, displace, 3 * len(names)


def _model(lay, displace, theta):
    asset, pieces = compose(lay, displace(theta), 1e-3, visuals=False)
    return piece_model(asset, pieces, lay.piece_link)


def test_depth_gradients_match_finite_differences(post):
    lay, displace, params = post
    theta = np.zeros(params)
    pm = _model(lay, displace, theta)
    found = excesses(pm.model, CONFIG)
    assert found, "the lid must swing into the post"
    deepest = max(found, key=lambda e: e.contact.depth)
    [grad] = depth_gradients(pm, lay, Kinematics.of(lay, displace, params), theta, [deepest])
    assert np.abs(grad).max() > 0
    h = 1e-5
    for k in range(params):
        depths = []
        for sign in (1.0, -1.0):
            moved = _model(lay, displace, theta + sign * h * np.eye(params)[k])
            data = __import__("mujoco").MjData(moved.model)
            depths.append(geom_contacts(moved.model, data, deepest.qpos)[deepest.contact.geoms].depth)
        numeric = (depths[0] - depths[1]) / (2 * h)
        assert grad[k] == pytest.approx(numeric, rel=0.05, abs=1e-4 * np.abs(grad).max()), k


def test_correction_clears_the_sweep_by_moving_the_parameters_only(post, tmp_path: Path):
    lay, displace, params = post
    corrector = Corrector.build(lay, displace, params, CONFIG, 1e-3, CorrectConfig(steps=20),
                                admissible=lambda theta: bool(np.all(theta > -0.5)))  # no link below half size
    limits = {"hinge": (-1.5, 0.0)}
    result = corrector.correct(np.zeros(params), limits)
    assert result.excess[0] > CONFIG.tolerance  # the post is deep in the lid's way at first
    assert result.clear and result.iterations > 0
    assert result.energy[1] == 0.0 < result.energy[0]
    assert np.all(result.params > -0.5)
    assert all(b < a for a, b in zip(result.history, result.history[1:], strict=False))  # every step lowers E
    # the exported sample of the corrected parameters passes the sweep with the post still there
    asset, pieces = compose(lay, displace(result.params), 1e-3, limits=limits)
    pm = piece_model(asset, pieces, lay.piece_link)
    diagonal = lay.asset.bbox_diagonal()
    assert not [e for e in excesses(pm.model, CONFIG) if e.new > CONFIG.tolerance * diagonal]
    assert len(asset.links["body"].visuals) == 2


def test_where_the_contact_normals_mislead_the_steps_the_probe_of_the_energy_still_clears(post, monkeypatch):
    """MuJoCo's contact normal is not always the penetration direction: with every Gauss-Newton
    direction turned the wrong way, the steps alone stall, and the forward-difference probe of the
    energy MuJoCo measures clears the sweep."""
    import artiaug.correct as correct

    lay, displace, params = post
    exact = correct.depth_gradients
    monkeypatch.setattr(correct, "depth_gradients", lambda *args: -exact(*args))
    limits = {"hinge": (-1.5, 0.0)}
    admissible = lambda theta: bool(np.all(theta > -0.5))  # noqa: E731
    stalled = Corrector.build(lay, displace, params, CONFIG, 1e-3, CorrectConfig(steps=20, probe=0.0, retreat=0),
                              admissible=admissible).correct(np.zeros(params), limits)
    assert not stalled.clear and stalled.iterations == 0
    probed = Corrector.build(lay, displace, params, CONFIG, 1e-3, CorrectConfig(steps=20, retreat=0),
                             admissible=admissible).correct(np.zeros(params), limits)
    assert probed.clear and probed.iterations > 0 and probed.energy[1] == 0.0
    assert all(b < a for a, b in zip(probed.history, probed.history[1:], strict=False))


def test_a_sample_already_clear_is_left_as_it_is(post):
    lay, displace, params = post
    corrector = Corrector.build(lay, displace, params, CONFIG, 1e-3)
    result = corrector.correct(np.zeros(params), {"hinge": (-0.05, 0.0)})  # stops short of the post
    assert result.clear and result.iterations == 0
    assert np.array_equal(result.params, np.zeros(params))


def test_pulled_towards_the_draw_the_correction_changes_the_shape_less(post):
    """Six draws of the family, each swinging the lid into the post: corrected with every step pulled
    towards the drawn θ (``anchor``), each clears the sweep and moves the shape, in the metric of
    vertex displacement, no further than without the pull, and less over the six."""
    lay, displace, params = post
    limits = {"hinge": (-1.5, 0.0)}
    admissible = lambda theta: bool(np.all(theta > -0.5))  # noqa: E731
    rng = np.random.default_rng(0)
    moved = {True: [], False: []}
    for _ in range(6):
        drawn = rng.uniform(-0.15, 0.15, params)
        for anchor in (True, False):
            corrector = Corrector.build(lay, displace, params, CONFIG, 1e-3, CorrectConfig(steps=20, anchor=anchor),
                                        admissible=admissible)
            result = corrector.correct(drawn, limits)
            assert result.excess[0] > CONFIG.tolerance and result.clear and result.scale == 1.0
            change = result.params - drawn
            moved[anchor].append(float(change @ corrector.kinematics.metric @ change))
    assert all(a <= b * (1 + 1e-9) for a, b in zip(moved[True], moved[False], strict=True))
    assert sum(moved[True]) < 0.9 * sum(moved[False])


@pytest.mark.parametrize("damping", [1.0, 10.0])
def test_a_pull_that_holds_the_steps_short_of_clear_is_relaxed_until_they_clear(post, damping: float):
    """A pull towards the draw heavier than the default balances the lid's contact with the post short
    of clearing it: held fixed, the steps stall with energy left; relaxed as they stall, they go on
    to a clear code, every step lowering the energy."""
    lay, displace, params = post
    limits = {"hinge": (-1.5, 0.0)}
    admissible = lambda theta: bool(np.all(theta > -0.5))  # noqa: E731
    results = {relax: Corrector.build(lay, displace, params, CONFIG, 1e-3,
                                      CorrectConfig(steps=10, damping=damping, relax=relax, retreat=0, probe=0.0),
                                      admissible=admissible).correct(np.zeros(params), limits)
               for relax in (1.0, 0.1)}
    assert not results[1.0].clear and results[1.0].energy[1] > 0
    assert results[0.1].clear and results[0.1].energy[1] == 0.0
    assert all(b < a for a, b in zip(results[0.1].history, results[0.1].history[1:], strict=False))


def test_a_retreat_goes_no_deeper_than_halfway_from_the_references_own_contact_to_the_tolerance(post):
    """The reference's lid grazes the post at its lower limit; a sample whose lid swings far into it,
    corrected by retreat alone, keeps the largest share of its range whose deepest contact is at most
    halfway from the reference's own to the tolerance."""
    lay, displace, params = post
    lay = replace(lay, asset=lay.asset.with_limits({"hinge": (-0.05, 0.0)}))
    diagonal = lay.asset.bbox_diagonal()
    own = max(e.new for e in excesses(_model(lay, displace, np.zeros(params)).model, CONFIG)) / diagonal
    assert 0.0 < own < CONFIG.tolerance
    config = CorrectConfig(steps=0, retreat=12, min_share=0.01)
    corrector = Corrector.build(lay, displace, params, CONFIG, 1e-3, config)
    result = corrector.correct(np.zeros(params), {"hinge": (-0.3, 0.0)})
    assert result.excess[0] > CONFIG.tolerance
    assert 0.01 < result.scale < 1.0 and -0.3 < result.limits["hinge"][0] < -0.05
    floor = max(config.margin * CONFIG.tolerance, 0.5 * (own + CONFIG.tolerance))
    assert own < result.excess[1] <= floor


def test_the_collision_field_moves_the_pieces_and_joints_exactly_as_the_whole_field(post):
    lay, displace, params = post
    field = CollisionField.of(lay, displace, params)
    theta = np.random.default_rng(0).uniform(-0.3, 0.3, params)
    limits = {"hinge": (-1.5, 0.0)}
    whole, whole_pieces = compose(lay, displace(theta), 1e-3, limits=limits, visuals=False)
    fast, fast_pieces = compose(lay, field(theta), 1e-3, limits=limits, visuals=False)
    for a, b in zip(whole_pieces, fast_pieces, strict=True):
        assert np.allclose(a.vertices, b.vertices, atol=1e-12)
    for ja, jb in zip(whole.joints, fast.joints, strict=True):
        assert np.allclose(ja.origin, jb.origin, atol=1e-12) and (ja.lower, ja.upper) == (jb.lower, jb.upper)
    assert any(np.abs(d).max() > 0 for d in displace(theta))  # the family does move them


def test_a_sweep_that_may_stop_finds_the_same_excesses_or_stops(post):
    """:func:`excesses_until` gives :func:`excesses`' list, in its order, whatever states it measures first,
    and stops where its caller no longer needs the rest."""
    lay, displace, params = post
    pm = _model(lay, displace, np.zeros(params))
    found = excesses(pm.model, CONFIG)
    assert found
    deep = frozenset((e.joint, e.context, e.value) for e in found[-2:])
    for first in (frozenset(), deep):
        again = excesses_until(pm.model, CONFIG, None, 0.0, lambda state: False, first)
        assert [(e.joint, e.value, e.contact.geoms, e.contact.depth) for e in again] == [
            (e.joint, e.value, e.contact.geoms, e.contact.depth) for e in found]
    seen = []

    def after_one(state: list) -> bool:
        seen.append(len(state))
        return bool(state)

    assert excesses_until(pm.model, CONFIG, None, 0.0, after_one, deep) is None
    assert seen[-1] > 0 and len(seen) < CONFIG.steps  # the deep states came first, and the sweep stopped there


SLAB_URDF = """<?xml version="1.0"?>
<robot name="slab">
  <link name="slab">
    <visual name="slab-1"><geometry><mesh filename="textured_objs/box.obj" scale="0.3 0.3 0.1"/></geometry></visual>
  </link>
  <link name="block">
    <visual name="block-2"><origin xyz="0.1 0.1 0.095"/>
      <geometry><mesh filename="textured_objs/box.obj" scale="0.1 0.1 0.1"/></geometry></visual>
  </link>
  <joint name="slide" type="prismatic">
    <axis xyz="1 0 0"/><parent link="slab"/><child link="block"/><limit lower="0" upper="0.05" effort="1" velocity="1"/>
  </joint>
</robot>
"""
"""A block resting 5 mm deep in a slab, sliding along it."""


def test_a_part_the_code_lifts_off_what_it_rests_on_is_corrected_back_onto_it(tmp_path: Path):
    """θ scales the block's height about its centre: at half height its bottom is 2 cm clear of the slab,
    it touches nothing, and only its seat fails; the seat's distance has the exact gradient (its bottom
    rises half the block's height per unit of θ), and correction grows the block back until it touches
    the slab again, within the margin."""
    asset = load_object(write_hinge(tmp_path / "slab", SLAB_URDF))
    pieces, owner = one_piece_per_visual(asset)
    lay = layout(asset, pieces, owner)

    def displace(theta: np.ndarray) -> list[np.ndarray]:
        return scaling_displacements(lay, {"block": np.array([1.0, 1.0, 1.0 + theta[0]])})

    corrector = Corrector.build(lay, displace, 1, CONFIG, 1e-3)
    drawn = np.array([-0.5])
    lifted = _model(lay, displace, drawn)
    [seat] = [e for e in excesses(lifted.model, CONFIG, corrector.reference) if e.seat]
    assert seat.contact.depth == pytest.approx(0.02, abs=1e-4)
    [grad] = depth_gradients(lifted, lay, Kinematics.of(lay, displace, 1), drawn, [seat])
    assert grad[0] == pytest.approx(-0.05, rel=1e-4)
    result = corrector.correct(drawn, {"slide": (0.0, 0.05)})
    target = CONFIG.tolerance * lay.asset.bbox_diagonal() * corrector.config.margin
    assert result.excess[0] > CONFIG.tolerance and result.clear and result.iterations > 0
    assert -0.005 - 0.05 * result.params[0] <= target * 1.1  # the bottom's gap: within the margin
    assert not [e for e in excesses(_model(lay, displace, result.params).model, CONFIG, corrector.reference)
                if e.new > CONFIG.tolerance * lay.asset.bbox_diagonal()]
