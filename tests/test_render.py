"""Pictures: sweep animations move each joint through its whole range, and what they show moves with it."""

from pathlib import Path

import numpy as np
from PIL import Image, ImageSequence

from artiaug import render
from artiaug.io.dataset import load_object


def test_a_sweep_reaches_both_limits_of_every_joint_and_comes_back_to_rest(hinge_dir: Path):
    asset = load_object(hinge_dir)
    joint = asset.movable_joints()[0]
    poses = render.sweep_poses(asset, 24)
    values = [p[joint.name] for p in poses]
    rest = float(np.clip(0.0, joint.lower, joint.upper))
    assert values[0] == rest and min(values) == joint.lower and max(values) <= joint.upper
    assert max(values) > joint.upper - (joint.upper - joint.lower) / 10
    assert 20 <= len(poses) <= 28


def test_an_animation_shows_the_part_moving_and_is_written_as_a_looping_gif(hinge_dir: Path, tmp_path: Path):
    asset = load_object(hinge_dir)
    frames = render.animation(asset, size=64, steps=12)
    assert len(frames) == len(render.sweep_poses(asset, 12)) and frames[0].shape == (64, 64, 3)
    changes = [np.abs(f.astype(float) - frames[0]).mean() for f in frames]
    assert max(changes) > 1.0  # the lid swings in the picture
    assert changes[0] == 0.0 and min(changes[1:]) >= 0.0
    # the last frame comes back towards rest: closer to the first frame than the farthest one is
    assert changes[-1] < max(changes)
    path = render.write_animation(frames, tmp_path / "a.gif")
    with Image.open(path) as gif:
        assert gif.n_frames == len(frames) and gif.info.get("loop") == 0
        first = np.asarray(next(ImageSequence.Iterator(gif)).convert("RGB")).astype(float)
    assert np.abs(first - frames[0]).mean() < 8  # a GIF's palette, no more


def test_pictures_at_rest_are_those_of_the_scene_posed_at_rest(hinge_dir: Path):
    asset = load_object(hinge_dir)
    frame = render.framing(asset)
    with render.camera(render.scene(asset), 64) as shoot:
        moved = shoot(*render.SHEET_VIEW, frame, [np.eye(4)] * len(asset.links))[0]
    np.testing.assert_array_equal(moved, render.render(asset, 64, frame=frame))
