"""Rigid transforms in (4, 4) float64 homogeneous form, metres and radians.

URDF writes a pose as ``xyz`` and ``rpy`` (fixed-axis roll about x, then pitch
about y, then yaw about z, i.e. R = Rz(yaw) @ Ry(pitch) @ Rx(roll)). These
functions convert between that form and 4x4 matrices, so the rest of the code
only ever sees matrices.
"""

from __future__ import annotations

import numpy as np


def from_xyz_rpy(xyz: np.ndarray, rpy: np.ndarray) -> np.ndarray:
    """Pose (3,) metres + (3,) radians -> (4, 4) transform."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rot = np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = np.asarray(xyz, dtype=np.float64)
    return out


def to_xyz_rpy(transform: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(4, 4) transform -> ((3,) xyz metres, (3,) rpy radians); inverse of :func:`from_xyz_rpy`."""
    rot = transform[:3, :3]
    sp = -rot[2, 0]
    if abs(sp) < 1.0 - 1e-12:
        pitch = np.arcsin(np.clip(sp, -1.0, 1.0))
        roll = np.arctan2(rot[2, 1], rot[2, 2])
        yaw = np.arctan2(rot[1, 0], rot[0, 0])
    else:  # gimbal lock: roll and yaw share one degree of freedom, put it all in yaw
        pitch = np.pi / 2 if sp > 0 else -np.pi / 2
        roll = 0.0
        yaw = np.arctan2(-rot[0, 1], rot[1, 1])
    return transform[:3, 3].copy(), np.array([roll, pitch, yaw])


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation about a (3,) unit axis through the origin by ``angle`` radians -> (4, 4)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    out = np.eye(4)
    out[:3, :3] = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)
    return out


def translation(offset: np.ndarray) -> np.ndarray:
    """Translation by a (3,) offset in metres -> (4, 4)."""
    out = np.eye(4)
    out[:3, 3] = np.asarray(offset, dtype=np.float64)
    return out


def apply(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) transform to (N, 3) points -> (N, 3)."""
    return points @ transform[:3, :3].T + transform[:3, 3]


def invert(transform: np.ndarray) -> np.ndarray:
    """Inverse of a rigid (4, 4) transform."""
    out = np.eye(4)
    rot = transform[:3, :3].T
    out[:3, :3] = rot
    out[:3, 3] = -rot @ transform[:3, 3]
    return out
