"""What the sweep allows and what it does not: a hinge barrel turning in its knuckle, a new contact as deep
elsewhere on the same two bodies, a buried part, a rest pose outside the limits, a part that jams."""

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest

from artiaug.asset import Asset, Joint, Link
from artiaug.demo import make_demo_asset
from artiaug.demo.texture import write_texture
from artiaug.errors import ArtiaugError
from artiaug.io.export import write_asset
from artiaug.settings import load_settings
from artiaug.simready import SimReadyConfig, convex_hull, make_sim_ready
from artiaug.stages.sample import piece_thickness
from artiaug.validate import AssetReport, ValidateConfig, validate_asset
from artiaug.validate.memory import piece_model
from artiaug.validate.run import dynamics, excesses, model_diagonal

CONFIG = ValidateConfig(pybullet=False)
R, DEPTH = 0.02, 0.008  # barrel radius; how deep the barrel sits in its knuckle, metres


def _box(lo, hi):
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return convex_hull(corners, 1e-4)


def _half_barrel(start: float):
    """Half a cylinder of radius R about the z axis, from angle ``start`` over pi."""
    angles = np.linspace(start, start + np.pi, 13)
    ring = np.stack([R * np.cos(angles), R * np.sin(angles), np.zeros_like(angles)], axis=1)
    return convex_hull(np.concatenate([ring, ring + np.array([0.0, 0.0, 0.04])]), 1e-4)


def _hinge(lower: float, upper: float, arm: bool) -> tuple[Asset, list, list[str]]:
    """A lid on a hinge about z: its barrel (two halves) sits DEPTH deep in a knuckle (two blocks) at rest;
    with ``arm``, the lid also has an arm that swings into a wall of the base, as deep, at -pi/2."""
    pieces = [_half_barrel(-np.pi / 2), _half_barrel(np.pi / 2),  # lid: barrel halves at +x and -x
              _box((R - DEPTH, -0.03, 0), (0.05, 0.03, 0.04)), _box((-0.05, -0.03, 0), (DEPTH - R, 0.03, 0.04))]
    owner = ["lid", "lid", "base", "base"]
    if arm:
        pieces += [_box((-0.005, 0.06, 0), (0.005, 0.15, 0.04)), _box((0.15 - DEPTH, -0.05, 0), (0.2, 0.05, 0.04))]
        owner += ["lid", "base"]
    joint = Joint("hinge", "revolute", "base", "lid", np.eye(4), np.array([0.0, 0.0, 1.0]), lower, upper)
    return Asset("hinge", {"base": Link("base"), "lid": Link("lid")}, [joint]), pieces, owner


def _failing(asset, pieces, owner) -> list[tuple[str, str]]:
    """The piece pairs (by link) whose new penetration exceeds the tolerance, over the whole sweep."""
    pm = piece_model(asset, pieces, owner)
    data = mujoco.MjData(pm.model)
    mujoco.mj_kinematics(pm.model, data)
    tol = CONFIG.tolerance * model_diagonal(pm.model, data)
    return sorted({tuple(sorted(int(pm.geom_piece[g]) for g in e.contact.geoms))
                   for e in excesses(pm.model, CONFIG) if e.new > tol})


def test_a_hinge_barrel_turning_in_its_knuckle_borrows_the_rest_depth():
    asset, pieces, owner = _hinge(-np.pi, np.pi, arm=False)
    assert _failing(asset, pieces, owner) == []  # each barrel half meets the other block, as deep


def test_a_new_contact_as_deep_elsewhere_on_the_same_bodies_fails():
    asset, pieces, owner = _hinge(-np.pi / 2, 0.0, arm=True)
    pm = piece_model(asset, pieces, owner)
    data = mujoco.MjData(pm.model)
    mujoco.mj_kinematics(pm.model, data)
    assert DEPTH > 2 * CONFIG.tolerance * model_diagonal(pm.model, data)
    assert _failing(asset, pieces, owner) == [(4, 5)]  # the arm in the wall; the barrel still passes


