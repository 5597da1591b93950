"""The physical checks of text following: calibrated on corpus clips (which pass) and on hand-made and
mirrored motions (which fail), and the prompt battery's shape."""

from __future__ import annotations

import numpy as np
import pytest

from keytween.data.corpus import generate_clip
from keytween.evaluation.text_following import (
    CHECKS,
    CORPUS_CHECKS,
    PROMPTS,
    Body,
    check_prompts,
    judge,
    mirror_joints,
    mirrored,
)
from keytween.skeleton import JOINT_INDEX, Skeleton

FPS = 20.0


@pytest.fixture(scope="module")
def clips():
    """Four single-action corpus clips of every family."""
    return {
        family: [generate_clip(np.random.default_rng(500 + i), [family]) for i in range(4)] for family in CORPUS_CHECKS
    }


def standing(frames: int = 120) -> np.ndarray:
    """keytween's rest pose on the floor, held."""
    pose = Skeleton.default().rest_pose()
    pose = pose - [0.0, pose[:, 1].min(), 0.0]
    return np.repeat(pose[None], frames, axis=0)


def turned(joints: np.ndarray, degrees: np.ndarray) -> np.ndarray:
    """Each frame rotated about the vertical through frame 0's pelvis by degrees[frame] (left positive)."""
    angles = np.radians(degrees)[:, None]
    centre = joints[0, 0] * [1.0, 0.0, 1.0]
    x, z = joints[..., 0] - centre[0], joints[..., 2] - centre[2]
    out = joints.copy()
    out[..., 0] = centre[0] + np.cos(angles) * x + np.sin(angles) * z
    out[..., 2] = centre[2] - np.sin(angles) * x + np.cos(angles) * z
    return out


def test_the_battery_has_a_hundred_prompts_a_third_worded_unlike_the_corpus():
    check_prompts()
    assert len(PROMPTS) >= 100
    assert sum(not p.template for p in PROMPTS) >= len(PROMPTS) / 3
    assert len({p.text for p in PROMPTS}) == len(PROMPTS)
    assert {p.check for p in PROMPTS} <= set(CHECKS)


def test_directions_follow_keytweens_conventions():
    """Moving along +X is to the body's left; a counter-clockwise turn seen from above is a left turn."""
    still = standing()
    sideways = still + np.linspace(0.0, 1.0, len(still))[:, None, None] * [1.0, 0.0, 0.0]
    assert judge(sideways, FPS, "travel", direction="left", min_m=0.8).passed
    assert not judge(sideways, FPS, "travel", direction="right", min_m=0.8).passed
    left = turned(still, np.linspace(0.0, 90.0, len(still)))
    assert Body(left, FPS).turn == pytest.approx(90.0, abs=0.5)
    assert judge(left, FPS, "turn", side="left", low=60, high=120).passed
    assert not judge(left, FPS, "turn", side="right", low=60, high=120).passed
    assert not judge(mirror_joints(left), FPS, "turn", side="left", low=60, high=120).passed


def test_a_body_standing_still_passes_only_stillness():
    body = standing()
    assert judge(body, FPS, "still").passed
    for name, params in [
        ("travel", {}),
        ("turn", {}),
        ("jump", {}),
        ("hop", {"side": "left"}),
        ("kick", {"side": "right"}),
        ("wave", {"side": "right"}),
        ("punch", {"side": "left"}),
        ("sit", {}),
        ("squat", {}),
        ("clap", {}),
        ("bow", {}),
        ("lie_down", {}),
        ("dance", {}),
        ("spin", {}),
    ]:
        assert not judge(body, FPS, name, **params).passed, name


def test_a_hand_made_deep_bow_passes_the_deep_bow_and_a_slighter_one_only_the_bow():
    """The upper body (everything above the pelvis) pitched forward about the pelvis."""
    upper = [JOINT_INDEX[name] for name in ("spine1", "spine2", "spine3", "neck", "head", "left_collar",
                                           "right_collar", "left_shoulder", "right_shoulder", "left_elbow",
                                           "right_elbow", "left_wrist", "right_wrist")]  # fmt: skip

    def bowed(degrees: float) -> np.ndarray:
        body = standing(60)
        angle = np.radians(degrees) * np.sin(np.linspace(0.0, np.pi, 60))[:, None]
        pelvis = body[:, :1]
        y, z = body[:, upper, 1] - pelvis[..., 1], body[:, upper, 2] - pelvis[..., 2]
        body[:, upper, 1] = pelvis[..., 1] + np.cos(angle) * y - np.sin(angle) * z
        body[:, upper, 2] = pelvis[..., 2] + np.sin(angle) * y + np.cos(angle) * z
        return body

    assert judge(bowed(70), FPS, "bow", drop=0.25).passed
    assert judge(bowed(30), FPS, "bow").passed
    assert not judge(bowed(30), FPS, "bow", drop=0.25).passed


@pytest.mark.slow
@pytest.mark.parametrize("family", sorted(set(CORPUS_CHECKS) - {"bow"}))
def test_each_check_passes_its_corpus_family_and_fails_it_mirrored(clips, family):
    """Two of three clips of a family pass its check (its distances scaled to the clip's length); a sided
    check fails when asked for the other side, and fails on the clip mirrored left to right."""
    judged = 0
    passed = 0
    for clip in clips[family]:
        spec = CORPUS_CHECKS[family](clip.params[0], (len(clip.joints) - 1) / FPS)
        if spec is None:
            continue
        name, params = spec
        judged += 1
        passed += judge(clip.joints, FPS, name, **params).passed
        other = mirrored(params)
        if other is not None:
            assert not judge(clip.joints, FPS, name, **other).passed, (family, clip.params[0])
            assert not judge(mirror_joints(clip.joints), FPS, name, **params).passed, (family, clip.params[0])
    assert judged == 0 or passed >= 2 / 3 * judged


# Families whose checks other families pass by nature: a jog is a fast walk, a run a fast jog, a sit or a
# pick-up lowers the pelvis like a squat, a high wave raises the hand, a walk may curve (a turn), a slight
# bow or a turn in place keeps the body still.
OVERLAPS = {
    "walk": {"jog"}, "jog": {"run", "jump_forward"}, "run": {"jog"}, "turn": {"walk", "jog", "run"},
    "squat": {"sit", "pick_up"}, "sit": {"squat", "kneel", "pick_up"}, "raise_arms": {"wave", "pick_up"},
    "wave": {"raise_arms"}, "kick": {"hop"}, "idle": {"turn", "squat", "bow"},
}  # fmt: skip


def test_checks_reject_the_other_families(clips):
    """A family's check fails on every clip of every other family, except the natural overlaps above."""
    for family, make in CORPUS_CHECKS.items():
        specs = [make(c.params[0], 6.0) for c in clips[family]]
        specs = [s for s in specs if s is not None]
        if not specs:
            continue
        # A curving walk is checked as a turn; here the family's own check is wanted.
        name, params = next((s for s in specs if family == "turn" or s[0] != "turn"), specs[0])
        for other, others in clips.items():
            if other == family or other in OVERLAPS.get(family, set()):
                continue
            for clip in others:
                assert not judge(clip.joints, FPS, name, **params).passed, (family, other, clip.params[0])
