"""The skeleton solve's stages, one contract each (what the stage guarantees), the presets' one stage list, and
the presets' outputs on fixed inputs against the outputs recorded before the solve became stages."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import walking_clip
from keytween.motion import Keyframes
from keytween.skeleton import NUM_JOINTS, PARENTS, Skeleton, forward_kinematics
from keytween.solve import PRESETS, SolveConfig, Stage, solve
from keytween.solve.plausible import KeyPlan
from keytween.solve.stages import ORDER, SolveState, dense_targets, run_plan, stage_entry
from solve_cases import RECORDED, cases, noisy_walk

FPS = 20.0


def start_state(joints: np.ndarray, keyframes: Keyframes | None = None, skeleton: Skeleton | None = None) -> SolveState:
    """The state solve() hands its first stage, for joints (batch, frames, 22, 3)."""
    skeleton = skeleton or Skeleton.default()
    keyframes = keyframes if keyframes is not None else Keyframes.empty()
    data = torch.as_tensor(joints, dtype=torch.float64)
    targets, pinned, facing, facing_keyed = dense_targets(keyframes, data.shape[1])
    return SolveState(
        data, FPS, skeleton, skeleton.tensor(), keyframes, KeyPlan(keyframes), targets, pinned, facing, facing_keyed
    )


def run(state: SolveState, *stages: Stage) -> SolveState:
    return run_plan(state, tuple(stages))


def fitted(state: SolveState, config: SolveConfig) -> SolveState:
    """The state after the smooth stage of config's plan."""
    return run(state, Stage("smooth", config.stage("smooth")))


def keys_of(clip: np.ndarray, rows: dict[int, list[int]]) -> Keyframes:
    frames = np.array(sorted(rows))
    mask = np.zeros((len(frames), NUM_JOINTS), bool)
    for i, frame in enumerate(frames):
        mask[i, rows[frame]] = True
    return Keyframes(frames, clip[frames], mask)


PRESET_CONFIGS = [SolveConfig.preset(name) for name in PRESETS]


# ---- the stage list


def test_generation_and_cleanup_are_two_presets_of_one_stage_list():
    generation, cleanup = SolveConfig.preset("generation"), SolveConfig.preset("cleanup")
    assert generation == SolveConfig.for_generation() and cleanup == SolveConfig()
    names = [[stage.name for stage in config.plan()] for config in (generation, cleanup)]
    # One list: generation runs the keys stage (the policy for implausible keys) before the same stages.
    assert names[0] == ["keys", *names[1]] and names[1] == ["smooth", "route", "reach", "plant", "check"]
    assert [stage.name for stage in SolveConfig(plausible_keys=True).plan()][0] == "keys"
    # What else differs is settings: the route and the plant stage's switches for a network's output.
    assert generation.stage("route").route_gap > 0 == cleanup.stage("route").route_gap
    assert generation.stage("plant").swing and not cleanup.stage("plant").swing
    for config in (generation, cleanup):
        for stage in config.plan():
            assert isinstance(stage.config, stage_entry(stage.name)[1])


def test_a_stage_list_runs_in_order_with_each_stage_its_own_config():
    state = start_state(walking_clip(frames=20)[None])
    config = SolveConfig()
    with pytest.raises(ValueError, match="order"):
        run(state, Stage("route", config.stage("route")), Stage("smooth", config.stage("smooth")))
    with pytest.raises(ValueError, match="takes a SmoothConfig"):
        run(state, Stage("smooth", config.stage("route")))
    with pytest.raises(ValueError, match="no solve stage"):
        stage_entry("polish")
    with pytest.raises(ValueError, match="no solve preset|no solve preset"):
        SolveConfig.preset("studio")
    assert ORDER[0] == "keys" and ORDER[-1] == "check"


def test_a_custom_stage_list_is_solved_as_given():
    """solve() takes a stage list of its own: without the plant stage the legs stay as the fit left them."""
    clip = noisy_walk()
    plan = SolveConfig().plan()
    without_plant = tuple(stage for stage in plan if stage.name != "plant")
    full, partial = solve(clip, FPS, config=plan), solve(clip, FPS, config=without_plant)
    assert np.array_equal(full.joints, solve(clip, FPS).joints)
    assert not partial.contacts.any() and not np.allclose(full.joints, partial.joints)


