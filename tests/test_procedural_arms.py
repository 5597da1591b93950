"""The arm, idle and dance families: physically valid clips, hands where the inverse kinematics puts them,
physical checks that pass on their own clips and fail on others, and captions whose sides and counts
match the motion."""

from __future__ import annotations

import re

import numpy as np
import pytest

from keytween.data.captions import describe, mentions_in_order, number_word
from keytween.data.corpus import generate_clip
from keytween.data.procedural import ACTION_GENERATORS, ActionContext, neutral_stance, sample_style, track_joints
from keytween.data.procedural.armik import reach_to, wrist_positions
from keytween.data.procedural.body import EDGE_SECONDS, FPS
from keytween.data.procedural.checks_arms import CHECKS, body_frame, check
from keytween.data.procedural.tracks import Track
from keytween.metrics import skating_ratio
from keytween.skeleton import PARENTS, TOE_JOINTS, bone_lengths

# Slow as a whole: its fixtures train, build a corpus or start a server (make test-fast leaves it out).
pytestmark = pytest.mark.slow

FAMILIES = (
    "clap", "point", "throw", "catch", "reach", "push", "pull", "carry", "arm_circles", "walk_while", "punch",
    "kick", "shrug", "scratch_head", "hands_on_hips", "cross_arms", "check_watch", "salute", "head_gesture", "dance",
)  # fmt: skip
# Families whose feet leave the floor (one at a time): steps, kicks, a step-touch.
STEPPING = {"throw", "carry", "walk_while", "kick", "dance"}
SEEDS = range(3)
# Checked too: the bow (gestures), whose deep bow bends the trunk 65-85 degrees.
CHECKED = FAMILIES + ("bow",)


@pytest.fixture(scope="module")
def clips():
    return {
        (family, seed): generate_clip(np.random.default_rng(seed), [family]) for family in CHECKED for seed in SEEDS
    }


def test_families_are_registered_with_checks():
    assert set(FAMILIES) <= set(ACTION_GENERATORS)
    assert set(CHECKED) <= set(CHECKS)


@pytest.mark.parametrize("family", FAMILIES)
def test_clips_are_physically_valid(clips, family):
    rest = bone_lengths().numpy()[1:]
    for seed in SEEDS:
        joints = clips[family, seed].joints
        lengths = np.linalg.norm(joints[:, 1:] - joints[:, list(PARENTS[1:])], axis=-1)
        assert np.abs(lengths - rest).max() < 1e-6
        toes = joints[:, list(TOE_JOINTS)]
        assert joints[..., 1].min() > -1e-6 and toes[..., 1].min() < 1e-3  # on the floor, never below it
        planted = (toes[:-1, :, 1] < 0.005) & (toes[1:, :, 1] < 0.005)
        slide = np.linalg.norm(toes[1:, :, [0, 2]] - toes[:-1, :, [0, 2]], axis=-1)[planted]
        assert slide.max(initial=0.0) < 1e-6
        assert skating_ratio(joints, FPS) == 0.0
        if family in STEPPING:
            assert toes[..., 1].min(-1).max() < 0.05  # one foot always on the floor
        else:
            assert toes[..., 1].max() < 0.05  # both feet stay down
        # No joint jumps: the fastest joint (a punching or throwing wrist, a kicking foot) stays below 12 m/s.
        assert np.linalg.norm(np.diff(joints, axis=0), axis=-1).max() * FPS < 12.0


@pytest.mark.parametrize("family", FAMILIES)
def test_toes_are_still_at_both_edges(family):
    edge = int(EDGE_SECONDS * FPS)
    for seed in SEEDS:
        rng = np.random.default_rng(100 + seed)
        style = sample_style(rng)
        segment = ACTION_GENERATORS[family](ActionContext(rng, style, neutral_stance(np.zeros(2), 0.4, style)))
        toe = segment.track.toe
        assert np.abs(toe[:edge] - toe[0]).max() < 1e-9 and np.abs(toe[-edge:] - toe[-1]).max() < 1e-9


@pytest.mark.parametrize("family", CHECKED)
def test_each_family_passes_its_own_check(clips, family):
    for seed in SEEDS:
        clip = clips[family, seed]
        passed, measured = check(family, clip.joints, clip.params[0])
        assert passed, (seed, clip.params[0], measured)


def _contrary(params: dict) -> dict | None:
    """The parameters with their sides (or a bow's depth) swapped, if they have any."""
    swap = {"left": "right", "right": "left", "slight": "deep", "deep": "slight"}
    out, changed = dict(params), False
    for key in ("hand", "leg", "direction", "depth"):
        if params.get(key) in swap:
            out[key], changed = swap[params[key]], True
    if "sides" in params and params.get("hand") in swap:
        out["sides"] = [swap[s] for s in params["sides"]]
    return out if changed else None


@pytest.mark.parametrize("family", CHECKED)
def test_checks_reject_the_other_side_and_standing_still(clips, family):
    still = generate_clip(np.random.default_rng(0), ["idle"]).joints
    for seed in SEEDS:
        clip = clips[family, seed]
        assert not check(family, still, clip.params[0])[0]
        mirrored = _contrary(clip.params[0])
        if mirrored is not None and family not in {"scratch_head", "check_watch"}:
            assert not check(family, clip.joints, mirrored)[0], (seed, clip.params[0])


