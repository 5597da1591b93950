"""keytween.rotations against RoMa, whose functions it writes out: the same bits, over random and edge cases."""

import math

import numpy as np
import pytest
import roma
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from keytween import rotations

SEEDS = st.integers(0, 2**32 - 1)


def _rotvecs(seed: int, shape: tuple[int, ...], dtype=torch.float64) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    rotvec = rng.normal(0.0, rng.uniform(1e-8, 3.0), (*shape, 3))
    rotvec[..., :1][rng.random(shape) < 0.1] = 0.0  # exact zeros and near-identities too
    rotvec[rng.random(shape) < 0.1] *= 1e-7
    return torch.as_tensor(rotvec, dtype=dtype)


def _same(ours: torch.Tensor, theirs: torch.Tensor) -> None:
    assert ours.shape == theirs.shape and ours.dtype == theirs.dtype
    assert torch.equal(ours, theirs) or torch.equal(torch.nan_to_num(ours), torch.nan_to_num(theirs))


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(SEEDS, st.sampled_from([(), (5,), (4, 7)]), st.sampled_from([torch.float32, torch.float64]))
def test_conversions_match_roma(seed, shape, dtype):
    rotvec = _rotvecs(seed, shape, dtype)
    rotmat = roma.rotvec_to_rotmat(rotvec)
    _same(rotations.rotvec_to_rotmat(rotvec), rotmat)
    _same(rotations.rotmat_to_rotvec(rotmat), roma.rotmat_to_rotvec(rotmat))
    _same(rotations.rotmat_to_unitquat(rotmat), roma.rotmat_to_unitquat(rotmat))
    quat = roma.rotvec_to_unitquat(rotvec)
    _same(rotations.unitquat_to_rotmat(quat), roma.unitquat_to_rotmat(quat))
    for convention in ("ZYX", "XYZ", "zxy", "XYX", "zyz"):
        angles = torch.rad2deg(rotvec) * 3
        _same(
            rotations.euler_to_rotmat(convention, angles, degrees=True),
            roma.euler_to_rotmat(convention, angles, degrees=True),
        )
        _same(
            rotations.euler_to_rotmat(convention[:2], rotvec[..., :2]),
            roma.euler_to_rotmat(convention[:2], rotvec[..., :2]),
        )
        _same(
            rotations.rotmat_to_euler(convention, rotmat, degrees=True),
            roma.rotmat_to_euler(convention, rotmat, degrees=True),
        )


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(SEEDS, st.sampled_from([(), (6,), (3, 5)]), st.sampled_from([torch.float32, torch.float64]))
def test_procrustes_and_registration_match_roma(seed, shape, dtype):
    rng = np.random.default_rng(seed)
    matrices = torch.as_tensor(rng.normal(size=(*shape, 3, 3)), dtype=dtype)
    if shape:
        matrices.reshape(-1, 3, 3)[0] = 0.0  # the degenerate zero matrix
    _same(rotations.special_procrustes(matrices), roma.special_procrustes(matrices))
    points = torch.as_tensor(rng.normal(size=(*shape, 9, 3)), dtype=dtype)
    targets = points @ roma.rotvec_to_rotmat(_rotvecs(seed, shape, dtype)).transpose(-1, -2) + 0.1
    weights = torch.as_tensor(rng.random((*shape, 9)), dtype=dtype)
    for w in (None, weights):
        for ours, theirs in zip(
            rotations.rigid_points_registration(points, targets, weights=w),
            roma.rigid_points_registration(points, targets, weights=w),
            strict=True,
        ):
            _same(ours, theirs)


def test_edge_rotations_match_roma():
    half_turns = torch.tensor([[math.pi, 0, 0], [0, math.pi, 0], [0, 0, -math.pi], [1e-12, 0, 0], [0, 0, 0]])
    for dtype in (torch.float32, torch.float64):
        rotmat = roma.rotvec_to_rotmat(half_turns.to(dtype))
        _same(rotations.rotmat_to_rotvec(rotmat), roma.rotmat_to_rotvec(rotmat))
        gimbal = roma.euler_to_rotmat("ZYX", torch.tensor([[30.0, 90.0, 10.0], [0.0, -90.0, 5.0]], dtype=dtype), True)
        _same(rotations.rotmat_to_euler("ZYX", gimbal, degrees=True), roma.rotmat_to_euler("ZYX", gimbal, degrees=True))


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="3x3"):
        rotations.special_procrustes(torch.zeros(2, 4, 4))
    with pytest.raises(ValueError, match="convention"):
        rotations.rotmat_to_euler("ZYW", torch.eye(3))
    with pytest.raises(ValueError, match="one axis"):
        rotations.euler_to_rotmat("ZyX", torch.zeros(3))
    with pytest.raises(ValueError, match="consecutive"):
        rotations.rotmat_to_euler("ZZX", torch.eye(3))
