"""A walking body keeps a foot on the floor (solve.swing.support and the plant stage's lowering of hovering frames),
and a body under the floor is raised onto it (the plant stage's ground)."""

from __future__ import annotations

import numpy as np
import pytest

from keytween.data.procedural import ACTION_GENERATORS, ActionContext, neutral_stance, sample_style
from keytween.data.procedural.rig import track_joints
from keytween.data.procedural.tracks import Track
from keytween.motion import Keyframes
from keytween.skeleton import JOINT_INDEX, NUM_JOINTS
from keytween.solve import SolveConfig, solve
from keytween.solve.swing import support

FPS = 20.0
TOES = [JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"]]


def contacts_of(left: list[range], right: list[range], frames: int = 20, joints=(True, True)) -> np.ndarray:
    """(frames, 4) contacts: the left foot's joints (ankle, toe: `joints`) over the ranges in left, the right's in
    right."""
    contacts = np.zeros((frames, 4), bool)
    for side, spans in enumerate((left, right)):
        for span in spans:
            contacts[list(span), 2 * side : 2 * side + 2] = joints
    return contacts


def pelvis_path(frames: int, step: float) -> np.ndarray:
    return np.stack([np.zeros(frames), np.full(frames, 0.9), step * np.arange(frames)], axis=1)


def test_a_gap_with_neither_foot_down_is_held_by_the_foot_nearest_in_time():
    contacts = contacts_of([range(0, 8)], [range(12, 20)], joints=(False, True))
    keyed = np.zeros((20, 2), bool)
    walking = np.ones(20, bool)
    filled = support(contacts, walking, keyed, np.zeros((20, 2)), pelvis_path(20, 0.01), 0.9)
    # Frames 8, 9 stay with the left foot that has just left the floor (its toe alone, as its contact), 10, 11
    # with the right one about to land; no frame is left without a foot, nothing else changes.
    assert filled[8:10, :2].tolist() == [[False, True]] * 2 and not filled[8:10, 2:].any()
    assert filled[10:12, 2:].tolist() == [[False, True]] * 2 and not filled[10:12, :2].any()
    assert filled.reshape(20, 2, 2).any(-1).any(-1).all()
    assert np.array_equal(filled[:8], contacts[:8]) and np.array_equal(filled[12:], contacts[12:])
    # A foot keyed at a frame is not given it; frames where the body does not walk are left as they are.
    keyed[8, 0] = True
    assert support(contacts, walking, keyed, np.zeros((20, 2)), pelvis_path(20, 0.01), 0.9)[8].tolist() == [
        False,
        False,
        False,
        True,
    ]
    assert np.array_equal(support(contacts, np.zeros(20, bool), keyed, np.zeros((20, 2)), pelvis_path(20, 0.01), 0.9),
                          contacts)  # fmt: skip


@pytest.mark.parametrize("step, joined", [(0.01, True), (0.1, False)])
def test_a_gap_is_not_filled_by_joining_a_foots_stances_over_more_than_a_stance_of_travel(step, joined):
    # The left foot steps over frames 8-9 while the right foot is up: filling them would make one stance of
    # the left foot's two; over 20 frames at 0.1 m a frame the body would travel 1.9 m on it.
    contacts = contacts_of([range(0, 8), range(10, 20)], [])
    filled = support(
        contacts, np.ones(20, bool), np.zeros((20, 2), bool), np.zeros((20, 2)), pelvis_path(20, step), 0.9
    )
    assert filled[8:10, :2].all() == joined and not filled[:, 2:].any()


def walk_with_a_hop(seed: int) -> tuple[np.ndarray, np.ndarray, Keyframes]:
    """A procedural walk (a foot on the floor at every frame), the same walk with the whole body lifted up to
    12 cm over the 10 frames before its middle (as a network lifts both feet), and keys of the walk: the pelvis
    at both ends and the right wrist 12 frames after the middle."""
    rng = np.random.default_rng(seed)
    style = sample_style(rng)
    segment = ACTION_GENERATORS["walk"](ActionContext(rng, style, neutral_stance(np.zeros(2), 0.0, style)))
    walk = track_joints(segment.track)[:100]
    frames = len(walk)
    middle = frames // 2
    hop = walk.copy()
    hop[..., 1] += 0.12 * np.sin(np.clip((np.arange(frames) - middle + 5) / 10, 0, 1) * np.pi)[:, None]
    keyed = np.array([0, middle + 12, frames - 1])
    mask = np.zeros((3, NUM_JOINTS), bool)
    mask[[0, 2], JOINT_INDEX["pelvis"]] = True
    mask[1, JOINT_INDEX["right_wrist"]] = True
    return walk, hop, Keyframes(keyed, walk[keyed], mask)


def both_up(joints: np.ndarray) -> int:
    return int((joints[:, TOES, 1].min(axis=1) > 0.05).sum())


@pytest.mark.slow
def test_a_walk_whose_feet_both_hover_gets_a_foot_down_with_its_keys_exact():
    left, kept = [], []
    for seed in range(6):
        walk, hop, keys = walk_with_a_hop(seed)
        assert both_up(walk) == 0 and both_up(hop) >= 7
        result = solve(hop, FPS, keyframes=keys, config=SolveConfig.for_generation())
        error = np.linalg.norm(result.joints[keys.frames] - keys.positions, axis=-1)[keys.joint_mask]
        assert error.max() < 1e-4 and result.misses == [[]]
        left.append(both_up(result.joints))
        # A prompt that asks for a jump keeps the body's flight.
        kept.append(both_up(solve(hop, FPS, keyframes=keys, config=SolveConfig.for_generation(), jump=True).joints))
    # One frame of one walk is left with both toes a little over 5 cm (6.2 and 8.9 cm: the back foot, pushing off
    # out of its leg's reach, and the front one still landing).
    assert sum(left) <= 1, left
    assert sum(kept) >= 5, kept


def test_a_body_sunk_under_the_floor_is_raised_onto_it_in_generation_only():
    # A standing body sunk 1.1 m at its deepest (its pelvis 0.2 m under the floor: the network's sit on the
    # floor), keyed standing at both ends.
    style = sample_style(np.random.default_rng(0))
    stand = track_joints(Track.hold(neutral_stance(np.zeros(2), 0.0, style), style, 80))
    frames = len(stand)
    sunk = stand.copy()
    sunk[..., 1] -= 1.1 * np.sin(np.clip((np.arange(frames) - 20) / 40, 0, 1) * np.pi)[:, None] ** 2
    mask = np.zeros((2, NUM_JOINTS), bool)
    mask[:, JOINT_INDEX["pelvis"]] = True
    keys = Keyframes(np.array([0, frames - 1]), stand[[0, frames - 1]], mask)
    trunk = [joint for joint in range(NUM_JOINTS) if joint not in (4, 5, 7, 8, 10, 11)]  # all but knees and feet
    assert sunk[:, 0, 1].min() < -0.2
    generation = solve(sunk, FPS, keyframes=keys, config=SolveConfig.for_generation()).joints
    cleanup = solve(sunk, FPS, keyframes=keys, config=SolveConfig()).joints
    # The pelvis comes to 10 cm over the floor (the lift's smoothing leaves a little either way), the trunk,
    # head and arms onto it; the keys stay exact. Cleanup keeps a capture's own heights.
    assert generation[:, 0, 1].min() > 0.09 and generation[:, trunk, 1].min() > -0.005
    assert np.abs(generation[keys.frames, 0] - keys.positions[:, 0]).max() < 1e-4
    assert cleanup[:, 0, 1].min() < -0.2
