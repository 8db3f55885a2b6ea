"""Part fidelity on a real bucket: its wire handle stretched, bent, and pulled off its ears."""

import copy
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from artiaug.asset import Asset
from artiaug.fidelity import FormLimits, WireRange, asset_wire_form, joint_gaps, part_distortion
from artiaug.io.dataset import load_object

BUCKET = "100431"


@pytest.fixture(scope="module")
def bucket(shared_dataset: Path) -> Asset:
    asset = load_object(shared_dataset / BUCKET)
    assert [j.type for j in asset.joints if j.movable] == ["revolute"], "a bucket with one handle"
    return asset


def _handle(asset: Asset) -> tuple[str, str]:
    joint = next(j for j in asset.joints if j.movable)
    return joint.name, joint.child


def _moved(asset: Asset, link: str, move: Callable[[np.ndarray], np.ndarray]) -> Asset:
    """A copy of ``asset`` whose link ``link`` has every visual vertex moved by ``move`` ((N, 3) -> (N, 3))."""
    out = copy.deepcopy(asset)
    for visual in out.links[link].visuals:
        visual.mesh = visual.mesh.with_vertices(move(visual.mesh.vertices))
    return out


def _axis(asset: Asset, joint_name: str) -> tuple[np.ndarray, np.ndarray]:
    joint = asset.joint(joint_name)
    frame = asset.link_transforms()[joint.child]
    direction = frame[:3, :3] @ joint.axis
    return frame[:3, 3], direction / np.linalg.norm(direction)


def test_an_affine_stretch_is_no_distortion_and_keeps_the_handle_on_its_axis(bucket):
    joint, link = _handle(bucket)
    point, direction = _axis(bucket, joint)
    # stretched by a fifth along the axis (a wider bucket's wider handle), about a point of the axis
    stretch = np.eye(3) + 0.2 * np.outer(direction, direction)
    sample = _moved(bucket, link, lambda v: (v - point) @ stretch.T + point)
    assert part_distortion(bucket, sample)[link] < 1e-9
    assert joint_gaps(bucket, sample)[joint] < 1e-9
    assert part_distortion(bucket, bucket)[link] < 1e-9


def _kinked(bucket: Asset, height: float) -> Asset:
    """The bucket with a sharp bend of ``height`` x the handle's size at the middle of its span."""
    joint, link = _handle(bucket)
    point, direction = _axis(bucket, joint)
    size = np.linalg.norm(np.ptp(np.concatenate([v.mesh.vertices for v in bucket.links[link].visuals]), axis=0))

    def kink(v: np.ndarray) -> np.ndarray:
        along = (v - point) @ direction
        t = (along - along.min()) / np.ptp(along)  # 0 at one ear, 1 at the other
        bump = height * size * np.exp(-(((t - 0.5) / 0.05) ** 2))
        lift = np.cross(direction, [0.0, 0.0, 1.0]) if abs(direction[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        return v + bump[:, None] * lift / np.linalg.norm(lift)

    return _moved(bucket, link, kink)


def test_a_kinked_handle_is_distorted(bucket):
    _, link = _handle(bucket)
    kinked = part_distortion(bucket, _kinked(bucket, 0.08))[link]
    assert kinked > 0.01
    smooth = part_distortion(bucket, _moved(bucket, link, lambda v: v * 1.1))[link]
    assert smooth < 1e-9 < kinked


def test_a_handle_pulled_off_its_ears_has_a_gap(bucket):
    joint, link = _handle(bucket)
    _, direction = _axis(bucket, joint)
    away = np.cross(direction, [1.0, 0.0, 0.0]) if abs(direction[0]) < 0.9 else np.cross(direction, [0, 1.0, 0])
    away /= np.linalg.norm(away)
    shift = 0.05 * bucket.bbox_diagonal()
    pulled = _moved(bucket, link, lambda v: v + shift * away)
    gap = joint_gaps(bucket, pulled)[joint]
    assert 0.01 < gap <= 0.05 + 1e-9


def test_form_limits_hold_samples_to_the_shots_range(bucket):
    """Reconstructions bent up to 4% of the handle set the limit: a sample bent 2% passes, one bent 8%
    does not, and a gap within the tolerance is never held against a sample."""
    joint, link = _handle(bucket)
    limits = FormLimits.of(bucket, [_kinked(bucket, 0.04), _kinked(bucket, 0.01)], tolerance=0.01)
    assert limits.distortion[link] == pytest.approx(part_distortion(bucket, _kinked(bucket, 0.04))[link])
    assert limits.gaps[joint] == 0.01
    assert limits.beyond(part_distortion(bucket, _kinked(bucket, 0.02)), {joint: 0.005}) == []
    [why] = limits.beyond(part_distortion(bucket, _kinked(bucket, 0.08)), {joint: 0.0})
    assert why.startswith(f"{link} distortion")
    [why] = limits.beyond({}, {joint: 0.02})
    assert why.startswith(f"{joint} gap 0.020")


def test_a_wire_keeps_its_proportions_turned_about_its_hinge_and_its_range_holds_what_the_shots_span(bucket):
    """A handle's proportions (size against its bucket, arch over width) do not change as it turns about
    its hinge; a range spanned by the handle and a 10% taller one holds both and a 5% taller one, and
    not one twice as tall."""
    joint_name, link = _handle(bucket)
    body = [name for name in bucket.links if name != link and bucket.links[name].visuals]
    point, direction = _axis(bucket, joint_name)
    turn = np.linalg.qr(np.c_[direction, np.eye(3)[:, :2]])[0]  # an orthonormal frame whose first axis is the hinge's
    rotation = turn @ np.array([[1, 0, 0], [0, np.cos(0.7), -np.sin(0.7)], [0, np.sin(0.7), np.cos(0.7)]]) @ turn.T
    turned = _moved(bucket, link, lambda v: (v - point) @ rotation.T + point)
    np.testing.assert_allclose(asset_wire_form(turned, [link], body), asset_wire_form(bucket, [link], body),
                               rtol=1e-9)
    vertices = np.concatenate([v.mesh.vertices for v in bucket.links[link].visuals])
    rel = vertices - vertices.mean(axis=0)
    arch = np.linalg.svd(rel, full_matrices=False)[2][1]  # the handle's second principal axis

    def taller(k: float) -> Asset:
        return _moved(bucket, link, lambda v: v + (k - 1.0) * np.outer((v - vertices.mean(axis=0)) @ arch, arch))

    forms = np.stack([asset_wire_form(taller(k), [link], body) for k in (1.0, 1.1)])
    allowed = WireRange.of(forms)
    assert allowed.holds(forms[0]) and allowed.holds(forms[1])
    assert allowed.holds(asset_wire_form(taller(1.05), [link], body))
    assert not allowed.holds(asset_wire_form(taller(2.0), [link], body))
