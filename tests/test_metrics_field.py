"""The field's metric variants against the reference definitions, ported here from their published formulas.

Each reference_* function restates one source's formula in the source's own layout (GMD and CondMDI:
batches (batch, joints, 3, frames) padded to 196 frames; TransPose: joints of a pose sequence with no
translation; OmniControl: dense hints with a mask), independently of keytween's code; the tests check
that keytween.metrics_field gives the same numbers on FK-built and analytic clips.
"""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import uniform_filter1d

from keytween.errors import InputError
from keytween.metrics import jitter, keyframe_error, kpe, kre, skating_ratio
from keytween.metrics_field import (
    GMD_PADDED_FRAMES,
    jitter_root_fixed,
    keyframe_error_all_joints,
    kpe_with_pelvis,
    kre_xz,
    skating_ratio_gmd,
)
from keytween.motion import Keyframes
from keytween.skeleton import NUM_JOINTS, TOE_JOINTS, forward_kinematics, standing_height

LEFT_TOE, RIGHT_TOE = TOE_JOINTS


# ----------------------------------------------------------------------- the reference definitions
def reference_gmd_skating(batch: np.ndarray) -> np.ndarray:
    """GMD's skating ratio of a padded batch (batch, joints, 3, frames): 20 fps, 5-frame window, zero edges."""
    fps, height, speed, window = 20.0, 0.05, 0.5, 5
    feet = batch[:, [10, 11]]  # (batch, 2, 3, frames)
    velocity = np.linalg.norm(feet[:, :, [0, 2], 1:] - feet[:, :, [0, 2], :-1], axis=2) * fps
    average = uniform_filter1d(velocity, axis=-1, size=window, mode="constant", origin=0)
    low = feet[:, :, 1, :]
    contact = (low[:, :, :-1] < height) & (low[:, :, 1:] < height)
    skating = contact & (velocity > speed) & (average > speed)
    skating = skating[:, 0] | skating[:, 1]
    return skating.sum(axis=1) / skating.shape[1]


def pad_batch(clips: list[np.ndarray], frames: int = GMD_PADDED_FRAMES) -> np.ndarray:
    """Clips (frames_i, 22, 3) as a batch (batch, 22, 3, frames), each padded by holding its last pose."""
    padded = [np.concatenate([clip, np.repeat(clip[-1:], frames - len(clip), axis=0)]) for clip in clips]
    return np.stack(padded).transpose(0, 2, 3, 1)


def reference_transpose_jitter(joints: np.ndarray, fps: float) -> float:
    """TransPose's jitter (m/s^3): joints of forward kinematics with no translation, third difference * fps^3."""
    p = joints - joints[:, :1]
    jerk = np.linalg.norm((p[3:] - 3 * p[2:-1] + 3 * p[1:-2] - p[:-3]) * fps**3, axis=2)
    return float(jerk.mean())


def reference_root_xz_error(motion: np.ndarray, truth: np.ndarray, frames: np.ndarray) -> float:
    """GMD's compute_kps_error: the root's x-z distance at each keyframe, (joints, 3, frames) layout; mean."""
    motion_xz, truth_xz = motion[0, [0, 2]], truth[0, [0, 2]]
    return float(np.linalg.norm(motion_xz[:, frames] - truth_xz[:, frames], axis=0).mean())


def reference_condmdi_keyframe_error(motions: np.ndarray, truths: np.ndarray, keyframes: list[list[int]]) -> float:
    """CondMDI: per keyframe the mean over joints of the 3D distance ((batch, joints, 3, frames) layout),
    the mean over each sample's keyframes, then over the batch."""
    per_sample = []
    for motion, truth, frames in zip(motions, truths, keyframes, strict=True):
        per_keyframe = np.linalg.norm(motion[..., frames] - truth[..., frames], axis=1).mean(axis=0)
        per_sample.append(per_keyframe.mean())
    return float(np.mean(per_sample))


def reference_omnicontrol_control_error(motion: np.ndarray, hint: np.ndarray, mask: np.ndarray) -> float:
    """OmniControl's control_l2 over a dense hint (frames, 22, 3) and mask (frames, 22, 1): sum / mask.sum()."""
    return float(np.linalg.norm((motion - hint) * mask, axis=-1).sum() / mask.sum())