def test_the_rest_pose_is_the_stored_pose_even_where_the_limits_exclude_it():
    """Limits [-pi/2 - 0.2, -pi/2] start the lid with its arm in the wall: measured from there, the contact
    would be allowed; measured from the stored pose (0), it is new."""
    asset, pieces, owner = _hinge(-np.pi / 2 - 0.2, -np.pi / 2, arm=True)
    assert (4, 5) in _failing(asset, pieces, owner)


def test_the_barrel_does_not_jam_the_driven_lid_but_the_arm_does():
    for arm, jams in ((False, False), (True, True)):
        asset, pieces, owner = _hinge(-np.pi / 2 - 0.3, 0.5, arm)
        pm = piece_model(asset, pieces, owner)
        report = AssetReport(path="hinge")
        data = mujoco.MjData(pm.model)
        mujoco.mj_kinematics(pm.model, data)
        report.diagonal = model_diagonal(pm.model, data)
        dynamics(pm.model, CONFIG, report)
        check = report.check("dynamics")
        assert check.passed != jams, check.detail
        if jams:
            assert "hinge driven to lower" in check.detail and "stopped at" in check.detail


def _export(asset, pieces, owner, folder: Path) -> Path:
    frames = asset.link_transforms()
    collisions: dict = {name: [] for name in asset.links}
    for hull, link in zip(pieces, owner, strict=True):
        collisions[link].append(type(hull)(hull.vertices - frames[link][:3, 3], hull.faces))
    return write_asset(make_sim_ready(asset, SimReadyConfig(), collisions=collisions), folder)


def test_a_part_buried_in_its_parent_fails_against_its_reference(tmp_path: Path):
    """A box 10% of the diagonal inside the base, on a short prismatic joint: without a reference the
    burial is reported at rest; against the reference it was made from, it fails."""
    base = _box((0, 0, 0), (0.3, 0.3, 0.1))

    def object_with(offset: float) -> tuple[Asset, list, list[str]]:
        box = _box((0.1, 0.1, 0.1 - offset), (0.2, 0.2, 0.2 - offset))
        slide = Joint("slide", "prismatic", "base", "box", np.eye(4), np.array([0.0, 0.0, 1.0]), 0.0, 0.01)
        return Asset("buried", {"base": Link("base"), "box": Link("box")}, [slide]), [base, box], ["base", "box"]

    reference = _export(*object_with(0.0), tmp_path / "reference")
    buried = _export(*object_with(0.05), tmp_path / "buried")
    alone = validate_asset(buried, CONFIG)  # no reference: deeper than any hinge of the shared originals
    assert max(alone.rest_contacts.values()) > 0.1 and not alone.check("rest").passed, alone.summary()
    assert not alone.passed and alone.check("sweep").passed
    against = validate_asset(buried, CONFIG, reference=reference)
    assert not against.passed and not against.check("rest").passed
    assert against.start_failures[0].fraction > 0.1
    assert validate_asset(reference, CONFIG, reference=reference).passed



def test_a_part_lifted_off_what_it_rests_on_fails_the_seat_check_against_its_reference(tmp_path: Path):
    """A box resting 5 mm deep in its base, on a short slide: raised 3 cm, 2.5 cm clear of it (5% of the
    diagonal), it penetrates nothing, so only the seat check sees it; 2 mm clear, within the tolerance,
    it passes; without a reference there is nothing to be seated against."""
    base = _box((0, 0, 0), (0.3, 0.3, 0.1))

    def object_with(lift: float) -> tuple[Asset, list, list[str]]:
        box = _box((0.1, 0.1, 0.095 + lift), (0.2, 0.2, 0.195 + lift))
        slide = Joint("slide", "prismatic", "base", "box", np.eye(4), np.array([1.0, 0.0, 0.0]), 0.0, 0.01)
        return Asset("seated", {"base": Link("base"), "box": Link("box")}, [slide]), [base, box], ["base", "box"]

    reference = _export(*object_with(0.0), tmp_path / "reference")
    lifted = _export(*object_with(0.03), tmp_path / "lifted")
    against = validate_asset(lifted, CONFIG, reference=reference)
    assert not against.passed and not against.check("seat").passed, against.summary()
    assert [c.name for c in against.checks if not c.passed] == ["seat"]
    assert against.seats["box|world"] == pytest.approx(0.025 / against.diagonal, rel=0.05)
    near = validate_asset(_export(*object_with(0.007), tmp_path / "near"), CONFIG, reference=reference)
    assert near.passed and 0.0 < near.seats["box|world"] < CONFIG.tolerance, near.summary()
    assert validate_asset(reference, CONFIG, reference=reference).seats == {"box|world": 0.0}
    alone = validate_asset(lifted, CONFIG)
    assert alone.passed and alone.check("seat") is None and not alone.seats
    off = validate_asset(lifted, dataclasses.replace(CONFIG, seat=False), reference=reference)
    assert off.passed and off.check("seat") is None


