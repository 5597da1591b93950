"""The guarantee: world keyframes are met to < 1e-4 m for every seed and every kind of joint subset."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import walking_clip
from keytween.errors import InputError
from keytween.metrics import keyframe_error, max_facing_error, max_keyframe_error
from keytween.motion import Keyframes, Motion
from keytween.pipeline import MotionGenerator, merge_keyframes
from keytween.refinement import Constraints, Placement, refine_trajectory
from keytween.sampling import PRESETS, SamplingConfig
from keytween.skeleton import JOINT_NAMES, NUM_JOINTS

LENGTH = 48


@pytest.fixture(scope="module")
def generator(tiny_model):
    return MotionGenerator(tiny_model)


@pytest.fixture(scope="module")
def source():
    return walking_clip(frames=LENGTH, seed=11, turn=2.5)


def world_keyframes(draw_frames, draw_joints, joints, facing):
    positions = np.asarray(joints, np.float64)[draw_frames] + 0.0
    mask = np.zeros((len(draw_frames), NUM_JOINTS), bool)
    for row, subset in enumerate(draw_joints):
        mask[row, subset] = True
    facing_values = np.array([f if f is not None else 0.0 for f in facing])
    facing_mask = np.array([f is not None for f in facing])
    return Keyframes(draw_frames, positions, mask, facing_values, facing_mask)


subsets = st.one_of(
    st.just(list(range(NUM_JOINTS))),  # full pose
    st.just([0]),  # root only
    st.just([0, 15, 20, 21, 10, 11]),  # root + end effectors
    st.lists(st.sampled_from([15, 20, 21, 10, 11]), min_size=1, max_size=5, unique=True),  # end effectors alone
    st.lists(st.integers(0, NUM_JOINTS - 1), min_size=1, max_size=NUM_JOINTS, unique=True),  # anything
)


@pytest.mark.slow
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    data=st.data(), seed=st.integers(0, 2**31 - 1), mode=st.sampled_from(["velocity-ratio", "uniform", "imputation"])
)
def test_keyframes_are_met_exactly(generator, source, data, seed, mode):
    kind = data.draw(st.sampled_from(["random", "ends", "adjacent", "single"]))
    if kind == "ends":
        frames = [0, LENGTH - 1]
    elif kind == "adjacent":
        start = data.draw(st.integers(0, LENGTH - 2))
        frames = [start, start + 1]
    elif kind == "single":
        frames = [data.draw(st.integers(0, LENGTH - 1))]
    else:
        frames = sorted(data.draw(st.sets(st.integers(0, LENGTH - 1), min_size=1, max_size=8)))
    joints = [data.draw(subsets) for _ in frames]
    facing = [data.draw(st.one_of(st.none(), st.floats(-720, 720))) for _ in frames]
    # Move the targets off the source so the model cannot meet them by luck.
    offset = np.array(data.draw(st.tuples(*[st.floats(-3, 3)] * 3)))
    keyframes = world_keyframes(
        np.array(frames),
        joints,
        source + offset * np.array([1, 0.1, 1]),
        [None if f is None else np.radians(f) for f in facing],
    )
    result = generator.generate(
        "a person walks",
        keyframes,
        length=LENGTH,
        num_samples=2,
        seed=seed,
        sampling=SamplingConfig(steps=4, refinement=mode),
    )
    # Every key is met exactly, but for a key generation's policy for implausible keys moves
    # (SolveConfig.plausible_keys, keytween.solve.plausible: missed with its reason, the same in every sample).
    missed = [{(miss.frame, miss.joint) for miss in misses} for misses in result.info.misses]
    assert all(miss.reason for misses in result.info.misses for miss in misses if miss.joint != "facing")
    assert all(found == missed[0] for found in missed)
    names = {name: j for j, name in enumerate(JOINT_NAMES)}
    met = keyframes.joint_mask.copy()
    for frame, joint in missed[0]:
        if joint != "facing":
            met[list(keyframes.frames).index(frame), names[joint]] = False
    for motion in result.motions:
        assert motion.joints.shape == (LENGTH, NUM_JOINTS, 3)
        error = np.linalg.norm(motion.joints[keyframes.frames] - keyframes.positions, axis=-1)
        assert error[met].max(initial=0.0) < 1e-4


@pytest.mark.slow
def test_the_fast_preset_meets_keyframes_exactly(generator, source):
    assert PRESETS["fast"].steps <= 10
    rows = [list(range(NUM_JOINTS)), [0, 20, 21], [0], [15, 10]]  # full pose, root + hands, root, head + foot
    # The FK walk's toes dip 1.3 cm under the floor at frame 0: lifted onto it, every key is plausible.
    lift = -min(0.0, float(source[[0, 15, 30, 47]][:, [10, 11], 1].min()))
    keyframes = Keyframes(
        np.array([0, 15, 30, 47]),
        source[[0, 15, 30, 47]] + np.array([0.4, lift, -0.3]),
        np.array([[j in row for j in range(NUM_JOINTS)] for row in rows]),
        np.array([0.0, 0.0, 2.0, 0.0]),
        np.array([False, False, True, False]),
    )
    for mode in ("velocity-ratio", "imputation"):
        result = generator.generate(
            "a person walks",
            keyframes,
            length=LENGTH,
            num_samples=2,
            seed=3,
            sampling=SamplingConfig.preset("fast", refinement=mode),
        )
        assert all(max_keyframe_error(m.joints, keyframes) < 1e-4 for m in result.motions)
        assert result.info.sampling == SamplingConfig(
            steps=10, guidance_scale=2.5, refinement=mode, timestep_spacing="trailing"
        )


def test_imputation_meets_the_keyframes_in_the_networks_own_joints(generator, source):
    # Without the skeleton solve (skeleton_solve=None: the decoded features as they are), the modes that
    # impute meet every pinned joint to float precision and each facing to the body's own heading rule
    # within a degree; the model alone ("none") misses them by metres and degrees.
    rows = [list(range(NUM_JOINTS)), [0, 20, 21], [0], [15, 10]]
    keyframes = Keyframes(
        np.array([0, 15, 30, 47]),
        source[[0, 15, 30, 47]] + np.array([0.4, 0.0, -0.3]),
        np.array([[j in row for j in range(NUM_JOINTS)] for row in rows]),
        np.array([0.0, 0.0, 2.0, 0.0]),
        np.array([False, False, True, False]),
    )
    for mode in ("imputation", "velocity-ratio", "uniform", "none"):
        sampling = SamplingConfig(steps=4, refinement=mode)
        motions = generator.generate(
            "a person walks", keyframes, length=LENGTH, num_samples=2, seed=3, sampling=sampling, skeleton_solve=None
        ).motions
        for motion in motions:
            error, facing = max_keyframe_error(motion.joints, keyframes), max_facing_error(motion.joints, keyframes)
            if mode == "none":
                assert error > 0.1 and math.degrees(facing) > 10, (error, facing)
            else:
                assert error < 1e-6 and math.degrees(facing) < 1.0, (mode, error, math.degrees(facing))


def test_imputation_runs_at_every_step_and_once_more_at_the_end(generator, source, monkeypatch):
    # x̄0 = m ⊙ K + (1 − m) ⊙ x̃0 at each of the steps (the network sees its estimate meet the keys), then
    # once on the final sample (float rounding of the normalization); every time the pinned entries are
    # their targets.
    import torch

    calls = []
    impute = Constraints.impute

    def recorded(self, estimate):
        imputed = impute(self, estimate)
        mask = self.mask(estimate.shape[0], estimate.shape[1], estimate.dtype) > 0
        calls.append(torch.equal(imputed[mask], self.targets(estimate)[mask]))
        return imputed

    monkeypatch.setattr(Constraints, "impute", recorded)
    keyframes = Keyframes.from_joints(source, [0, 20, 47], [0, 20])
    sampling = SamplingConfig(steps=5, refinement="imputation")
    # The floor's second pass (a keyed wrist) would sample again: one sampling loop is counted here.
    generator.generate("walk", keyframes, length=LENGTH, seed=1, sampling=sampling, interpolation_floor=False)
    assert calls == [True] * 6


def test_guidance_scale_one_needs_only_the_conditional_branch(generator):
    one = generator.generate(
        "a person walks", length=LENGTH, seed=2, sampling=SamplingConfig(steps=3, guidance_scale=1.0)
    ).motion
    near = generator.generate(
        "a person walks", length=LENGTH, seed=2, sampling=SamplingConfig(steps=3, guidance_scale=1.0 + 1e-9)
    ).motion
    assert np.abs(one.joints - near.joints).max() < 1e-4


def test_no_keyframes_and_determinism(generator):
    three = SamplingConfig(steps=3)
    a, b, c = (
        generator.generate("a person walks", length=LENGTH, num_samples=2, seed=seed, sampling=three).motions
        for seed in (5, 5, 6)
    )
    assert np.array_equal(a[0].joints, b[0].joints) and not np.array_equal(a[0].joints, c[0].joints)
    assert not np.array_equal(a[0].joints, a[1].joints)
    assert all(m.fps == 20.0 and m.text == "a person walks" for m in a)


@pytest.mark.slow
def test_gradient_guidance_pulls_towards_the_keyframes_without_meeting_them(generator, source):
    # The soft modes promise no exactness: with the same seed, "none" leaves the untrained model's error
    # (about 0.9 m) and gradient guidance takes a third of it off (to about 0.6 m), solved or not.
    keyframes = Keyframes.from_joints(source, [0, 20, 47], [0, 20])
    for solve in ({"skeleton_solve": None}, {}):
        errors = {}
        for mode in ("none", "gradient"):
            motion = generator.generate(
                "walk", keyframes, length=LENGTH, seed=1, sampling=SamplingConfig(steps=3, refinement=mode), **solve
            ).motion
            assert np.isfinite(motion.joints).all()
            errors[mode] = keyframe_error(motion.joints, keyframes)
        assert errors["gradient"] < 0.8 * errors["none"], (solve, errors)
        assert errors["gradient"] > 1e-2, (solve, errors)  # soft: not met


def test_gradient_guidance_lowers_the_world_error_step_by_step(source):
    import torch

    from keytween.features import features_to_joints, joints_to_features
    from keytween.refinement import gradient_guidance

    keyframes = Keyframes.from_joints(source + np.array([0.2, 0.0, -0.15]), [0, 20, 47], [0, 20])
    constraints = Constraints(keyframes, LENGTH, Placement())
    extended = np.concatenate([source, 2 * source[-1:] - source[-2:-1]]).astype(np.float64)
    features = torch.from_numpy(joints_to_features(extended, "absolute"))[None]
    errors = []
    for iterations in (0, 3, 10):
        with torch.enable_grad():
            guided = gradient_guidance(features.clone(), constraints, iterations=iterations)
        errors.append(keyframe_error(features_to_joints(guided[:, :LENGTH], "absolute")[0].numpy(), keyframes))
    assert errors[0] == pytest.approx(0.25, abs=1e-6)  # the 25 cm offset, untouched with no iterations
    assert errors[0] > errors[1] > errors[2] and errors[2] < 0.7 * errors[0], errors
    # Nothing pinned: the features come back as they are.
    unpinned = Constraints(Keyframes.empty(), LENGTH, Placement())
    assert torch.equal(gradient_guidance(features, unpinned), features)


def test_trajectory_only_modes_meet_the_root_but_do_not_impute_poses(generator, source):
    from keytween.metrics import kre

    keyframes = Keyframes.from_joints(source, [0, 20, 47], [0, 20, 21])  # root + hand
    for mode in ("trajectory-uniform", "trajectory-velocity-ratio"):
        sampling = SamplingConfig(steps=3, refinement=mode)
        motion = generator.generate(
            "walk", keyframes, length=LENGTH, seed=1, sampling=sampling, skeleton_solve=None
        ).motion
        assert kre(motion.joints, keyframes) < 1e-4  # the root path is refined onto every root keyframe
        assert keyframe_error(motion.joints, keyframes) > 1e-3  # the untrained model's hands are not imputed


def test_velocity_ratio_leaves_still_frames_still():
    # A root that stands still for 10 frames, then walks: the correction goes to the walking frames.
    frames = 30
    features = np.zeros((1, frames, 263), np.float32)
    features[0, 10:, 2] = np.linspace(0, 2.0, 20)  # z walks from frame 10
    features[0, :, 3] = 0.9
    target = np.zeros((1, NUM_JOINTS, 3))
    target[0, 0] = [0.5, 0.9, 2.5]
    keyframes = Keyframes(
        np.array([0, 29]),
        np.concatenate([np.zeros((1, NUM_JOINTS, 3)) + [0, 0.9, 0], target]),
        np.array([[True] + [False] * 21] * 2),
    )
    constraints = Constraints(keyframes, frames, Placement())
    import torch

    refined, weights = refine_trajectory(torch.from_numpy(features), constraints, "velocity-ratio")
    root = refined[0, :, [1, 3, 2]].numpy()
    assert np.allclose(root[29], [0.5, 0.9, 2.5], atol=1e-6)
    assert np.allclose(root[:11, 2], 0.0, atol=1e-6)  # still frames barely move (here: not at all in z)
    uniform, _ = refine_trajectory(torch.from_numpy(features), constraints, "uniform")
    assert np.abs(uniform[0, 1:11, 2].numpy()).max() > 0.01  # uniform weights drag the still frames along
    assert np.allclose(weights[0, 11:, 2].sum().item(), 1.0, atol=1e-6)


def test_bad_requests(generator, source):
    keyframes = Keyframes.from_joints(source, [0, 40])
    with pytest.raises(InputError, match="maximum"):
        generator.generate("walk", length=10_000)
    with pytest.raises(InputError, match="outside"):
        generator.generate("walk", keyframes, length=30)
    with pytest.raises(InputError, match="samples"):
        generator.generate("walk", length=20, num_samples=0)
    with pytest.raises(InputError, match="refinement"):
        generator.generate("walk", length=20, sampling=SamplingConfig(refinement="magic"))
    with pytest.raises(InputError, match="steps"):
        generator.generate("walk", length=20, sampling=SamplingConfig(steps=1001))
    with pytest.raises(InputError, match="length"):
        generator.generate("walk")


def test_editing_keeps_locked_ranges_and_meets_new_keyframes(generator, source):
    motion = Motion(source, 20.0, "a person walks")
    moved = Keyframes.from_joints(source + np.array([0.3, 0.0, 0.2]), [40], [0])
    result = generator.edit(motion, moved, locked=[(0, 20)], sampling=SamplingConfig(steps=4), fixed_point_iters=2)
    edited = result.motion
    assert result.info.sampling.guidance_scale == 1.0 and result.info.sampling.steps == 4  # an edit's default
    assert edited.num_frames == LENGTH
    assert np.abs(edited.joints[:20] - source[:20]).max() < 1e-4
    assert max_keyframe_error(edited.joints, moved) < 1e-4
    with pytest.raises(InputError, match="falloff"):
        generator.edit(motion, moved, sampling=SamplingConfig(falloff=-1.0))
    with pytest.raises(InputError, match="both locked"):
        merge_keyframes(motion, Keyframes.from_joints(source, [5]), [(0, 10)])
    with pytest.raises(InputError, match="outside"):
        merge_keyframes(motion, None, [(40, 60)])


def test_editing_without_new_keyframes_gives_the_source_back(generator, source):
    # The paper's whole-clip editing (mode inversion): the corrections make sampling retrace the inversion,
    # whatever the model (this one is barely trained); plain DDIM inversion (correction=False) gives the
    # model's own reconstruction instead. (The default local edit gives the source itself back.)
    motion = Motion(source, 20.0, "a person walks")
    six = SamplingConfig(steps=6)
    edited = generator.edit(motion, sampling=six, fixed_point_iters=2, skeleton_solve=None, mode="inversion").motion
    assert np.linalg.norm(edited.joints - source, axis=-1).max() < 1e-3
    plain = generator.edit(
        motion, sampling=six, fixed_point_iters=2, correction=False, skeleton_solve=None, mode="inversion"
    ).motion
    assert (
        np.linalg.norm(plain.joints - source, axis=-1).mean()
        > 10 * np.linalg.norm(edited.joints - source, axis=-1).mean()
    )


def moved_wrist(source, frame=24, wrist=21, offset=(0.0, 0.1, 0.23)):
    """Keyframes that move one wrist by `offset` at `frame`, with the pelvis pinned where it is."""
    positions = source[[frame]].copy()
    positions[0, wrist] += np.asarray(offset)
    mask = np.zeros((1, NUM_JOINTS), bool)
    mask[0, [0, wrist]] = True
    return Keyframes(np.array([frame]), positions, mask, np.zeros(1), np.zeros(1, bool))


def test_spread_corrections_bend_the_frames_around_a_moved_keyframe(source):
    # On the source's own features: the moved wrist's correction reaches the frames within the radius
    # with a raised-cosine falloff (wrist displacement 0.5 (1 + cos(pi d / 10)) of the offset at d frames:
    # the ric entries are in the root's facing frame, so the world displacement keeps its length), and
    # nothing beyond it; the keyframe's own frame gets the whole correction.
    import torch

    from keytween.features import features_to_joints, joints_to_features
    from keytween.refinement import spread_corrections

    keys = moved_wrist(source)
    placement = Placement.for_keyframes(Keyframes.from_joints(source, [0], with_facing=True))
    constraints = Constraints(keys, LENGTH, placement)
    canonical = placement.to_canonical(source.astype(np.float64))
    extended = np.concatenate([canonical, 2 * canonical[-1:] - canonical[-2:-1]])
    features = torch.from_numpy(joints_to_features(extended, "absolute"))[None]
    spread = spread_corrections(features, constraints, radius=10.0)
    moved = np.linalg.norm(
        features_to_joints(spread, "absolute")[0, :, 21].numpy()
        - features_to_joints(features, "absolute")[0, :, 21].numpy(),
        axis=-1,
    )
    full = np.linalg.norm([0.0, 0.1, 0.23])
    for distance in (0, 2, 5, 9):
        expected = 0.5 * (1 + np.cos(np.pi * distance / 10)) * full
        assert moved[24 - distance] == pytest.approx(expected, abs=1e-6)
        assert moved[24 + distance] == pytest.approx(expected, abs=1e-6)
    assert np.abs(moved[np.r_[:15, 34:LENGTH]]).max() < 1e-9
    assert torch.equal(spread_corrections(features, constraints, radius=0.0), features)


@pytest.mark.slow
def test_a_moved_keyframe_is_met_and_the_frames_around_it_follow(generator, source):
    # Through MotionGenerator.edit's inversion (a barely trained model, so only what the sampling falloff
    # guarantees is checked): the keyframe is met exactly either way, and with a falloff the frames next
    # to it move further.
    motion = Motion(source, 20.0, "a person walks")
    keys = moved_wrist(source)
    moves = {}
    for falloff in (0.5, 0.0):
        edited = generator.edit(
            motion, keys, sampling=SamplingConfig(steps=6, falloff=falloff), fixed_point_iters=2, mode="inversion"
        ).motion
        assert max_keyframe_error(edited.joints, keys) < 1e-4
        moves[falloff] = np.linalg.norm(edited.joints[:, 21] - source[:, 21], axis=-1)
    assert moves[0.5][[23, 25]].mean() > moves[0.0][[23, 25]].mean()
    # Modes that do not impute are left without it: with "none" the falloff changes nothing.
    plain = [
        generator.edit(
            motion,
            keys,
            sampling=SamplingConfig(steps=6, falloff=f, refinement="none"),
            fixed_point_iters=2,
            mode="inversion",
        ).motion
        for f in (0.5, 0.0)
    ]
    assert np.array_equal(plain[0].joints, plain[1].joints)


def test_falloff_weights_keep_each_keyframe_its_own_correction():
    import torch

    from keytween.corrections import falloff_weights

    keyed = torch.zeros(30, dtype=torch.bool)
    keyed[[3, 10, 11, 25]] = True
    weights = falloff_weights(keyed, radius=6.0)
    assert torch.equal(weights[keyed][:, keyed], torch.eye(4, dtype=weights.dtype))  # 1 at itself, 0 at the others
    assert torch.all(weights[:, ~keyed] == 0)  # only keyed frames contribute
    # frame 3: half width min(6, 7 to frame 10) = 6, so 3 frames away the weight is 0.5 (1 + cos(pi / 2))
    assert weights[0, 3] == pytest.approx(0.5) and weights[6, 3] == pytest.approx(0.5)
    # frames 10 and 11: half width 1 towards each other, 6 on their other sides (a key next to another
    # still fades out over the radius away from it)
    assert weights[11, 10] == 0 and weights[10, 11] == 0
    assert weights[9, 10] == pytest.approx(0.5 * (1 + math.cos(math.pi / 6)))
    assert weights[12, 11] == pytest.approx(0.5 * (1 + math.cos(math.pi / 6))) and weights[17, 11] == 0
    assert weights[19, 25] == 0 and weights[20, 25] > 0  # frame 25: half width 6


def test_the_network_samples_masked_frames_after_the_motion(generator):
    """Every motion ends before masked padding, as clips end in training batches (a motion ending at the
    tensor's edge turned its last frames by up to 45 degrees), within the model's maximum."""
    multiple = generator.loaded.model_config.length_multiple
    for length in (2, 59, 60, 120, 196, generator.max_frames - 3, generator.max_frames):
        frames = generator.network_frames(length)
        assert frames % multiple == 0 and length <= frames <= generator.max_frames
        if length + 8 <= generator.max_frames:
            assert frames >= length + 8


@pytest.mark.slow
def test_a_turning_motion_does_not_snap_its_heading_at_the_end():
    """The shipped model turning left, 120 frames (a multiple of the U-Net's length step): the body's
    heading changes by less than 20 degrees over the last five frames of every sample (45 before the
    masked tail), in the raw network output too."""
    shipped = MotionGenerator()
    for solve in (None, "default"):
        kwargs = {"skeleton_solve": None} if solve is None else {}
        result = shipped.generate("a person turns left", None, length=120, num_samples=3, seed=0, **kwargs)
        for motion in result.motions:
            hips = np.asarray(motion.joints)[:, 2] - np.asarray(motion.joints)[:, 1]
            heading = np.degrees(np.unwrap(np.arctan2(hips[:, 0], hips[:, 2])))
            assert abs(heading[-1] - heading[-6]) < 20