def reference_aligned_mpjpe(joints: np.ndarray, target: np.ndarray) -> float:
    """TransPose's joint position error: target and pose aligned on the root, mean over every joint."""
    offset = target[:, :1] - joints[:, :1]
    return float(np.linalg.norm(joints + offset - target, axis=-1).mean())


# ------------------------------------------------------------------------------------ clips
def fk_clip(frames: int, fps: float = 20.0, seed: int = 0, step: float = 1.2) -> np.ndarray:
    """A forward-kinematics clip (frames, 22, 3): the rest skeleton walking forward along +Z at `step` m/s
    with the legs swinging, the body turning slowly and the root bobbing; feet near the floor."""
    rng = np.random.default_rng(seed)
    time = torch.arange(frames, dtype=torch.float64) / fps
    rotations = torch.eye(3, dtype=torch.float64).repeat(frames, NUM_JOINTS, 1, 1)
    phase = float(rng.uniform(0, 2 * math.pi))
    for hip, sign in ((1, 1.0), (2, -1.0)):
        angle = 0.4 * sign * torch.sin(2 * math.pi * 1.5 * time + phase)
        c, s = torch.cos(angle), torch.sin(angle)
        rotations[:, hip, 1, 1], rotations[:, hip, 1, 2], rotations[:, hip, 2, 1], rotations[:, hip, 2, 2] = c, -s, s, c
    yaw = 0.3 * torch.sin(0.5 * time)
    c, s = torch.cos(yaw), torch.sin(yaw)
    rotations[:, 0, 0, 0], rotations[:, 0, 0, 2], rotations[:, 0, 2, 0], rotations[:, 0, 2, 2] = c, s, -s, c
    root = torch.stack([0.05 * torch.sin(time), standing_height() + 0.02 * torch.cos(6 * time), step * time], -1)
    return forward_kinematics(rotations, root).numpy()


def sliding(frames: int, speed: float, fps: float = 20.0) -> np.ndarray:
    """A still pose 1 m up with the left toe gliding on the floor along +Z at `speed` m/s."""
    pose = np.zeros((frames, NUM_JOINTS, 3))
    pose[..., 1] = 1.0
    pose[:, LEFT_TOE] = 0.0
    pose[:, LEFT_TOE, 2] = speed * np.arange(frames) / fps
    pose[:, RIGHT_TOE] = (-0.1, 0.0, 0.0)
    return pose


# ------------------------------------------------------------------------------------ skating (GMD)
def test_gmd_skating_of_a_sliding_toe_is_re_based_on_the_padded_batch():
    clip = sliding(70, 1.0)  # every one of its 69 steps skates (the zero edges still average 0.6 m/s)
    assert skating_ratio_gmd(clip, pad_to=None) == 1.0
    assert skating_ratio_gmd(clip) == pytest.approx(69 / 195)
    assert skating_ratio_gmd(clip) == pytest.approx(reference_gmd_skating(pad_batch([clip]))[0])


def test_gmd_skating_reads_speeds_at_20_fps_whatever_the_clip_rate():
    clip = sliding(60, 0.6, fps=30)  # 0.6 m/s at 30 fps: GMD's code reads 0.4 m/s, under its threshold
    assert skating_ratio(clip, 30, edges="zeros") > 0.9
    assert skating_ratio_gmd(clip, pad_to=None) == 0.0


def test_gmd_skating_of_fk_walks_agrees_with_the_reference_on_a_padded_batch():
    clips = [
        fk_clip(length, seed=seed, step=step)
        for length, seed, step in ((196, 0, 1.2), (70, 1, 2.0), (121, 2, 0.8), (40, 3, 3.0))
    ]
    ours = skating_ratio_gmd(clips)
    assert ours == pytest.approx(reference_gmd_skating(pad_batch(clips)), abs=1e-12)
    assert ours.max() > 0  # the walks do skate somewhere, so the check is not of zeros


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(frames=st.integers(2, GMD_PADDED_FRAMES), seed=st.integers(0, 2**32 - 1))
def test_gmd_skating_agrees_with_the_reference_on_random_toe_paths(frames, seed):
    rng = np.random.default_rng(seed)
    clip = np.ones((frames, NUM_JOINTS, 3))
    for toe in TOE_JOINTS:
        clip[:, toe, [0, 2]] = np.cumsum(rng.normal(scale=rng.uniform(0.005, 0.08), size=(frames, 2)), axis=0)
        clip[:, toe, 1] = rng.uniform(0.0, 0.08, size=frames)
    assert skating_ratio_gmd(clip) == pytest.approx(reference_gmd_skating(pad_batch([clip]))[0], abs=1e-12)
    unpadded = clip.transpose(1, 2, 0)[None]
    assert skating_ratio_gmd(clip, pad_to=None) == pytest.approx(reference_gmd_skating(unpadded)[0], abs=1e-12)