def test_a_left_action_moves_the_left_wrist_and_a_right_one_the_right():
    seen = set()
    for seed in range(40):
        rng = np.random.default_rng(seed)
        style = sample_style(rng)
        segment = ACTION_GENERATORS["point"](ActionContext(rng, style, neutral_stance(np.zeros(2), 1.0, style)))
        joints = track_joints(segment.track)
        travel = np.linalg.norm(joints[:, [20, 21]] - joints[:1, [20, 21]], axis=-1).max(0)
        hand = segment.params["hand"]
        assert travel[0 if hand == "left" else 1] > 0.4 > travel[1 if hand == "left" else 0]
        if segment.params["direction"] in {"left", "right"}:
            # Pointing to the left goes towards +X of the body (its left), whatever the heading.
            lateral = body_frame(joints)[:, 20 if hand == "left" else 21, 0]
            assert np.sign(lateral[np.argmax(np.abs(lateral))]) == (1 if segment.params["direction"] == "left" else -1)
        seen.add((hand, segment.params["direction"]))
        if {"left", "right"} <= {d for _, d in seen} and {"left", "right"} <= {h for h, _ in seen}:
            break
    assert {"left", "right"} <= {h for h, _ in seen} and {"left", "right"} <= {d for _, d in seen}


def test_inverse_kinematics_puts_the_wrist_on_reachable_targets():
    """Targets made by posing the arm at random (so they can be reached) are met to the millimetre."""
    rng = np.random.default_rng(3)
    style = sample_style(rng)
    for side in (0, 1):
        track = Track.hold(neutral_stance(np.zeros(2), 2.0, style), style, 40)
        posed = Track.hold(neutral_stance(np.zeros(2), 2.0, style), style, 40)
        posed.body[:, 16 + side] = rng.uniform([-0.3, -0.6, 0.0], [2.0, 0.6, 2.0], (40, 3))
        posed.body[:, 18 + side, 1] = rng.uniform(0.2, 2.2, 40)
        target = wrist_positions(posed, side)
        reach_to(track, side, target, np.ones(40))
        assert np.abs(track_joints(track)[:, 20 + side] - target).max() < 2e-3
        # Only that arm moved.
        assert np.array_equal(track.body[:, 17 - side], posed.body[:, 17 - side])


def test_punches_reach_out_fast_and_kicks_reach_high():
    reaches, speeds, ankles = [], [], []
    for seed in range(12):
        for family in ("punch", "kick"):
            clip = generate_clip(np.random.default_rng(seed), [family])
            params, b = clip.params[0], body_frame(clip.joints)
            if family == "punch" and params["kind"] == "straight":
                for side in {("left", "right").index(s) for s in params["sides"]}:
                    reaches.append(b[:, 20 + side, 2].max())
                    speeds.append(np.linalg.norm(np.diff(clip.joints[:, 20 + side], axis=0), axis=-1).max() * FPS)
            if family == "kick" and params["height"] == "high":
                ankles.append(clip.joints[:, 7 if params["leg"] == "left" else 8, 1].max())
    assert reaches and min(reaches) > 0.5 and min(speeds) > 4.0
    assert ankles and min(ankles) > 0.85


_SIDE_WORD = re.compile(r"\b(left|right)\b")


@pytest.mark.parametrize("family", FAMILIES)
def test_captions_name_the_family_and_its_side_and_count(clips, family):
    for seed in SEEDS:
        params = clips[family, seed].params[0]
        side = params.get("hand", params.get("leg"))
        for k in range(8):
            for text in describe(np.random.default_rng(k), [(family, params)], 5):
                assert mentions_in_order(text, [family]), text
                words = set(_SIDE_WORD.findall(text.lower()))
                if side in {"left", "right"} and params.get("direction") in {None, "forward", "up", side}:
                    assert words <= {side}, (params, text)
                if "count" in params:
                    count = params["count"]
                    assert ("twice" in text) <= (count == 2), (params, text)
                    for n in range(3, 13):
                        if f"{number_word(n)} times" in text or f"{number_word(n)} punches" in text:
                            assert n == count, (params, text)


def test_actions_compose_into_sequences_with_while_and_counts(clips):
    clip = generate_clip(np.random.default_rng(11), ["walk_while", "clap", "dance"])
    assert [a.label for a in clip.actions] == ["walk_while", "clap", "dance"]
    assert all(mentions_in_order(text, ["walk_while", "clap", "dance"]) for text in clip.captions)
    walking = [clips["walk_while", seed].params[0] for seed in SEEDS]
    texts = [t for k in range(10) for p in walking for t in describe(np.random.default_rng(k), [("walk_while", p)])]
    assert any(" while " in t for t in texts)
    for count, word in ((2, "twice"), (3, "three times")):
        params = {"count": count, "height": "chest"}
        texts = [t for k in range(20) for t in describe(np.random.default_rng(k), [("clap", params)])]
        assert any(word in t for t in texts)


def test_standing_idles_pass_their_check_and_walking_fails_it():
    for seed in range(6):
        clip = generate_clip(np.random.default_rng(seed), ["idle"])
        passed, measured = check("idle", clip.joints, clip.params[0])
        assert passed and measured["drift"] < 0.1, (clip.params[0], measured)
    walking = generate_clip(np.random.default_rng(0), ["walk"]).joints
    assert not any(check("idle", walking, {"kind": kind})[0] for kind in ("still", "look", "shift"))


@pytest.mark.parametrize("family", FAMILIES)
def test_actions_fit_the_time_they_may_take(family):
    """With the whole clip's 10 s to fill, no action takes more (the corpus's clips are 2-10 s)."""
    for seed in range(12):
        rng = np.random.default_rng(200 + seed)
        style = sample_style(rng)
        context = ActionContext(rng, style, neutral_stance(np.zeros(2), 0.0, style), max_seconds=10.0)
        assert ACTION_GENERATORS[family](context).track.frames <= 201
