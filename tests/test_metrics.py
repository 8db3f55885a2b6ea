import numpy as np
import pytest

from artiaug.metrics import chamfer, chamfer_matrix, coverage, jsd, mean_distance, mmd, normalise, one_nna, score


def _shape(rng: np.random.Generator, size: np.ndarray, count: int = 512) -> np.ndarray:
    """Surface-ish points of a box of the given (3,) size, normalised."""
    points = rng.uniform(-0.5, 0.5, size=(count, 3))
    face = rng.integers(0, 3, count)
    points[np.arange(count), face] = np.sign(points[np.arange(count), face]) * 0.5
    return normalise(points * size)


@pytest.fixture(scope="module")
def family():
    rng = np.random.default_rng(0)
    sizes = rng.uniform(0.5, 1.5, size=(12, 3))
    return rng, [_shape(rng, s) for s in sizes]


def test_normalised_clouds_have_a_unit_diagonal_and_centre():
    pts = normalise(np.random.default_rng(1).normal(size=(500, 3)) * [3.0, 1.0, 0.2] + 7.0)
    assert np.linalg.norm(pts.max(0) - pts.min(0)) == pytest.approx(1.0)
    np.testing.assert_allclose((pts.max(0) + pts.min(0)) / 2, 0.0, atol=1e-12)


def test_a_cloud_moved_along_a_line_of_its_own_points_is_as_far_as_the_move():
    """Points on a line 1 mm apart, moved 0.25 mm along it: every nearest distance is 0.25 mm, so the
    mean distance is 0.25 mm and the squared Chamfer distance twice its square, one matrix entry."""
    a = np.zeros((100, 3))
    a[:, 0] = np.arange(100) * 1e-3
    b = a + np.array([0.25e-3, 0.0, 0.0])
    b[-1, 0] = a[-1, 0] - 0.25e-3  # the last point turned back, so both ends keep the same distance
    assert mean_distance(a, b) == pytest.approx(0.25e-3)
    assert chamfer(a, b) == pytest.approx(2 * 0.25e-3 ** 2)
    assert chamfer_matrix([a], [b])[0, 0] == pytest.approx(chamfer(a, b))


def test_identical_sets_score_perfectly(family):
    rng, shapes = family
    s = score(shapes, shapes, rng)
    assert s.mmd == pytest.approx(0.0, abs=1e-12) and s.cov == 1.0 and s.jsd == pytest.approx(0.0, abs=1e-12)


def test_collapsed_samples_cover_little_and_miss_more(family):
    rng, shapes = family
    test, train = shapes[:8], shapes[8:]
    diverse = score(train, test, rng)
    collapsed = score([train[0]] * 4, test, rng)
    assert collapsed.cov == pytest.approx(1 / 8) and collapsed.cov < diverse.cov
    assert collapsed.mmd >= diverse.mmd


def test_mmd_grows_as_samples_drift(family):
    _, shapes = family
    test = shapes[:6]
    values = []
    for stretch in (1.0, 1.3, 1.8):
        drifted = [normalise(s * [stretch, 1.0, 1.0 / stretch]) for s in test]
        values.append(mmd(chamfer_matrix(drifted, test)))
    assert values[0] == pytest.approx(0.0, abs=1e-12) and values[0] < values[1] < values[2]


def test_one_nna_is_half_for_the_same_distribution_and_one_for_a_separate_one():
    rng = np.random.default_rng(5)
    a = [_shape(rng, rng.uniform(0.5, 1.5, 3)) for _ in range(16)]
    b = [_shape(rng, rng.uniform(0.5, 1.5, 3)) for _ in range(16)]
    far = [_shape(rng, np.array([1.0, 1.0, 0.05]) * rng.uniform(0.9, 1.1, 3)) for _ in range(16)]
    same = one_nna(chamfer_matrix(a, a), chamfer_matrix(b, b), chamfer_matrix(a, b))
    apart = one_nna(chamfer_matrix(far, far), chamfer_matrix(b, b), chamfer_matrix(far, b))
    assert 0.3 <= same <= 0.7 and apart == 1.0


def test_jsd_and_coverage_bounds(family):
    _, shapes = family
    flat = [normalise(s * [1.0, 1.0, 0.01]) for s in shapes]
    assert 0.0 < jsd(flat, shapes) <= 1.0
    assert coverage(chamfer_matrix(shapes[:3], shapes)) <= 3 / len(shapes)


def test_balanced_coverage_does_not_grow_with_the_number_of_samples(family):
    """Five jittered copies of each of 8 test shapes cover all 8 with every sample, but only about two
    thirds with as many samples as test shapes (1 - (7/8)^8 of them on average, drawn without
    replacement a little more); the 8 shapes themselves, once each, cover all 8 both ways; 3 of them
    cover 3 of 8 over every test shape, and most of 3 test shapes drawn at random."""
    rng, shapes = family
    test = shapes[:8]
    copies = [normalise(s + rng.normal(0, 1e-3, s.shape)) for s in test for _ in range(5)]
    many = score(copies, test, np.random.default_rng(1))
    assert many.cov == 1.0 and many.draws == 100
    assert 0.55 < many.cov_balanced < 0.8 and many.cov_sd > 0
    once = score(list(test), test, np.random.default_rng(1))
    assert once.cov == once.cov_balanced == 1.0 and once.draws == 1 and once.cov_sd == 0.0
    few = score(test[:3], test, np.random.default_rng(1))  # fewer samples than test shapes: 3 of the 8 drawn
    assert few.cov == pytest.approx(3 / 8) and few.cov_balanced > 0.5 and few.draws == 100


def test_a_set_matrix_is_the_same_measured_once_per_pair(family):
    _, shapes = family
    np.testing.assert_allclose(chamfer_matrix(shapes[:5]), chamfer_matrix(shapes[:5], shapes[:5]), atol=1e-15)
