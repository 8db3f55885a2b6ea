import numpy as np

from artiaug.transforms import apply, axis_angle, from_xyz_rpy, invert, to_xyz_rpy


def test_rpy_round_trip_random_poses():
    rng = np.random.default_rng(0)
    for _ in range(200):
        xyz, rpy = rng.normal(size=3), rng.uniform(-np.pi, np.pi, 3) * np.array([1, 0.49, 1])
        t = from_xyz_rpy(xyz, rpy)
        xyz2, rpy2 = to_xyz_rpy(t)
        assert np.allclose(from_xyz_rpy(xyz2, rpy2), t, atol=1e-12)


def test_rpy_gimbal_lock_round_trip():
    t = from_xyz_rpy(np.zeros(3), np.array([0.3, np.pi / 2, -0.2]))
    assert np.allclose(from_xyz_rpy(*to_xyz_rpy(t)), t, atol=1e-9)


def test_rpy_matches_urdf_convention():
    # yaw of 90 degrees maps x to y
    t = from_xyz_rpy(np.zeros(3), np.array([0, 0, np.pi / 2]))
    assert np.allclose(apply(t, np.array([[1.0, 0, 0]])), [[0, 1, 0]], atol=1e-12)


def test_invert_and_axis_angle():
    t = from_xyz_rpy(np.array([1.0, 2, 3]), np.array([0.1, 0.2, 0.3])) @ axis_angle(np.array([0, 0, 2.0]), 0.7)
    assert np.allclose(invert(t) @ t, np.eye(4), atol=1e-12)
    assert np.allclose(axis_angle(np.array([0, 0, 1.0]), np.pi / 2)[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
