import numpy as np
import pytest
import torch

from conftest import random_rotations
from keytween.errors import InputError
from keytween.skeleton import (
    CHILDREN,
    JOINT_NAMES,
    KINEMATIC_CHAINS,
    NUM_JOINTS,
    PARENTS,
    bone_lengths,
    forward_kinematics,
    inverse_kinematics,
    joint_index,
    rest_offsets,
    standing_height,
)


def test_tree_matches_the_smpl_chains():
    assert len(JOINT_NAMES) == NUM_JOINTS == 22
    assert PARENTS[0] == -1 and all(PARENTS[j] < j for j in range(1, NUM_JOINTS))
    for chain in KINEMATIC_CHAINS:
        for parent, child in zip(chain[:-1], chain[1:], strict=True):
            assert PARENTS[child] == parent
    assert CHILDREN[0] == (1, 2, 3) and CHILDREN[9] == (12, 13, 14)


def test_rest_pose_is_symmetric_and_human_sized():
    offsets = rest_offsets(torch.float64)
    for left, right in ((1, 2), (4, 5), (7, 8), (10, 11), (13, 14), (16, 17), (18, 19), (20, 21)):
        assert torch.allclose(offsets[left] * torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64), offsets[right])
    assert 0.85 < standing_height() < 1.0
    rest = forward_kinematics(
        torch.eye(3, dtype=torch.float64).expand(NUM_JOINTS, 3, 3), torch.zeros(3, dtype=torch.float64)
    )
    assert rest[15, 1] - rest[10, 1] > 1.4  # head well above the toes
    assert (bone_lengths()[1:] > 0).all()


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_fk_of_ik_gives_back_the_pose(dtype):
    generator = torch.Generator().manual_seed(3)
    local = random_rotations(generator, (64, NUM_JOINTS), 2.5, torch.float64).to(dtype)
    root = torch.randn(64, 3, generator=generator, dtype=torch.float64).to(dtype)
    joints = forward_kinematics(local, root)
    rotations, root_back = inverse_kinematics(joints)
    again = forward_kinematics(rotations, root_back)
    tolerance = 1e-4 if dtype == torch.float32 else 1e-10
    assert (again - joints).abs().max() < tolerance
    assert again.dtype == dtype
    # Joints with several children get their rotation back exactly (the fit is unique).
    world_in = forward_kinematics(local, root)
    assert torch.allclose(rotations[:, 0], local[:, 0], atol=1e-4 if dtype == torch.float32 else 1e-9)
    assert world_in.shape == (64, NUM_JOINTS, 3)


def test_ik_is_differentiable():
    generator = torch.Generator().manual_seed(1)
    joints = forward_kinematics(
        random_rotations(generator, (4, NUM_JOINTS), 1.0), torch.zeros(4, 3, dtype=torch.float64)
    )
    joints = joints.clone().requires_grad_(True)
    rotations, _ = inverse_kinematics(joints)
    rotations.sum().backward()
    assert joints.grad is not None and torch.isfinite(joints.grad).all()


def test_fk_of_a_straight_down_bone_and_antiparallel_swing():
    # A knee bent by exactly 180 degrees makes the IK swing antiparallel: still exact.
    local = torch.eye(3, dtype=torch.float64).repeat(1, NUM_JOINTS, 1, 1)
    local[0, 4] = torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64))
    joints = forward_kinematics(local, torch.zeros(1, 3, dtype=torch.float64))
    rotations, root = inverse_kinematics(joints)
    assert (forward_kinematics(rotations, root) - joints).abs().max() < 1e-10


def test_joint_names_and_suggestions():
    assert joint_index("left_wrist") == 20
    assert joint_index(" Pelvis ") == 0
    with pytest.raises(InputError, match="did you mean 'left_wrist'"):
        joint_index("left_wrsit")


def test_bad_shapes_raise_input_errors():
    with pytest.raises(InputError, match=r"\(\.\.\., 22, 3, 3\)"):
        forward_kinematics(torch.zeros(5, 21, 3, 3), torch.zeros(5, 3))
    with pytest.raises(InputError, match=r"\(\.\.\., 22, 3\)"):
        inverse_kinematics(torch.zeros(5, 3))
    assert np.isfinite(standing_height())


def test_a_skeleton_measured_from_poses_in_the_wrong_units_is_refused_by_name():
    from keytween.skeleton import Skeleton

    centimetres = forward_kinematics(
        torch.eye(3, dtype=torch.float64).expand(22, 3, 3),
        torch.tensor([0.0, 95.0, 0.0], dtype=torch.float64),
        Skeleton.default().tensor() * 100,
    ).numpy()
    with pytest.raises(InputError, match="pelvis -> left_hip .* are the positions in metres"):
        Skeleton.from_joints(centimetres)
    huge = np.zeros((22, 3))
    huge[:, 0] = np.arange(22) * 1e300  # differences overflow to inf
    with pytest.raises(InputError, match="length of inf m"):
        Skeleton.from_joints(huge)
    assert Skeleton.from_joints(centimetres / 100).bone_lengths().max() < 0.6
