"""The whole-body, leg and locomotion families (procedural.paths, legwork, floorwork): physically valid
clips, motions that do what their parameters say (and fail the same checks when mirrored or standing
still), edges that keep the feet still for cross-fades, and captions whose sides match the motion."""

from __future__ import annotations

import re

import numpy as np
import pytest

from keytween.data.captions import FAMILY_KEYWORDS, PHRASES, VERBS, _render, describe, mentions_in_order
from keytween.data.corpus import generate_clip
from keytween.data.procedural import ACTION_GENERATORS
from keytween.data.procedural.body import EDGE_SECONDS, FPS
from keytween.data.procedural.checks import CHECKS, backward_share, headings, mirrored, turned
from keytween.data.procedural.floorwork import WRIST_ON_FLOOR
from keytween.data.procedural.rig import track_joints
from keytween.data.procedural.tracks import ActionContext, Track, neutral_stance, sample_style
from keytween.metrics import skating_ratio
from keytween.skeleton import PARENTS, TOE_JOINTS, bone_lengths

# Slow as a whole: its fixtures train, build a corpus or start a server (make test-fast leaves it out).
pytestmark = pytest.mark.slow

BODY_FAMILIES = (
    "walk_circle", "walk_curve", "zigzag", "walk_diagonal", "stop_and_go", "walk_stop", "start_walking",
    "walk_sideways", "walk_backward_curve", "spin", "jog_in_place", "march_in_place", "skip", "jumping_jacks",
    "jump_side", "jump_turn", "lunge", "balance", "stumble", "stairs_in_place", "crouch_walk", "sit_floor",
    "lie_down", "crawl",
)  # fmt: skip
# Families whose feet may both leave the floor.
AIRBORNE = {"skip", "jumping_jacks", "jump_side", "jump_turn", "jog_in_place"}
# Where the body rests on the floor, these joints are what touches it.
RESTING = [0, 1, 2, 4, 5, 20, 21]
SEEDS = range(3)
SIDE_KEYS = ("side", "leg", "first", "drift", "knee")


@pytest.fixture(scope="module")
def clips() -> dict[str, list]:
    return {family: [generate_clip(np.random.default_rng(seed), [family]) for seed in SEEDS] for family in CHECKS}


def test_every_family_is_registered_with_captions_and_a_check():
    for family in BODY_FAMILIES:
        assert family in ACTION_GENERATORS and family in PHRASES and family in FAMILY_KEYWORDS and family in CHECKS
    assert len(ACTION_GENERATORS) >= 20 + len(BODY_FAMILIES)


@pytest.mark.parametrize("family", BODY_FAMILIES)
def test_clips_are_physically_valid(clips, family):
    rest = bone_lengths().numpy()[1:]
    for clip in clips[family]:
        j = clip.joints
        assert len(j) <= 10 * FPS + 1
        assert np.abs(np.linalg.norm(j[:, 1:] - j[:, list(PARENTS[1:])], axis=-1) - rest).max() < 1e-6
        toes = j[:, list(TOE_JOINTS)]
        planted = (toes[:-1, :, 1] < 0.005) & (toes[1:, :, 1] < 0.005)
        step = np.linalg.norm(toes[1:, :, [0, 2]] - toes[:-1, :, [0, 2]], axis=-1)
        assert not planted.any() or step[planted].max() < 1e-4  # a planted toe stays within 0.1 mm
        assert skating_ratio(j, FPS) == 0.0 and skating_ratio(j, FPS, window_s=0) == 0.0
        # On the floor: the toes stand on it, nothing goes through it, the hands at most rest on it.
        assert abs(toes[..., 1].min()) < 1e-9 and np.delete(j, list(TOE_JOINTS), axis=1)[..., 1].min() > 0.02
        assert j[:, [20, 21], 1].min() > WRIST_ON_FLOOR - 0.01
        # Both feet off the floor only in jumps, hops and skips (or where the body rests on the floor).
        supported = (toes[..., 1] < 0.05).any(-1) | (j[:, RESTING, 1] < 0.15).any(-1)
        assert family in AIRBORNE or supported.all()


@pytest.mark.parametrize("family", BODY_FAMILIES)
def test_edges_keep_the_toes_still(family):
    for seed in SEEDS:
        rng = np.random.default_rng(100 + seed)
        style = sample_style(rng)
        stance = neutral_stance(np.array([0.3, -0.2]), float(rng.uniform(-np.pi, np.pi)), style)
        segment = ACTION_GENERATORS[family](ActionContext(rng, style, stance))
        assert segment.family == family and all(isinstance(v, (int, float, str, bool)) for v in segment.params.values())
        toe = segment.track.toe
        edge = int(EDGE_SECONDS * FPS)
        assert np.allclose(toe[:edge], stance.toe, atol=1e-9)
        assert np.allclose(toe[-edge:], toe[-1], atol=1e-9) and np.allclose(toe[-1, :, 1], 0.0)
        # The track starts standing on the stance it was given.
        assert np.allclose(segment.track.root_xz[0], stance.center(), atol=1e-3)
        assert abs(segment.track.heading[0] - stance.heading) < 1e-3
        # ... and ends standing on its last stance, so the next action starts where this one stops.
        end = segment.track.end_stance()
        assert np.allclose(segment.track.root_xz[-1], end.center(), atol=1e-3)
        assert abs(segment.track.heading[-1] - end.heading) < 1e-3