def test_sampled_pieces_are_thickened_by_a_share_of_the_diagonal_not_a_fixed_length(tmp_path: Path):
    settings = load_settings("Scissors")
    rng = np.random.default_rng(0)
    demo = make_demo_asset("Scissors", rng, write_texture(tmp_path / "t.png", rng))
    assert piece_thickness(settings, demo) == pytest.approx(settings.decompose.min_thickness * demo.bbox_diagonal())
    assert piece_thickness(settings, demo) < 1e-3 < settings.decompose.min_thickness  # a share, not 2 mm


def _lid(sunk: float) -> tuple[Asset, list, list[str]]:
    """A lid lying ``sunk`` metres deep in its base, at the lower stop of a hinge behind the base that lifts it."""
    pieces = [_box((0, 0, -0.03), (0.2, 0.2, 0)), _box((0, 0, -sunk), (0.2, 0.2, 0.01 - sunk))]
    origin = np.eye(4)
    origin[:3, 3] = (0.0, -0.05, 0.0)
    joint = Joint("hinge", "revolute", "base", "lid", origin, np.array([1.0, 0.0, 0.0]), 0.0, np.pi / 2)
    return Asset("lid", {"base": Link("base"), "lid": Link("lid")}, [joint]), pieces, ["base", "lid"]


def test_a_part_resting_at_its_stop_deeper_than_the_reference_settles_where_contact_ends():
    """The sample's lid sinks 8 mm into its base at rest, its reference's 1 mm: the rest (and the stop with
    it) moves into the range until the lid lies no deeper than the reference's, and no further."""
    from artiaug.validate.run import start_depths
    from artiaug.validate.trim import settle

    reference = start_depths(piece_model(*_lid(0.001)).model, CONFIG)
    asset, pieces, owner = _lid(0.008)
    pm = piece_model(asset, pieces, owner)
    assert excesses(pm.model, CONFIG, reference, sweeps=False)  # the rest check fails
    settled_asset, moved, settled = settle(asset, pieces, owner, CONFIG, reference)
    value = settled["hinge"]
    assert 0.0 < value <= 0.1 * np.pi / 2
    joint = settled_asset.joint("hinge")
    assert (joint.lower, joint.upper) == pytest.approx((0.0, np.pi / 2 - value))
    motion = asset.repose_motion("hinge", value)
    np.testing.assert_allclose(moved[1].vertices, pieces[1].vertices @ motion[:3, :3].T + motion[:3, 3])
    np.testing.assert_allclose(moved[0].vertices, pieces[0].vertices)
    after = piece_model(settled_asset, moved, owner).model
    data = mujoco.MjData(after)
    mujoco.mj_kinematics(after, data)
    assert not excesses(after, CONFIG, reference, 0.5 * CONFIG.tolerance * model_diagonal(after, data), sweeps=False)
    shy, _, _ = settle(asset, pieces, owner, CONFIG, reference, steps=20)  # a finer step stops no later
    assert shy.joint("hinge").upper >= joint.upper


def _eyeglasses() -> tuple[Asset, list, list[str]]:
    """A front and two legs hinged behind its ends, each folding flat behind it across the middle: either
    leg folds clear of the front, but the two legs folded together lie through each other."""
    front = _box((-0.1, -0.01, 0.0), (0.1, 0.0, 0.04))
    legs, joints = [], []
    for name, x, lower, upper in (("left", -0.1, -np.pi / 2, 0.0), ("right", 0.1, 0.0, np.pi / 2)):
        legs.append(_box((x - 0.005, 0.02, 0.0), (x + 0.005, 0.17, 0.04)))
        origin = np.eye(4)
        origin[:3, 3] = (x, 0.015, 0.0)
        joints.append(Joint(name, "revolute", "front", name, origin, np.array([0.0, 0.0, 1.0]), lower, upper))
    links = {n: Link(n) for n in ("front", "left", "right")}
    return Asset("glasses", links, joints), [front, *legs], ["front", "left", "right"]