def test_gmd_skating_refuses_a_clip_longer_than_the_padded_batch():
    with pytest.raises(InputError, match="more than pad_to"):
        skating_ratio_gmd(sliding(200, 1.0))
    with pytest.raises(InputError, match="pad_to"):
        skating_ratio_gmd(sliding(20, 1.0), pad_to=1)


# ------------------------------------------------------------------------------------ jitter
@pytest.mark.parametrize("fps", [20.0, 30.0])
def test_root_fixed_jitter_of_a_body_carried_along_a_cubic_is_zero_and_world_jitter_is_6a(fps):
    frames, a = 30, 0.7  # every joint at x = a t^3: the third derivative is 6a
    time = np.arange(frames) / fps
    clip = np.repeat(fk_clip(1)[:1], frames, axis=0)
    clip[..., 0] += a * time[:, None] ** 3
    assert jitter(clip, fps) == pytest.approx(6 * a, rel=1e-6)
    assert jitter_root_fixed(clip, fps) == pytest.approx(0.0, abs=1e-6)
    assert jitter_root_fixed(clip, fps) == pytest.approx(reference_transpose_jitter(clip, fps), abs=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_root_fixed_jitter_of_fk_walks_agrees_with_transpose(seed):
    clip = fk_clip(80, seed=seed)
    ours = jitter_root_fixed(clip, 20.0)
    assert ours == pytest.approx(reference_transpose_jitter(clip, 20.0), rel=1e-9)
    assert ours > 0
    assert jitter_root_fixed([clip, clip[:40]], 20.0) == pytest.approx(
        [reference_transpose_jitter(clip, 20.0), reference_transpose_jitter(clip[:40], 20.0)], rel=1e-9
    )


# ------------------------------------------------------------------------------------ keyframe errors
def test_kre_xz_leaves_the_height_out_and_agrees_with_gmd():
    truth = fk_clip(60)
    generated = truth.copy()
    generated[:, 0] += (0.03, 0.5, 0.04)  # the pelvis 5 cm off horizontally, 50 cm vertically
    keys = Keyframes.from_joints(truth, [0, 20, 59])
    assert kre_xz(generated, keys) == pytest.approx(0.05)
    assert kre(generated, keys) == pytest.approx(math.sqrt(0.03**2 + 0.5**2 + 0.04**2))
    reference = reference_root_xz_error(generated.transpose(1, 2, 0), truth.transpose(1, 2, 0), np.array([0, 20, 59]))
    assert kre_xz(generated, keys) == pytest.approx(reference)


@pytest.mark.slow
@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), count=st.integers(1, 6))
def test_kre_xz_agrees_with_gmd_on_random_root_errors(seed, count):
    rng = np.random.default_rng(seed)
    truth = fk_clip(50, seed=seed % 7)
    generated = truth + rng.normal(scale=0.1, size=truth.shape)
    frames = np.sort(rng.choice(50, size=count, replace=False))
    keys = Keyframes.from_joints(truth, frames, [0])
    reference = reference_root_xz_error(generated.transpose(1, 2, 0), truth.transpose(1, 2, 0), frames)
    assert kre_xz(generated, keys) == pytest.approx(reference, rel=1e-12)


def partial_keys(truth: np.ndarray, frames: list[int], joints: list[int]) -> Keyframes:
    return Keyframes.from_joints(truth, frames, joints)


