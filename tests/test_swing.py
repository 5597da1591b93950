"""Feet between plants (solve.swing) and the solve's treatment of steps, single-joint keys and close keys."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from keytween.corrections import falloff_weights
from keytween.skeleton import NUM_JOINTS, Skeleton, forward_kinematics
from keytween.solve import SolveConfig, solve
from keytween.solve.contacts import detect_contacts
from keytween.solve.swing import SwingConfig, edge_progress, fold_ceiling, minimum_jerk, step_lift, swing_targets

FPS = 20.0
MAX_LIFT, MIN_LIFT, STEP_HEIGHT = SwingConfig.max_lift, SwingConfig.min_lift, SwingConfig.step_height


def dragging_foot(frames: int = 30, plant: int = 8, length: float = 0.9, seed: int = 0):
    """Ankle and toe targets of one foot: planted at x = 0 for `plant` frames, then dragged forward along the
    floor at an uneven speed, wobbling sideways (the network's shuffle), then planted `length` further on."""
    rng = np.random.default_rng(seed)
    x = np.zeros(frames)
    moving = frames - 2 * plant
    x[plant : plant + moving] = np.sort(rng.uniform(0, length, moving))
    x[plant + moving :] = length
    z = np.zeros(frames)
    z[plant : plant + moving] = rng.normal(0, 0.01, moving)
    toe = np.stack([x + 0.15, np.zeros(frames), z], axis=1)
    ankle = np.stack([x, np.full(frames, 0.08), z], axis=1)
    planted = np.zeros(frames, bool)
    planted[:plant] = planted[plant + moving :] = True
    return ankle, toe, planted


def _polyline_distance(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance of each point (n, 3) to the polyline path (m, 3)."""
    a, b = path[:-1], path[1:]
    ab = b - a
    t = np.clip(np.einsum("pmc,mc->pm", points[:, None] - a[None], ab) / np.maximum((ab**2).sum(-1), 1e-12), 0, 1)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None] - closest, axis=-1).min(axis=1)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), length=st.floats(0.1, 1.6), plant=st.integers(2, 10))
def test_a_step_keeps_its_plants_and_its_path_and_moves_smoothly_clear_of_the_floor(seed, length, plant):
    ankle, toe, planted = dragging_foot(frames=2 * plant + 12, plant=plant, length=length, seed=seed)
    new_ankle, new_toe = swing_targets(ankle, toe, planted, np.ones(len(ankle), bool), FPS, 0.0)
    # The plants are untouched, the foot leaves and reaches them at rest (minimum-jerk timing).
    assert np.array_equal(new_ankle[planted], ankle[planted]) and np.array_equal(new_toe[planted], toe[planted])
    speed = np.linalg.norm(np.diff(new_toe[:, [0, 2]], axis=0), axis=-1) * FPS
    swing = slice(plant - 1, plant + 12)
    assert speed[plant - 1] < 0.2 * speed[swing].max() and speed[plant + 11] < 0.2 * speed[swing].max()
    # Horizontally the foot stays on its own path ...
    assert _polyline_distance(new_toe * [1, 0, 1], toe * [1, 0, 1]).max() < 1e-9
    # ... and goes forward only (progress along the path never decreases).
    assert np.all(np.diff(new_toe[:, 0]) >= -1e-12)
    # Mid-swing the toe is lifted as a real step as long as its path lifts it, never more.
    path = np.linalg.norm(np.diff(0.5 * (ankle + toe)[:, [0, 2]], axis=0), axis=-1).sum()
    middle = plant + 5
    assert new_toe[middle, 1] >= step_lift(path) * np.sin(np.pi * 6 / 13) - 1e-9
    assert new_toe[:, 1].max() <= step_lift(path) + 1e-9


def test_step_lift_follows_real_steps_from_a_walk_to_a_run():
    # Medians of real Bandai-Namco steps (docs/assets/swing-heights.json): walks lift the toe 6-9 cm,
    # running strides 2-3 m long 28-46 cm.
    lengths = np.linspace(0.0, 6.0, 121)
    lifts = np.array([step_lift(length) for length in lengths])
    # Any step lifts the toe MIN_LIFT at least (a stance split into short steps would slide along the floor).
    assert np.all(np.diff(lifts) >= 0) and lifts.max() == MAX_LIFT and lifts[0] == MIN_LIFT
    assert 0.04 <= step_lift(0.6) <= 0.07 and 0.07 <= step_lift(1.0) <= 0.11
    assert 0.18 <= step_lift(2.25) <= 0.30 and 0.30 <= step_lift(2.75) <= 0.50


@settings(max_examples=60, deadline=None)
@given(speed=st.floats(-1.0, 6.0), into_plant=st.booleans())
def test_edge_progress_comes_to_rest_at_its_plant_and_keeps_its_speed_at_the_other_end(speed, into_plant):
    phase = np.linspace(0.0, 1.0, 2001)
    progress = edge_progress(phase, speed, into_plant)
    assert progress[0] == pytest.approx(0.0, abs=1e-12) and progress[-1] == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.diff(progress) >= -1e-12)  # never goes back
    slope = np.gradient(progress, phase)
    plant, loose = (-1, 0) if into_plant else (0, -1)
    assert slope[plant] == pytest.approx(0.0, abs=1e-5)
    assert slope[loose] == pytest.approx(np.clip(speed, 0.0, 2.5), abs=5e-3)
    curvature = np.gradient(slope, phase)
    assert abs(curvature[plant]) < 0.05 and abs(curvature[loose]) < 0.05  # no acceleration at either end
    if speed <= 0:
        assert np.allclose(progress, minimum_jerk(phase), atol=1e-12)


def _edge_swing(frames: int = 14, length: float = 0.9, speed_at_start: float = 3.0):
    """A foot moving from frame 0 along the floor into its first plant at frame `frames - 4`, as a network
    moves it: fast at the start, still fast (it stops in one frame) when it lands."""
    plant = frames - 4
    t = np.linspace(0.0, 1.0, plant + 1)
    x = np.concatenate([length * (0.6 * t + 0.4 * t**2), np.full(3, length)])
    toe = np.stack([x + 0.15, np.full(frames, 0.01), np.zeros(frames)], axis=1)
    ankle = toe + [-0.15, 0.08, 0.0]
    planted = np.zeros(frames, bool)
    planted[plant:] = True
    return ankle, toe, planted, plant


@pytest.mark.parametrize("keyed_start", [False, True])
def test_a_foot_before_its_first_plant_comes_to_rest_there_keeping_its_speed_at_the_clip_start(keyed_start):
    ankle, toe, planted, plant = _edge_swing()
    free = np.ones(len(toe), bool)
    free[0] = not keyed_start  # a full-body keyframe at frame 0 holds that frame, not the swing
    new_ankle, new_toe = swing_targets(ankle, toe, planted, free, FPS, 0.0)
    assert np.array_equal(new_toe[0], toe[0]) and np.array_equal(new_toe[planted], toe[planted])
    assert _polyline_distance(new_toe * [1, 0, 1], toe * [1, 0, 1]).max() < 1e-9  # its own path
    own = np.diff(toe[:, 0]) * FPS
    new = np.diff(new_toe[:, 0]) * FPS
    assert own[plant - 1] > 2.0 and new[plant - 1] < 0.2 * new.max()  # it lands at rest, not at 2+ m/s
    assert new[0] == pytest.approx(own[0], rel=0.1)  # and leaves frame 0 about as it did
    assert np.all(new >= -1e-12)
    # The same swing reversed: leaving the clip's last plant.
    back_ankle, back_toe = swing_targets(ankle[::-1], toe[::-1], planted[::-1], free[::-1], FPS, 0.0)
    assert np.allclose(back_toe[::-1], new_toe) and np.allclose(back_ankle[::-1], new_ankle)


def test_a_long_step_never_lifts_the_ankle_into_the_hip():
    # A 2.8 m running stride under a hip only 0.7 m up: the lift a real stride of that length has (about
    # 0.35 m) would take the ankle within 0.3 m of the hip; the ceiling keeps the knee's fold a runner's.
    ankle, toe, planted = dragging_foot(frames=24, plant=6, length=2.8, seed=1)
    hip = np.full(len(toe), 0.7)
    ceiling = fold_ceiling(hip, 0.8)
    free = np.ones(len(toe), bool)
    new_ankle, new_toe = swing_targets(ankle, toe, planted, free, FPS, 0.0, ceiling)
    assert (
        new_ankle[:, 1].max()
        <= ceiling.max() + 1e-9
        < swing_targets(ankle, toe, planted, free, FPS, 0.0)[0][:, 1].max()
    )
    assert new_toe[:, 1].max() > 0.2  # still a running stride's lift


def test_swings_that_are_not_steps_keep_their_own_motion():
    ankle, toe, planted = dragging_foot()
    free = np.ones(len(ankle), bool)
    kick = toe.copy()
    kick[12:18, 1] = STEP_HEIGHT + 0.1  # a kick: the toe goes high
    assert np.array_equal(swing_targets(ankle, kick, planted, free, FPS, 0.0)[1], kick)
    pinned = free.copy()
    pinned[15] = False  # a keyframe of the leg inside the swing
    assert np.array_equal(swing_targets(ankle, toe, planted, pinned, FPS, 0.0)[1], toe)
    long_planted = np.zeros(80, bool)
    long_planted[:3] = long_planted[-3:] = True  # 3.7 s on one leg
    long = np.repeat(toe[:1], 80, axis=0) + np.linspace(0, 1, 80)[:, None] * [1, 0, 0]
    assert np.array_equal(swing_targets(long, long, long_planted, np.ones(80, bool), FPS, 0.0)[1], long)


def test_minimum_jerk_starts_and_ends_at_rest():
    phase = np.linspace(0, 1, 101)
    progress = minimum_jerk(phase)
    assert progress[0] == 0 and progress[-1] == 1 and np.all(np.diff(progress) >= 0)
    assert np.gradient(progress, phase)[[0, -1]] == __import__("pytest").approx([0, 0], abs=1e-3)


def test_a_foot_that_stops_near_the_floor_is_planted_whatever_the_contact_channel_says():
    # A running foot: it lands 4 cm above the floor at 0.15 m/s for three frames, fast before and after;
    # the model's channel says no contact anywhere.
    frames = 30
    x = np.concatenate([np.linspace(-1.0, -0.05, 12), [-0.0075, 0.0, 0.0075], np.linspace(0.05, 1.0, 15)])
    joints = np.zeros((frames, NUM_JOINTS, 3))
    joints[:, 10, 0] = x  # left toe
    joints[:, 10, 1] = np.where(np.abs(x) < 0.01, 0.04, 0.2)
    joints[:, 7, 0], joints[:, 7, 1] = x - 0.15, joints[:, 10, 1] + 0.08  # left ankle
    joints[:, [8, 11], 1] = 0.5  # the right foot in the air
    contacts = detect_contacts(joints, FPS, Skeleton.default(), np.zeros((frames, 4)), SolveConfig().stage("plant"))
    assert contacts[12:15, 0].all() and contacts[12:15, 1].all()  # ankle and toe, as one foot
    assert not contacts[:11, :2].any() and not contacts[16:, :2].any() and not contacts[:, 2:].any()


@pytest.mark.parametrize(("body_speed", "planted"), [(4.0, True), (1.4, False)])
def test_a_foot_landing_under_a_fast_body_is_planted_at_its_slowest_even_above_contact_speed(body_speed, planted):
    # A network's running foot lands 2 cm above the floor slowing to 1.8 m/s (above contact_speed, 1.5
    # m/s) and speeds up again; the channels say no contact. Under a pelvis at 4 m/s that is a landing;
    # under a walking pelvis (1.4 m/s) a foot that fast is swinging through.
    frames = 30
    step_speed = np.concatenate([np.full(11, 6.0), [3.0, 1.8, 1.8, 3.0], np.full(14, 6.0)])  # frame t -> t+1
    x = np.concatenate([[0.0], np.cumsum(step_speed / FPS)])
    joints = np.zeros((frames, NUM_JOINTS, 3))
    joints[:, 0, 0], joints[:, 0, 1] = body_speed * np.arange(frames) / FPS, 0.9
    joints[:, 10, 0] = x  # left toe
    joints[:, 10, 1] = np.where(np.abs(np.arange(frames) - 13) <= 1, 0.02, 0.2)
    joints[:, 7, 0], joints[:, 7, 1] = x - 0.15, joints[:, 10, 1] + 0.08  # left ankle
    joints[:, [8, 11], 1] = 0.5  # the right foot in the air
    config = SolveConfig(contact_speed=1.5)
    contacts = detect_contacts(joints, FPS, Skeleton.default(), np.zeros((frames, 4)), config.stage("plant"))
    assert contacts[12:15, :2].all() == planted and contacts[12:15, :2].any() == planted
    assert not contacts[:11, :2].any() and not contacts[16:, :2].any()


def test_close_keys_fade_out_over_the_radius_on_their_far_sides():
    keyed = torch.zeros(40, dtype=torch.bool)
    keyed[[20, 22]] = True
    weights = falloff_weights(keyed, radius=8.0)
    assert weights[21, 20] == weights[21, 22] == 0.5  # between them: half each
    assert weights[16, 20] == 0.5 and weights[26, 22] == 0.5  # outside: half at half the radius
    assert weights[12, 20] == 0 and weights[13, 20] > 0


def test_a_hand_key_far_from_the_body_is_reached_by_moving_there_not_by_a_lunge():
    # A standing clip, the pelvis keyed where it stands at frame 0, and one right-wrist key 1.2 m to the
    # side at frame 40: the pelvis goes there over the 2 s between the keys instead of within the
    # half-second falloff.
    from keytween.motion import Keyframes

    skeleton = Skeleton.default()
    frames = 80
    rotations = torch.eye(3, dtype=torch.float64).expand(frames, NUM_JOINTS, 3, 3).clone()
    root = torch.tensor([0.0, 0.9, 0.0], dtype=torch.float64).expand(frames, 3).clone()
    joints = forward_kinematics(rotations, root, skeleton.tensor()).numpy()
    target = joints[[0, 40]].copy()
    target[1, 21] += [1.2, 0.0, 0.0]
    mask = np.zeros((2, NUM_JOINTS), bool)
    mask[0, 0] = mask[1, 21] = True
    keys = Keyframes(np.array([0, 40]), target, mask)
    result = solve(joints, FPS, skeleton, keys, None, SolveConfig())
    assert result.misses == [[]] and np.linalg.norm(result.joints[40, 21] - target[1, 21]) < 1e-4
    pelvis = result.joints[:, 0]
    assert np.linalg.norm(pelvis[0] - joints[0, 0]) < 1e-4
    assert pelvis[40, 0] > 0.4  # the body went towards the hand ...
    assert np.all(np.diff(pelvis[:41, 0]) > -1e-9)  # ... steadily
    horizontal = np.diff(pelvis[:, [0, 2]], n=2, axis=0)
    assert np.linalg.norm(horizontal, axis=-1).max() * FPS**2 < 2.0  # m/s^2; a 0.5 s lunge of this size: ~10


def test_a_single_hand_key_moves_the_whole_motion_rather_than_lunging():
    # With nothing else keyed, the least change that meets a far hand key is the whole clip moved over.
    from keytween.motion import Keyframes

    skeleton = Skeleton.default()
    rotations = torch.eye(3, dtype=torch.float64).expand(60, NUM_JOINTS, 3, 3).clone()
    root = torch.tensor([0.0, 0.9, 0.0], dtype=torch.float64).expand(60, 3).clone()
    joints = forward_kinematics(rotations, root, skeleton.tensor()).numpy()
    target = joints[30].copy()
    target[21] += [1.2, 0.0, 0.0]
    mask = np.zeros((1, NUM_JOINTS), bool)
    mask[0, 21] = True
    result = solve(joints, FPS, skeleton, Keyframes(np.array([30]), target[None], mask), None, SolveConfig())
    assert result.misses == [[]]
    pelvis = result.joints[:, 0, [0, 2]]
    assert np.ptp(pelvis, axis=0).max() < 1e-9 and pelvis[0, 0] > 0.3


def test_swings_are_re_timed_in_generation_only():
    # A walking clip whose feet move between plants: the generation settings re-time those swings, the
    # settings of edits and cleanup keep the motion's own steps.
    from conftest import walking_clip

    clip = walking_clip(frames=60, seed=3)
    own = solve(clip, FPS, None, None, None, SolveConfig())
    generated = solve(clip, FPS, None, None, None, SolveConfig.for_generation(route_gap=0.0))
    assert not SolveConfig().swing and SolveConfig.for_generation().swing
    # the way the body goes is the same (its height may differ: the pelvis drops to reach a plant) ...
    assert np.abs(own.joints[:, 0, [0, 2]] - generated.joints[:, 0, [0, 2]]).max() < 1e-9
    assert np.abs(own.joints[:, [7, 8, 10, 11]] - generated.joints[:, [7, 8, 10, 11]]).max() > 0.01  # ... the feet not


def _shuffling_run(frames: int = 30, body_speed: float = 3.0, foot_speed: float = 3.0):
    """Joints (frames, 22, 3) of a network's shuffling run: the pelvis moves at body_speed (m/s), the left
    toe lies on the floor for frames 10-19 moving at foot_speed, and is 20 cm up elsewhere; the right foot
    is in the air."""
    t = np.arange(frames) / FPS
    joints = np.zeros((frames, NUM_JOINTS, 3))
    joints[:, :, 1] = 0.9
    joints[:, :, 0] = body_speed * t[:, None]
    low = (np.arange(frames) >= 10) & (np.arange(frames) < 20)
    x = body_speed * t[10] + foot_speed * (t - t[10])
    joints[:, 10, 0] = np.where(low, x, joints[:, 10, 0])
    joints[:, 10, 1] = np.where(low, 0.005, 0.2)
    joints[:, 7, 0], joints[:, 7, 1] = joints[:, 10, 0] - 0.15, joints[:, 10, 1] + 0.08
    joints[:, [8, 11], 1] = 0.5
    return joints


def test_a_foot_skating_along_the_floor_with_the_body_is_planted_while_the_body_passes_over_it():
    from keytween.solve.contacts import ContactConfig

    SLIDE_REACH = ContactConfig.slide_reach

    joints = _shuffling_run()
    channels = np.zeros((len(joints), 4))  # the model's contact channels say: no contact
    generated = detect_contacts(joints, FPS, Skeleton.default(), channels, SolveConfig.for_generation().stage("plant"))
    held = np.flatnonzero(generated[:, 1])
    assert len(held) >= 3 and held.min() >= 10 and held.max() < 20  # a stance inside the stretch ...
    pelvis = joints[held, 0, 0]
    assert np.ptp(pelvis) <= 2 * SLIDE_REACH + 1e-9  # ... as long as the body passes over the foot
    assert np.array_equal(generated[:, 0], generated[:, 1])  # the ankle is low too: the whole foot
    # Edits and cleanup keep the motion's own contacts: the skating foot is too fast for them.
    assert not detect_contacts(joints, FPS, Skeleton.default(), channels, SolveConfig().stage("plant"))[:, :2].any()


@pytest.mark.parametrize(
    ("body_speed", "foot_speed", "why"),
    [(1.4, 4.0, "a swinging toe that dips through the floor overtakes the body"), (3.0, 1.0, "slow: not skating")],
)
def test_a_low_toe_that_is_not_skating_with_the_body_is_left_to_the_other_rules(body_speed, foot_speed, why):
    joints = _shuffling_run(body_speed=body_speed, foot_speed=foot_speed)
    channels = np.zeros((len(joints), 4))
    with_slides = detect_contacts(
        joints, FPS, Skeleton.default(), channels, SolveConfig.for_generation().stage("plant")
    )
    without = detect_contacts(
        joints, FPS, Skeleton.default(), channels, SolveConfig.for_generation(slides=False).stage("plant")
    )
    assert np.array_equal(with_slides, without), why


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    height=st.floats(-0.02, 0.05),
    speed=st.floats(1.6, 6.0),
    key=st.integers(12, 18) | st.none(),
)
def test_a_toe_skimming_the_floor_is_lifted_clear_except_at_plants_and_keys(seed, height, speed, key):
    from keytween.solve.swing import SwingConfig, clear_floor

    CLEARANCE = SwingConfig.clearance

    rng = np.random.default_rng(seed)
    frames = 30
    planted = np.zeros(frames, bool)
    planted[:6] = planted[24:] = True
    free = np.ones(frames, bool)
    if key is not None:
        free[key] = False
    x = np.concatenate([np.zeros(6), np.cumsum(np.full(18, speed / FPS)), np.full(6, 18 * speed / FPS)])
    toe = np.stack([x + 0.15, np.where(planted, 0.0, height + rng.uniform(0, 0.005, frames)), np.zeros(frames)], 1)
    ankle = toe + [-0.15, 0.08, 0.0]
    new_ankle, new_toe = clear_floor(ankle, toe, planted, free, FPS, 0.0)
    fixed = planted | ~free
    assert np.array_equal(new_toe[fixed], toe[fixed]) and np.array_equal(new_ankle[fixed], ankle[fixed])
    assert np.array_equal(new_toe[:, [0, 2]], toe[:, [0, 2]])  # only raised
    lift = new_toe[:, 1] - toe[:, 1]
    assert np.allclose(new_ankle[:, 1] - ankle[:, 1], lift) and lift.min() >= 0  # the foot keeps its shape
    # Away from the plants and the key, the toe is clear of the floor ...
    away = np.ones(frames, bool)
    for t in np.flatnonzero(fixed):
        away[max(0, t - 3) : t + 4] = False
    assert np.all(new_toe[away, 1] >= 0.8 * CLEARANCE)
    # ... and it gets there smoothly (m/s^2; a one-frame lift of 6 cm: 24).
    assert np.abs(np.diff(lift, 2)).max() * FPS**2 < 12.0
    # A foot already clear, or slower than a skimming foot, is left as it is.
    high = toe.copy()
    high[~planted, 1] = CLEARANCE + 0.001
    assert np.array_equal(clear_floor(high + [-0.15, 0.08, 0.0], high, planted, free, FPS, 0.0)[1], high)
    slow = toe.copy()
    slow[:, 0] = 0.15 + np.cumsum(np.where(planted, 0.0, 1.0 / FPS))  # 1 m/s
    assert np.array_equal(clear_floor(slow + [-0.15, 0.08, 0.0], slow, planted, free, FPS, 0.0)[1], slow)


@pytest.mark.parametrize("stage", ["swing_targets", "clear_floor"])
def test_the_generation_solve_poses_the_legs_to_the_swing_stages_targets(monkeypatch, stage):
    # The plumbing of each swing stage (its own rules are tested above): in the generation settings, the
    # stage's targets for the swinging frames are the ones the legs are posed to. A stand-in stage that
    # raises them by 5 cm raises the solved toes by 3 to 10 cm somewhere and lowers none by over 3 cm.
    import keytween.solve.plant as plant
    from conftest import walking_clip

    clip = walking_clip(frames=60, seed=3)
    swinging = {}

    def raised_by(lift: float):
        def stage_stand_in(ankle, toe, planted, free, *args):
            moving = free & ~planted
            swinging[lift] = moving
            ankle, toe = ankle.copy(), toe.copy()
            ankle[moving, 1] += lift
            toe[moving, 1] += lift
            return ankle, toe

        return stage_stand_in

    # Without support (tests/test_support.py), which would lower a body the raised targets leave with both
    # feet up: this clip's limbs swing with both feet off the floor at most frames.
    from dataclasses import replace

    plan = tuple(
        replace(step, config=replace(step.config, stepping=replace(step.config.stepping, support=False)))
        if step.name == "plant"
        else step
        for step in SolveConfig.for_generation(route_gap=0.0).plan()
    )
    toes = {}
    for lift in (0.0, 0.05):
        monkeypatch.setattr(plant, stage, raised_by(lift))
        toes[lift] = solve(clip, FPS, None, None, None, plan).joints[:, [10, 11], 1]
    rise = toes[0.05] - toes[0.0]
    assert 0.03 < rise.max() < 0.1, rise.max()  # the legs reach up to the raised targets (IK, soft near full reach)
    assert rise.min() > -0.03, rise.min()
    assert swinging[0.0].any() and np.array_equal(swinging[0.0], swinging[0.05])