def test_a_contact_only_when_two_legs_fold_trims_one_leg_or_is_left_out_by_the_setting():
    """``others = "limits"``: the sweep of each leg with the other folded finds the legs through each
    other (never with the other at rest), and trimming gives up range on one leg only, as little as
    clears the other's fold; ``others = "rest"``: that combination is not swept, and both legs keep their ranges."""
    from artiaug.validate.trim import trim_limits

    asset, pieces, owner = _eyeglasses()
    pm = piece_model(asset, pieces, owner)
    data = mujoco.MjData(pm.model)
    mujoco.mj_kinematics(pm.model, data)
    tol = CONFIG.tolerance * model_diagonal(pm.model, data)
    found = [e for e in excesses(pm.model, CONFIG) if e.new > tol]
    assert found and all(e.context != "rest" for e in found)
    trimmed = trim_limits(asset, pieces, owner, CONFIG)
    assert len(trimmed) == 1
    (name, (lower, upper)), = trimmed.items()
    joint = asset.joint(name)
    assert 0.0 < (upper - lower) / (joint.upper - joint.lower) < 1.0  # short of where it crosses the other's path
    after = piece_model(asset.with_limits(trimmed), pieces, owner).model
    assert not [e for e in excesses(after, CONFIG) if e.new > tol]

    rest_only = dataclasses.replace(CONFIG, others="rest")
    assert not [e for e in excesses(pm.model, rest_only) if e.new > tol]
    assert trim_limits(asset, pieces, owner, rest_only) == {}


def test_a_trim_at_a_share_of_the_tolerance_stops_where_contact_reaches_that_share():
    """The lid's arm swings into the base's wall towards -pi/2, deeper the further it turns: a trim at
    the tolerance ends the range where the last state is within it; at half the tolerance (the
    correction's margin) it ends sooner, with every state of the narrower sweep within half. A range
    that passes is kept whole, however near the tolerance its contact comes."""
    from artiaug.validate.trim import trim_limits

    asset, pieces, owner = _hinge(-np.pi / 2, 0.0, arm=True)
    pm = piece_model(asset, pieces, owner)
    data = mujoco.MjData(pm.model)
    mujoco.mj_kinematics(pm.model, data)
    tol = CONFIG.tolerance * model_diagonal(pm.model, data)
    lowers = {}
    for share in (1.0, 0.5):
        trimmed = trim_limits(asset, pieces, owner, CONFIG, share=share)
        lower, upper = trimmed["hinge"]
        assert upper == 0.0 and -np.pi / 2 < lower < 0.0
        after = piece_model(asset.with_limits(trimmed), pieces, owner).model
        deepest = max((e.new for e in excesses(after, CONFIG) if not e.start), default=0.0)
        assert 0.0 < deepest <= share * tol
        lowers[share] = lower
    assert lowers[1.0] < lowers[0.5]  # half the tolerance is reached sooner
    passing = asset.with_limits({"hinge": (lowers[1.0], 0.0)})
    after = piece_model(passing, pieces, owner).model
    assert max(e.new for e in excesses(after, CONFIG) if not e.start) > 0.5 * tol
    assert trim_limits(passing, pieces, owner, CONFIG, share=0.5) == {}
    settings = load_settings("Scissors")
    assert settings.trim_share == settings.correct.margin
    assert dataclasses.replace(settings, trim_margin=False).trim_share == 1.0
    assert dataclasses.replace(settings, correct=dataclasses.replace(settings.correct, enabled=False)).trim_share == (
        settings.correct.margin)  # a draw with correction off starts from the same reference


def test_an_unknown_state_of_the_other_joints_is_a_clear_error():
    with pytest.raises(ArtiaugError, match="limits or rest"):
        ValidateConfig(others="folded")