def test_partial_control_error_by_mask_is_zero_where_condmdi_counts_the_free_joints():
    truth = fk_clip(60)
    generated = truth.copy()
    pinned = [0, 15, 20]  # pelvis, head, left wrist
    free = [j for j in range(NUM_JOINTS) if j not in pinned]
    generated[:, free] += (0.0, 0.0, 0.1)  # every free joint 10 cm off, the pinned ones exact
    keys = partial_keys(truth, [5, 30, 55], pinned)
    assert keyframe_error(generated, keys) == 0.0
    assert keyframe_error_all_joints(generated, truth, keys) == pytest.approx(0.1 * len(free) / NUM_JOINTS)


@pytest.mark.slow
@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_both_partial_control_errors_agree_with_their_sources(seed):
    rng = np.random.default_rng(seed)
    truths = [fk_clip(int(rng.integers(20, 80)), seed=i) for i in range(3)]
    generated = [truth + rng.normal(scale=0.05, size=truth.shape) for truth in truths]
    keys, frame_lists = [], []
    for truth in truths:
        frames = np.sort(rng.choice(len(truth), size=int(rng.integers(1, 6)), replace=False))
        mask = rng.random((len(frames), NUM_JOINTS)) < 0.3
        mask[:, 0] = True  # partial control always pins the pelvis
        keys.append(Keyframes(frames, truth[frames], mask))
        frame_lists.append(list(frames))
    # CondMDI: a batch padded to its longest clip (the padding lies outside every keyframe).
    longest = max(len(t) for t in truths)

    def pad(clips):
        padded = [np.concatenate([c, np.zeros((longest - len(c), NUM_JOINTS, 3))]) for c in clips]
        return np.stack(padded).transpose(0, 2, 3, 1)

    ours = float(np.mean(keyframe_error_all_joints(generated, truths, keys)))
    assert ours == pytest.approx(reference_condmdi_keyframe_error(pad(generated), pad(truths), frame_lists), rel=1e-12)
    # OmniControl: a dense hint of the targets, zero off the mask.
    for motion, truth, key in zip(generated, truths, keys, strict=True):
        hint, mask = np.zeros_like(truth), np.zeros((len(truth), NUM_JOINTS, 1))
        hint[key.frames] = np.where(key.joint_mask[..., None], truth[key.frames], 0.0)
        mask[key.frames, :, 0] = key.joint_mask
        assert keyframe_error(motion, key) == pytest.approx(reference_omnicontrol_control_error(motion, hint, mask))


def test_keyframe_error_all_joints_checks_its_ground_truth():
    truth = fk_clip(20)
    keys = Keyframes.from_joints(truth, [3])
    assert keyframe_error_all_joints(truth, truth, keys) == 0.0
    assert keyframe_error_all_joints(truth, truth, Keyframes.empty()) == 0.0
    with pytest.raises(InputError, match="must match"):
        keyframe_error_all_joints(truth, truth[:10], keys)
    with pytest.raises(InputError, match="one per clip"):
        keyframe_error_all_joints([truth, truth], [truth], keys)


def test_kpe_with_the_pelvis_is_the_root_aligned_mpjpe_over_all_joints():
    truth = fk_clip(40)
    rng = np.random.default_rng(3)
    generated = truth + rng.normal(scale=0.04, size=truth.shape)
    frames = [0, 13, 39]
    keys = Keyframes.from_joints(truth, frames)  # full poses
    reference = reference_aligned_mpjpe(generated[frames], truth[frames])
    assert kpe_with_pelvis(generated, keys) == pytest.approx(reference, rel=1e-12)
    # Without the pelvis (keytween's KPE) the same sum is shared by 21 joints, not 22.
    assert kpe(generated, keys) == pytest.approx(reference * NUM_JOINTS / (NUM_JOINTS - 1), rel=1e-12)


def test_kpe_with_the_pelvis_uses_world_distances_where_the_pelvis_is_free():
    truth = fk_clip(20)
    generated = truth + (0.03, 0.04, 0.0)
    keys = Keyframes.from_joints(truth, [2, 8], [15, 20, 21])
    assert kpe_with_pelvis(generated, keys) == pytest.approx(0.05)
    assert kpe_with_pelvis(generated, Keyframes.empty()) == 0.0