@pytest.mark.parametrize("family", sorted(CHECKS))
def test_each_motion_does_what_its_parameters_say(clips, family):
    """Its check passes on its own clips; the mirrored clip fails it where the action has a side, and so
    does standing still."""
    style = sample_style(np.random.default_rng(0))
    still = track_joints(Track.hold(neutral_stance(np.zeros(2), 0.4, style), style, 160))
    check = CHECKS[family]
    for clip in clips[family]:
        params = clip.params[0]
        assert check(clip.joints, params, FPS) is None, (params, check(clip.joints, params, FPS))
        if any(key in params for key in SIDE_KEYS):
            assert check(mirrored(clip.joints), params, FPS) is not None, params
        assert check(still, params, FPS) is not None


def test_left_turns_are_counter_clockwise_and_left_is_plus_x():
    """The conventions the checks rest on, measured on the rig: heading 0 faces +Z, the left hip is at +X,
    and a spin to the left increases the heading (counter-clockwise seen from above, +Y up)."""
    style = sample_style(np.random.default_rng(1))
    stand = track_joints(Track.hold(neutral_stance(np.zeros(2), 0.0, style), style, 3))
    assert stand[0, 1, 0] > stand[0, 2, 0] and abs(headings(stand)[0]) < 1e-6
    rng = np.random.default_rng(3)
    for _ in range(4):
        segment = ACTION_GENERATORS["spin"](ActionContext(rng, style, neutral_stance(np.zeros(2), 0.0, style)))
        joints = track_joints(segment.track)
        turn = turned(joints)
        assert np.sign(turn) == (1 if segment.params["side"] == "left" else -1)
        # Counter-clockwise from above: the facing vector's cross product with its later self points up.
        h = headings(joints)
        quarter = int(np.argmax(np.abs(h - h[0]) > np.pi / 4))
        f0, f1 = np.array([np.sin(h[0]), 0, np.cos(h[0])]), np.array([np.sin(h[quarter]), 0, np.cos(h[quarter])])
        assert np.sign(np.cross(f0, f1)[1]) == np.sign(turn)  # z x x = +y: a left (+yaw) turn


def test_sideways_families_move_to_the_side_they_name(clips):
    """Today's side_step, the new walk_sideways and jump_side: 'left' moves towards the body's left."""
    for family in ("side_step", "walk_sideways", "jump_side"):
        for seed in range(6):
            clip = generate_clip(np.random.default_rng(seed), [family])
            j = clip.joints
            h0 = headings(j)[0]
            left = (j[-1, 0, [0, 2]] - j[0, 0, [0, 2]]) @ [np.cos(h0), -np.sin(h0)]
            assert np.sign(left) == (1 if clip.params[0]["side"] == "left" else -1), (family, clip.params)


def test_hop_and_balance_name_the_standing_leg(clips):
    for family in ("hop", "balance"):
        for clip in clips[family]:
            leg = 0 if clip.params[0]["leg"] == "left" else 1
            toes = clip.joints[:, list(TOE_JOINTS), 1]
            assert toes[:, 1 - leg].max() > 0.15 > toes[:, leg].max() or family == "hop"
            assert (toes[:, 1 - leg] > 0.12).sum() > 2 * (toes[:, leg] > 0.12).sum()


def test_backward_curve_walks_backwards_and_reports_its_drift(clips):
    for clip in clips["walk_backward_curve"]:
        params = clip.params[0]
        assert backward_share(clip.joints, FPS) > 0.9
        assert params["drift"] != params["side"]  # the back leads, so the path bends away from the turn


def _phrases(family: str, params: dict, count: int = 60) -> list[str]:
    rng = np.random.default_rng(7)
    return [_render(PHRASES[family](params, rng, bool(k % 3)), k % 2) for k in range(count)]


@pytest.mark.parametrize("family", BODY_FAMILIES)
def test_captions_name_the_family_and_only_its_sides(clips, family):
    """Every wording, in the third person and as a gerund, carries a keyword of its family and names no side
    the motion does not have; several wordings per family; every verb is known."""
    for clip in clips[family]:
        params = clip.params[0]
        sides = {params[k] for k in SIDE_KEYS if k in params}
        if family == "balance":
            sides.add("right" if params["leg"] == "left" else "left")  # the lifted foot is named too
        texts = _phrases(family, params)
        assert len(set(texts)) >= 4
        for text in texts:
            assert any(k in text for k in FAMILY_KEYWORDS[family]), text
            assert set(re.findall(r"\b(left|right)\b", text)) <= sides, (text, params)
            assert "  " not in text and not text.endswith(" ")
        rng = np.random.default_rng(1)
        for _ in range(20):
            for verb, _rest in PHRASES[family](params, rng, True):
                assert not verb or verb in VERBS


def test_sequences_name_the_actions_in_order():
    rng = np.random.default_rng(11)
    for _ in range(6):
        families = [str(f) for f in rng.choice(BODY_FAMILIES, size=2, replace=False)]
        clip = generate_clip(rng, families)
        assert [a.label for a in clip.actions] == families
        assert all(mentions_in_order(text, families) for text in clip.captions), clip.captions
    text = describe(np.random.default_rng(0), [("walk_circle", {"side": "left", "portion": "full", "pace": "slow",
                                                                "radius": 1.2})], 3)  # fmt: skip
    assert len(text) == 3 and all(re.search(r"circ", t.lower()) and "right" not in t for t in text)


@pytest.mark.parametrize("family", sorted(CHECKS))
def test_checks_pass_across_many_parameter_draws(family):
    """More seeds than the fixture, for parameter combinations a few clips would miss (short walks, slow
    paces, many crawl cycles): every clip does what its parameters say and fits a 10 s clip."""
    for seed in range(10, 14 if family == "crawl" else 22):
        clip = generate_clip(np.random.default_rng(seed), [family])
        assert len(clip.joints) <= 10 * FPS + 1
        assert CHECKS[family](clip.joints, clip.params[0], FPS) is None, clip.params