def test_the_presets_give_the_outputs_recorded_before_the_solve_became_stages():
    recorded = np.load(RECORDED)
    for name, (args, kwargs) in cases().items():
        result = solve(*args, **kwargs)
        np.testing.assert_allclose(result.joints, recorded[f"{name}/joints"], rtol=0, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(result.root, recorded[f"{name}/root"], rtol=0, atol=1e-9, err_msg=name)
        assert np.array_equal(result.contacts, recorded[f"{name}/contacts"]), name
        assert repr(result.misses) == str(recorded[f"{name}/misses"]), name


# ---- smooth


def test_smooth_fits_a_clip_of_the_skeletons_own_bones_back_exactly():
    clip = walking_clip(frames=40)
    state = fitted(start_state(clip[None]), SolveConfig(smoothing=0.0))
    np.testing.assert_allclose(state.smoothed.numpy()[0], clip, atol=1e-12)
    rebuilt = forward_kinematics(state.rotations, state.root, state.offsets).numpy()[0]
    np.testing.assert_allclose(rebuilt, clip, atol=1e-9)


def test_smooth_leaves_out_the_one_frame_jump_of_an_isolated_key():
    clip = walking_clip(frames=40)
    jumped = clip.copy()
    jumped[20, 21] += [0.0, 0.3, 0.0]
    smoothed = [
        fitted(start_state(joints[None], keys_of(jumped, {20: [21]})), SolveConfig()).smoothed.numpy()[0]
        for joints in (clip, jumped)
    ]
    # The key's own entry weighs nothing: the jump it leaves in the joints changes nothing the fit sees.
    np.testing.assert_allclose(smoothed[1], smoothed[0], atol=1e-9)


# ---- route


@pytest.mark.parametrize("config", PRESET_CONFIGS, ids=list(PRESETS))
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(frames=st.sets(st.integers(0, 59), min_size=1, max_size=6), shift=st.tuples(*[st.floats(-2, 2)] * 3))
def test_route_meets_the_root_keys_exactly(config, frames, shift):
    clip = noisy_walk()
    keys = keys_of(clip + np.asarray(shift), {f: [0] for f in frames})
    state = run(
        start_state(clip[None], keys), Stage("smooth", config.stage("smooth")), Stage("route", config.stage("route"))
    )
    root_keys = sorted(frames)
    assert np.abs(state.root.numpy()[0, root_keys] - keys.positions[:, 0]).max() < 1e-9


@pytest.mark.parametrize("config", PRESET_CONFIGS, ids=list(PRESETS))
def test_route_leaves_a_root_already_on_its_route_as_it_is(config):
    frames = 60
    clip = walking_clip(frames=frames, turn=0.0)  # a straight walk at a steady speed
    clip = clip - clip[:, :1] + clip[:1, :1]
    line = clip[0, 0] + np.arange(frames)[:, None] * np.array([0.02, 0.0, 0.05])
    clip = clip + line[:, None] - clip[0, 0]
    state = fitted(start_state(clip[None], keys_of(clip, {5: [0], 30: [0], 50: [0]})), config)
    after = run(state, Stage("route", config.stage("route")))
    np.testing.assert_allclose(after.root.numpy(), state.root.numpy(), atol=1e-9)


# ---- reach


@settings(max_examples=10, deadline=None)
@given(
    rows=st.dictionaries(
        st.integers(0, 39),
        st.lists(st.sampled_from([0, 10, 11, 15, 20, 21, 7, 8]), min_size=1, max_size=4, unique=True),
        min_size=1,
        max_size=4,
    ),
    seed=st.integers(0, 3),
)
def test_reach_meets_every_reachable_key_at_its_frame(rows, seed):
    """Keys taken from another motion of the same bones (so a body meets them) are met to the stage's
    tolerance, whatever subset of joints they pin."""
    config = SolveConfig()
    clip = walking_clip(frames=40, seed=seed)
    other = walking_clip(frames=40, seed=seed + 10, turn=-1.0)
    keys = keys_of(other, rows)
    state = run(
        start_state(clip[None], keys), Stage("smooth", config.stage("smooth")), Stage("route", config.stage("route"))
    )
    after = run(state, Stage("reach", config.stage("reach")))
    joints = forward_kinematics(after.rotations, after.root, after.offsets).numpy()[0]
    error = np.linalg.norm(joints[keys.frames] - keys.positions, axis=-1)[keys.joint_mask]
    assert error.max() < config.stage("reach").tolerance * 2


def test_reach_leaves_a_motion_that_meets_its_keys_as_it_is():
    config = SolveConfig()
    clip = walking_clip(frames=40)
    keys = keys_of(clip, {0: [0], 10: [20, 10], 25: [21, 15], 39: [11]})
    # The unsmoothed fit of the skeleton's own clip meets the keys already (they are its joints).
    state = fitted(start_state(clip[None], keys), SolveConfig(smoothing=0.0))
    after = run(state, Stage("reach", config.stage("reach")))
    np.testing.assert_allclose(after.root.numpy(), state.root.numpy(), atol=1e-9)
    np.testing.assert_allclose(after.rotations.numpy(), state.rotations.numpy(), atol=1e-9)


# ---- plant


@pytest.mark.parametrize("config", PRESET_CONFIGS, ids=list(PRESETS))
def test_plant_holds_planted_feet_within_a_centimetre_and_above_the_floor(config):
    for clip in (noisy_walk(), walking_clip(frames=60, seed=2, speed=0.6)):
        state = run(
            start_state(clip[None]),
            Stage("smooth", config.stage("smooth")),
            Stage("route", config.stage("route")),
            Stage("reach", config.stage("reach")),
            Stage("plant", config.stage("plant")),
        )
        joints = forward_kinematics(state.rotations, state.root, state.offsets).numpy()[0]
        contacts = state.contacts.numpy()[0]
        assert contacts.any()
        for k, joint in enumerate((7, 10, 8, 11)):
            flags = np.concatenate([[False], contacts[:, k], [False]])
            starts, ends = np.flatnonzero(~flags[:-1] & flags[1:]), np.flatnonzero(flags[:-1] & ~flags[1:])
            for start, end in zip(starts, ends, strict=True):
                held = joints[start:end, joint]
                assert np.linalg.norm(held - held.mean(axis=0), axis=-1).max() < 0.01, (joint, start, end)
        assert joints[:, [10, 11], 1].min() >= config.floor - 1e-6


def test_generations_plant_lifts_a_toe_skating_along_the_floor_off_its_plants():
    """The noisy walk's toe skates 16 cm along the floor between its plants unless the plant stage lifts it
    (PlantConfig.skim_*): lifted, no toe slides 10 cm on the floor (keytween.metrics.foot_slides), and the
    toes stay above it."""
    from keytween.metrics import foot_slides

    clip = noisy_walk()
    plan = SolveConfig.for_generation().plan()
    unlifted = tuple(replace(s, config=replace(s.config, skim_slide=np.inf)) if s.name == "plant" else s for s in plan)
    lifted, skating = (solve(clip, FPS, config=stages).joints for stages in (plan, unlifted))
    assert foot_slides(skating, FPS).longest > 0.12
    assert foot_slides(lifted, FPS).longest < 0.10
    assert lifted[:, [10, 11], 1].min() >= -1e-6


def test_plant_with_contacts_off_holds_no_foot():
    config = SolveConfig(contacts=False)
    state = run(fitted(start_state(noisy_walk()[None]), config), Stage("plant", config.stage("plant")))
    assert not state.contacts.any()


# ---- keys


def test_the_keys_stage_leaves_a_plausible_key_set_exactly_as_it_is_and_moves_the_same_keys_every_time():
    clip = walking_clip(frames=40)
    plausible = keys_of(clip, {0: [0], 20: [0, 20, 21], 39: [10, 11]})
    stage = Stage("keys", SolveConfig(plausible_keys=True).stage("keys"))
    state = run(start_state(clip[None], plausible), stage)
    assert not state.plan.moves and np.array_equal(state.targets, start_state(clip[None], plausible).targets)
    far = keys_of(clip, {10: [0], 11: [0]})
    far.positions[1, 0] += [3.0, 0.0, 0.0]
    plans = [run(start_state(clip[None], far), stage).plan for _ in range(2)]
    assert plans[0].moves and plans[0].moves == plans[1].moves
    assert {(move.frame, move.joint) for move in plans[0].moves} == {(11, 0)}


# ---- check (the whole solve's final guarantee)


@settings(max_examples=10, deadline=None)
@given(
    rows=st.dictionaries(
        st.integers(0, 59),
        st.lists(st.integers(0, NUM_JOINTS - 1), min_size=1, max_size=NUM_JOINTS, unique=True),
        min_size=1,
        max_size=5,
    ),
    shift=st.tuples(*[st.floats(-1, 1)] * 3),
    generation=st.booleans(),
)
def test_check_reports_every_key_missed_by_more_than_its_tolerance_and_bones_stay_rigid(rows, shift, generation):
    config = SolveConfig.for_generation() if generation else SolveConfig()
    clip = noisy_walk()
    keys = keys_of(walking_clip(frames=60, seed=9) + np.asarray(shift), rows)
    result = solve(clip, FPS, None, keys, None, config)
    tolerance = config.stage("check").key_tolerance
    error = np.linalg.norm(result.joints[keys.frames] - keys.positions, axis=-1)
    missed = {(miss.frame, miss.joint) for miss in result.misses[0]}
    from keytween.skeleton import JOINT_NAMES

    for row, joint in zip(*np.nonzero(keys.joint_mask), strict=True):
        is_missed = (int(keys.frames[row]), JOINT_NAMES[joint]) in missed
        assert is_missed == (error[row, joint] > tolerance)
    lengths = np.linalg.norm(result.joints[:, 1:] - result.joints[:, list(PARENTS[1:])], axis=-1)
    assert np.abs(lengths - Skeleton.default().bone_lengths()[1:]).max() < 1e-9


def test_check_reports_against_the_keys_as_given_where_the_policy_moved_them():
    clip = walking_clip(frames=40)
    far = keys_of(clip, {10: [0], 11: [0]})
    far.positions[1, 0] += [3.0, 0.0, 0.0]
    result = solve(clip, FPS, None, far, None, replace(SolveConfig(), plausible_keys=True))
    (miss,) = result.misses[0]
    assert (miss.frame, miss.joint) == (11, "pelvis") and miss.reason
    assert abs(miss.distance - np.linalg.norm(result.joints[11, 0] - far.positions[1, 0])) < 1e-12


def test_a_full_pose_with_a_toe_under_the_floor_misses_the_toe_alone():
    """The policy lifts the toe onto the floor about its keyed ankle: every other key of the pose is met."""
    clip = walking_clip(frames=48, seed=11, turn=2.5)  # frame 0's left toe lies 1.3 cm under the floor
    assert clip[0, 10, 1] < -0.01
    keys = Keyframes(np.array([0]), clip[[0]], np.ones((1, NUM_JOINTS), bool))
    result = solve(noisy_walk(48), FPS, None, keys, None, SolveConfig.for_generation(plausible_keys=True))
    assert [(miss.frame, miss.joint) for miss in result.misses[0]] == [(0, "left_foot")]
    assert result.joints[0, 10, 1] >= -1e-6
    lengths = np.linalg.norm(result.joints[:, 1:] - result.joints[:, list(PARENTS[1:])], axis=-1)
    assert np.abs(lengths - Skeleton.default().bone_lengths()[1:]).max() < 1e-9


TINY_RAW_JOINTS = np.load(RECORDED.parent / "solve_tiny_raw.npz")["joints"]  # (2, 48, 22, 3): a network's output


@settings(max_examples=12, deadline=None)
@given(
    rows=st.dictionaries(
        st.integers(0, 47),
        st.one_of(
            st.just(list(range(NUM_JOINTS))),
            st.lists(st.integers(0, NUM_JOINTS - 1), min_size=1, max_size=NUM_JOINTS, unique=True),
        ),
        min_size=1,
        max_size=6,
    ),
    offset=st.tuples(st.floats(-3, 3), st.floats(-0.4, 0.4), st.floats(-3, 3)),
    far=st.booleans(),
    facings=st.lists(st.one_of(st.none(), st.floats(-720, 720)), min_size=6, max_size=6),
)
def test_the_policy_misses_only_implausible_keys_and_the_same_in_every_sample(rows, offset, far, facings):
    """Key sets of a walk's poses moved off it (under the floor, above a standing reach), with facings that
    the keyed joints may contradict and, with far, the last keyed pose sent 4 m in a frame: every key the
    policy leaves as it is is met exactly, each key it misses (a facing too) says why, and both samples of
    a network's output miss the same keys."""
    source = walking_clip(frames=48, seed=11, turn=2.5)
    keys = keys_of(source + np.asarray(offset), rows)
    facing = np.array([np.radians(f) if f is not None else 0.0 for f in facings[: len(keys)]])
    faced = np.array([f is not None for f in facings[: len(keys)]])
    keys = Keyframes(keys.frames, keys.positions, keys.joint_mask, facing, faced)
    if far:
        keys.positions[-1, keys.joint_mask[-1]] += [4.0, 0.0, 0.0]
    result = solve(TINY_RAW_JOINTS, FPS, None, keys, None, SolveConfig.for_generation())
    missed = [{(miss.frame, miss.joint) for miss in misses} for misses in result.misses]
    assert missed[0] == missed[1]
    assert all(miss.reason for misses in result.misses for miss in misses)
    from keytween.skeleton import JOINT_NAMES

    for joints in result.joints:
        error = np.linalg.norm(joints[keys.frames] - keys.positions, axis=-1)
        for row, joint in zip(*np.nonzero(keys.joint_mask), strict=True):
            if (int(keys.frames[row]), JOINT_NAMES[joint]) not in missed[0]:
                assert error[row, joint] < 1e-4


def test_a_facing_the_keyed_joints_contradict_is_missed_in_every_sample_and_warned_about():
    """A full pose keyed with a facing half a turn from the way its hips and shoulders face: no pose meets
    both, so the policy keeps the joints and leaves the facing out, the same in both samples, with its
    reason in the misses and in check_keys' warnings; a facing the keyed joints leave free is met."""
    from keytween.geometry import body_headings
    from keytween.solve.plausible import check_keys

    source = walking_clip(frames=48, seed=11, turn=2.5)
    source = source - [0.0, min(0.0, float(source[:, :, 1].min())), 0.0]  # every toe on or over the floor
    heading = float(body_headings(source[20]))
    keys = Keyframes(
        np.array([20, 40]),
        source[[20, 40]],
        np.array([[True] * NUM_JOINTS, [j == 21 for j in range(NUM_JOINTS)]]),
        np.array([heading + np.pi, heading + np.pi / 2]),
        np.array([True, True]),
    )
    result = solve(TINY_RAW_JOINTS, FPS, None, keys, None, SolveConfig.for_generation())
    for misses in result.misses:
        assert [(miss.frame, miss.joint) for miss in misses] == [(20, "facing")]
        assert "kept over its facing" in misses[0].reason and abs(misses[0].distance - np.pi) < 1e-6
    for joints in result.joints:
        assert np.linalg.norm(joints[keys.frames] - keys.positions, axis=-1)[keys.joint_mask].max() < 1e-4
        assert abs(np.angle(np.exp(1j * (body_headings(joints[40]) - keys.facing[1])))) < 1e-4
    (warning,) = check_keys(keys, Skeleton.default(), FPS, 48)
    assert (warning.kind, warning.frame, warning.missed_joint) == ("facing", 20, "facing")
    assert "180.0 degrees" in warning.message and abs(warning.excess - 180.0) < 1e-3
