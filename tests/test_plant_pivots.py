"""Held toes and short swings (session 13): a toe contact ends where the network's foot has glided on past
it (contacts.toe_pivots), a step gets the frames its length needs (swing.widen_swings), and a foot
pivoting on its held toe keeps the network's heading (plant._pivot) instead of flipping over the toe; a
shuffle "in contact" is split into steps (contacts.split_glides). Session 14: a foot that lands just before
a keyframe on the floor lands at the key (contacts.keyed_landings)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from keytween.metrics import animation_report
from keytween.skeleton import Skeleton
from keytween.solve import FOOT_JOINTS, SolveConfig, solve
from keytween.solve.contacts import ContactConfig, keyed_landings, split_glides, toe_pivots
from keytween.solve.plant import _pivot
from keytween.solve.swing import MINIMUM_JERK_ACCELERATION, SwingConfig, runs, widen_swings
from test_solve import rigid_clip

KEYED_LANDING_GAP = ContactConfig.keyed_landing_gap
KEYED_LANDING_RADIUS = ContactConfig.keyed_landing_radius
MAX_STANCE_TRAVEL = ContactConfig.max_stance_travel
TOE_SLACK = ContactConfig.toe_slack
SHORTEST_PLANT = SwingConfig.shortest_plant
SWING_ACCELERATION = SwingConfig.swing_acceleration

FPS = 20.0
FOOT = 0.14  # toe bone length (m)


def gliding_foot(frames: int, glide: float, start: int, end: int):
    """Ankle and toe paths (frames, 3) of a rigid foot pointing along +z (toe ahead of the ankle) that
    stands still before `start` and glides `glide` m forward by `end`, then stands still again."""
    z = glide * np.clip((np.arange(frames) - start) / max(end - start, 1), 0.0, 1.0)
    toe = np.stack([np.zeros(frames), np.zeros(frames), z + FOOT], axis=1)
    ankle = np.stack([np.zeros(frames), np.full(frames, 0.07), z + 0.1], axis=1)
    return ankle, toe


@settings(max_examples=40, deadline=None)
@given(glide=st.floats(0.0, 0.8), length=st.integers(3, 14))
def test_a_toe_contact_ends_where_the_foot_has_glided_on_past_it(glide, length):
    frames = 30
    ankle, toe = gliding_foot(frames, glide, 8, 8 + length)
    foot = np.zeros((frames, 2), bool)
    foot[8 : 8 + length, 1] = True  # the toe's contact; the heel is up
    kept = toe_pivots(foot, ankle, toe, FOOT, np.zeros(frames, bool))
    assert not kept[:, 0].any() and not (kept[:, 1] & ~foot[:, 1]).any()  # only ever shortened
    held = np.flatnonzero(kept[:, 1])
    if len(held):
        assert len(runs(kept[:, 1])) == 1  # shortened at its ends, never split
        place = np.median(toe[held], axis=0)
        away = np.linalg.norm((ankle[held] - place)[:, [0, 2]], axis=-1)
        assert away[0] <= FOOT + TOE_SLACK + 1e-9 and away[-1] <= FOOT + TOE_SLACK + 1e-9
    if glide <= TOE_SLACK:  # a toe that barely moves keeps its whole contact
        assert np.array_equal(kept, foot)


def test_a_toe_contact_with_its_heel_down_or_at_a_keyframe_is_kept():
    frames = 30
    ankle, toe = gliding_foot(frames, 0.6, 8, 20)
    foot = np.zeros((frames, 2), bool)
    foot[8:20] = True  # the ankle is in contact too: the foot is flat, not pivoting
    assert np.array_equal(toe_pivots(foot, ankle, toe, FOOT, np.zeros(frames, bool)), foot)
    foot[:, 0] = False
    keyed = np.zeros(frames, bool)
    keyed[12] = True
    assert np.array_equal(toe_pivots(foot, ankle, toe, FOOT, keyed), foot)
    assert not np.array_equal(toe_pivots(foot, ankle, toe, FOOT, np.zeros(frames, bool)), foot)


def _needed(step: float) -> int:
    return int(np.ceil(np.sqrt(MINIMUM_JERK_ACCELERATION * step / SWING_ACCELERATION) * FPS))


@settings(max_examples=60, deadline=None)
@given(step=st.floats(0.1, 3.0), gap=st.integers(1, 12), before=st.integers(1, 10), after=st.integers(1, 10))
def test_a_step_takes_the_frames_its_length_needs_from_the_plants_beside_it(step, gap, before, after):
    frames = before + gap + after
    planted = np.zeros(frames, bool)
    planted[:before] = planted[before + gap :] = True
    x = np.where(np.arange(frames) < before + gap, 0.0, step)
    x[before : before + gap] = np.linspace(0.0, step, gap + 2)[1:-1]
    toe = np.stack([np.zeros(frames), np.zeros(frames), x], axis=1)
    release = widen_swings(planted, toe - [0, 0, FOOT], toe, np.zeros(frames, bool), FPS)
    assert not (release & ~planted).any()
    left = planted & ~release
    # Each plant keeps SHORTEST_PLANT frames or the ones it had; the frames it gives are next to the swing.
    for kept, had in ((left[:before].sum(), before), (left[before + gap :].sum(), after)):
        assert kept >= min(had, SHORTEST_PLANT)
    assert len(runs(~left[1:-1])) <= 1 or not left[1:-1].any()
    span = (gap + 1) + release.sum()
    if release.any():
        assert span <= max(_needed(step), gap + 1)
    possible = max(0, before - SHORTEST_PLANT) + max(0, after - SHORTEST_PLANT)
    assert span >= min(_needed(step), gap + 1 + possible)


def test_a_swing_never_takes_a_keyed_plant_frame():
    frames = 20
    planted = np.ones(frames, bool)
    planted[9:11] = False  # a 1.2 m step in 3 frames
    toe = np.zeros((frames, 3))
    toe[11:, 2] = 1.2
    toe[9:11, 2] = [0.4, 0.8]
    fixed = np.zeros(frames, bool)
    fixed[8] = fixed[11] = True  # keyframes of the leg on both plants' frames next to the swing
    assert not widen_swings(planted, toe, toe, fixed, FPS).any()
    fixed[11] = False
    release = widen_swings(planted, toe, toe, fixed, FPS)
    assert release.any() and not release[:9].any()  # only the plant after it gives frames


@settings(max_examples=60, deadline=None)
@given(
    heading=st.floats(-np.pi, np.pi),
    pitch=st.floats(-1.2, 1.5),
    lowest=st.floats(0.0, 0.1),
    toe_height=st.floats(0.0, 0.05),
)
def test_a_pivoting_foot_keeps_its_length_and_heading_and_its_ankle_off_the_floor(heading, pitch, lowest, toe_height):
    foot = np.array([[np.cos(pitch) * np.sin(heading), np.sin(pitch), np.cos(pitch) * np.cos(heading)]]) * 0.3
    toe = np.array([[0.2, toe_height, -0.4]])
    ankle = _pivot(toe, foot, FOOT, lowest)
    assert np.linalg.norm(ankle - toe) == pytest.approx(FOOT, abs=1e-9)
    assert ankle[0, 1] >= min(lowest, toe_height + FOOT) - 1e-9
    flat = (ankle - toe)[0, [0, 2]]
    if np.linalg.norm(flat) > 1e-6 and abs(np.cos(pitch)) > 1e-3:
        assert (
            np.arctan2(flat[0], flat[1]) == pytest.approx(heading, abs=1e-6)
            or abs(abs(np.arctan2(flat[0], flat[1]) - heading) - 2 * np.pi) < 1e-6
        )
    if toe_height + FOOT * np.sin(pitch) >= lowest:  # high enough already: the network's own foot
        np.testing.assert_allclose(ankle, toe + FOOT * foot / np.linalg.norm(foot), atol=1e-12)


def test_a_foot_gliding_past_its_held_toe_does_not_flip_over_it():
    # The network's foot glides 0.4 m forward while its toe is held: the old rule aimed the ankle at its
    # own (gliding) target, which passes over the held toe and turned the foot round in a frame or two.
    frames = 20
    ankle, toe = gliding_foot(frames, 0.4, 4, 16)
    held = np.repeat(np.median(toe, axis=0, keepdims=True), frames, axis=0)
    pivoted = _pivot(held, ankle - toe, FOOT, 0.035)
    speed = np.linalg.norm(np.diff(pivoted, axis=0), axis=-1) * FPS
    assert speed.max() < 1e-9  # the foot keeps its heading and pitch: the ankle stays put about the toe
    old = held + FOOT * (ankle - held) / np.linalg.norm(ankle - held, axis=-1, keepdims=True)
    assert (np.linalg.norm(np.diff(old, axis=0), axis=-1) * FPS).max() > 1.0  # the flip the old rule made


def test_a_long_shuffle_is_split_into_stances_in_turn_and_short_stances_are_kept():
    frames = 60
    joints = np.zeros((frames, 22, 3))
    joints[:, 0, 2] = np.linspace(0.0, 3.0, frames)  # the pelvis travels 3 m ...
    contacts = np.ones((frames, 4), bool)  # ... with both feet "in contact" all along
    split = split_glides(contacts, joints, np.zeros((frames, 4), bool))
    assert not (split & ~contacts).any()
    travel = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(joints[:, 0, 2])))])
    starts = {}
    for side in range(2):
        stances = runs(split[:, 2 * side : 2 * side + 2].any(-1))
        assert len(stances) >= int(np.ceil(3.0 / MAX_STANCE_TRAVEL))
        assert all(travel[end - 1] - travel[start] <= MAX_STANCE_TRAVEL + 0.06 for start, end in stances)
        assert np.array_equal(split[:, 2 * side], split[:, 2 * side + 1])  # ankle and toe together
        starts[side] = {start for start, _ in stances[1:]}
    assert not starts[0] & starts[1]  # the feet step in turn, not together
    keyed = np.zeros((frames, 4), bool)
    keyed[:, :2] = True  # the left foot keyed all along: never split
    assert split_glides(contacts, joints, keyed)[:, :2].all()
    joints[:, 0, 2] = np.linspace(0.0, 0.5, frames)  # a stance while the pelvis moves 0.5 m: kept whole
    assert np.array_equal(split_glides(contacts, joints, np.zeros((frames, 4), bool)), contacts)


def test_a_body_gliding_on_planted_feet_steps_without_pops():
    skeleton = Skeleton.default()
    # The network's shuffle: the whole body and both feet glide forward at 1 m/s for 4 s, feet on the floor.
    clip = rigid_clip(skeleton, frames=80, speed=1.0, swing=0.1)
    clip[..., 1] -= clip[:, list(FOOT_JOINTS), 1].min()
    result = solve(clip, FPS, skeleton, None, None, SolveConfig.for_generation())
    report = animation_report(result.joints, FPS)
    assert report["peak_joint_acceleration_m_per_s2"] <= 150 and report["peak_joint_speed_m_per_s"] <= 12
    assert report["foot_glide_cm_per_s"] <= 6
    for side in range(2):
        stances = runs(result.contacts[:, 2 * side : 2 * side + 2].any(-1))
        assert len(stances) >= 3  # it steps: the 4 m are not one stance per foot


@settings(max_examples=80, deadline=None)
@given(gap=st.integers(1, 6), offset=st.floats(0.0, 0.6), after=st.booleans())
def test_a_foot_landing_just_before_a_keyed_floor_contact_lands_at_the_key(gap, offset, after):
    # The left foot lands (ankle and toe in contact) on frames 10-13, `offset` m behind the place where a
    # keyframe at frame 14 + gap puts its toe on the floor (gap frames without contact between); with
    # `after`, the keyed contact comes first instead (frames 10-13 keyed, the landing gap frames later):
    # that near and that soon, the foot stays on its key through the later contact instead of leaping
    # to a place of its own.
    frames = 40
    contacts = np.zeros((frames, 4), bool)
    feet = np.zeros((frames, 4, 3))
    keys = np.zeros((frames, 4, 3))
    keyed_low = np.zeros((frames, 4), bool)
    landing, key = (slice(10, 14), 14 + gap) if not after else (slice(14 + gap, 18 + gap), 13)
    contacts[landing, :2] = True
    feet[landing, :2, 2] = -offset
    contacts[key, 1] = keyed_low[key, 1] = True
    if after:
        contacts[10:14, 1] = keyed_low[10:14, 1] = True
    merged = keyed_landings(contacts, feet, keys, keyed_low, FPS)
    joins = gap <= round(KEYED_LANDING_GAP * FPS) and offset <= KEYED_LANDING_RADIUS
    if joins and not after:
        assert merged[10 : key + 1, 1].all()  # one stance of the toe, from the landing to the key
        assert not merged[10:key, 0].any()  # the heel is not held behind it
    elif joins:
        assert merged[10 : 18 + gap, 1].all()  # one stance of the toe, from the key to the later contact's end
        assert not merged[14 + gap : 18 + gap, 0].any()  # the heel is not held apart from it
    else:
        assert np.array_equal(merged, contacts)  # a step of its own, or a foot stepping off later
    assert np.array_equal(merged[:, 2:], contacts[:, 2:])  # the other foot is left alone


@pytest.mark.parametrize(("after", "held"), [(0.9, True), (1.9, False)])
def test_a_toe_skating_on_with_the_body_after_a_step_stays_in_contact(after, held):
    # A toe on the floor throughout: still at a step for 10 frames, then moving at `after` m/s under a body
    # at 0.9 m/s. Skating with the body, the whole stretch is one stance (split_glides makes steps of it if
    # the body travels too far); a foot that overtakes the body is swinging, and gets no contact.
    from keytween.solve.contacts import _slides

    frames = 30
    height = np.full((frames, 4), 0.005)
    height[:, [0, 2]] = 0.05 + 0.005
    speed = np.zeros((frames, 4))
    speed[10:, 1] = after
    pelvis_speed = np.full(frames, 0.9)
    pelvis = np.zeros((frames, 3))
    pelvis[:, 2] = np.cumsum(pelvis_speed) / 20
    found = np.zeros((frames, 4), dtype=bool)
    found[:10, :2] = True
    limit = np.array([0.1, 0.05, 0.1, 0.05])
    slides = _slides(height, speed, pelvis, pelvis_speed, limit, 20.0, found, 0.15)
    assert slides[10:, 1].all() == held
    assert slides[10:, 0].all() == held  # the ankle, low too, with it
    assert not slides[:10, :2].any()  # the step's frames are the other rules'
