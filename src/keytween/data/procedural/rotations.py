"""Rotation matrices about the axes, Euler angles, and ground directions of a heading."""

from __future__ import annotations

import numpy as np

from keytween.geometry import yaw_matrices


# ------------------------------------------------------------------------------------- rotations
def rot_x(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def rot_z(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def euler_xyz(angles: np.ndarray) -> np.ndarray:
    """Rotation matrices Rx @ Ry @ Rz (..., 3, 3) from angles (..., 3)."""
    return rot_x(angles[..., 0]) @ yaw_matrices(angles[..., 1]) @ rot_z(angles[..., 2])


def forward(heading: np.ndarray | float) -> np.ndarray:
    """Ground-plane (x, z) unit vectors (..., 2) a body with this heading faces."""
    heading = np.asarray(heading, dtype=np.float64)
    return np.stack([np.sin(heading), np.cos(heading)], -1)


def leftward(heading: np.ndarray | float) -> np.ndarray:
    """Ground-plane (x, z) unit vectors (..., 2) pointing to the body's left."""
    heading = np.asarray(heading, dtype=np.float64)
    return np.stack([np.cos(heading), -np.sin(heading)], -1)


def in_world(heading: np.ndarray | float, lateral: np.ndarray | float, ahead: np.ndarray | float) -> np.ndarray:
    """World (x, z) of an offset given to the body's left and ahead, for a body with this heading."""
    return np.asarray(lateral)[..., None] * leftward(heading) + np.asarray(ahead)[..., None] * forward(heading)
