"""The skeleton solve: rigid bones, keyframes exact in the written BVH, planted feet, unreachable keys."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from keytween.bvh import bvh_world_positions, read_bvh, save_bvh
from keytween.metrics import bone_length_deviation, max_keyframe_error
from keytween.motion import Keyframes, Motion
from keytween.skeleton import NUM_JOINTS, PARENTS, Skeleton, forward_kinematics
from keytween.solve import FOOT_JOINTS, SolveConfig, choose_skeleton, solve

FPS = 20.0


def rigid_clip(
    skeleton: Skeleton, frames: int = 40, seed: int = 0, speed: float = 1.2, swing: float = 1.0
) -> np.ndarray:
    """A smooth FK-built clip (frames, 22, 3) on a skeleton: joints swing slowly, the root moves forward at the
    height of a standing pelvis."""
    rng = np.random.default_rng(seed)
    time = np.arange(frames)[:, None, None] / FPS
    amplitude = swing * rng.uniform(0.05, 0.4, (1, NUM_JOINTS, 3))
    phase = rng.uniform(0, 2 * np.pi, (1, NUM_JOINTS, 3))
    rotvec = amplitude * np.sin(2 * np.pi * 0.7 * time + phase)
    import roma

    rotations = roma.rotvec_to_rotmat(torch.from_numpy(rotvec))
    # The pelvis up to 3 cm over straight legs (0.95 m on keytween's body): a body keyed at its poses stands.
    height = skeleton.pelvis_height() + 0.03
    root = torch.from_numpy(np.stack([0.1 * np.sin(time[:, 0, 0]), np.full(frames, height), speed * time[:, 0, 0]], -1))
    return forward_kinematics(rotations, root, skeleton.tensor()).numpy()


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    return np.linalg.norm(joints[:, 1:] - joints[:, list(PARENTS[1:])], axis=-1)


subsets = st.one_of(
    st.just(list(range(NUM_JOINTS))),
    st.just([0]),
    st.just([0, 15, 20, 21, 10, 11]),
    st.lists(st.sampled_from([15, 20, 21, 10, 11]), min_size=1, max_size=5, unique=True),
    st.lists(st.integers(0, NUM_JOINTS - 1), min_size=1, max_size=NUM_JOINTS, unique=True),
)


@pytest.mark.slow
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data(), seed=st.integers(0, 2**16), scale=st.floats(0.8, 1.2), route=st.booleans())
def test_reachable_keyframes_are_exact_in_the_written_bvh_on_rigid_bones(tmp_path, data, seed, scale, route):
    skeleton = Skeleton(Skeleton.default().offsets * scale)
    clean = rigid_clip(skeleton, seed=seed)
    frames = sorted(data.draw(st.sets(st.integers(0, len(clean) - 1), min_size=1, max_size=6)))
    mask = np.zeros((len(frames), NUM_JOINTS), bool)
    for row in range(len(frames)):
        mask[row, data.draw(subsets)] = True
    keyframes = Keyframes(np.array(frames), clean[frames], mask)  # a body with these bones meets them all
    # What the network gives: the clip with noise, bones stretching by centimetres.
    noisy = clean + np.random.default_rng(seed).normal(0, 0.03, clean.shape)
    # Generation's settings (the route on) or a plain solve's.
    result = solve(noisy, FPS, skeleton, keyframes, config=SolveConfig.for_generation() if route else SolveConfig())
    assert result.misses == [[]]
    motion = Motion.from_pose(result.rotations, result.root, skeleton, FPS, keyframes=keyframes)
    path = save_bvh(motion, tmp_path / f"m{seed}.bvh")
    written = bvh_world_positions(read_bvh(path)).numpy()
    names = [j.name for j in read_bvh(path).joints]
    from keytween.skeleton import JOINT_NAMES

    joints = written[:, [names.index(name) for name in JOINT_NAMES]]
    assert max_keyframe_error(joints, keyframes) < 1e-4
    lengths = bone_lengths(joints)
    assert np.abs(lengths - skeleton.bone_lengths()[1:]).max() < 1e-5  # 6 decimals in the file
    assert np.abs(bone_lengths(motion.joints.astype(np.float64)) - skeleton.bone_lengths()[1:]).max() < 1e-5
    assert max_keyframe_error(motion.joints, keyframes) < 1e-4


@pytest.mark.slow
def test_a_keyframe_out_of_reach_is_reported_and_the_others_stay_exact():
    skeleton = Skeleton.default()
    clean = rigid_clip(skeleton)
    targets = clean[[10, 10]].copy()
    mask = np.zeros((1, NUM_JOINTS), bool)
    mask[0, [0, 21, 20]] = True
    positions = clean[[10]].copy()
    positions[0, 21] = positions[0, 0] + [-2.5, 0.0, 0.0]  # the right wrist 2.5 m from the pelvis
    keyframes = Keyframes(np.array([10]), positions, mask)
    result = solve(clean, FPS, skeleton, keyframes)
    (misses,) = result.misses
    assert [(m.frame, m.joint) for m in misses] == [(10, "right_wrist")]
    assert misses[0].distance > 1.0 and "right_wrist" in misses[0].describe()
    distance = np.linalg.norm(result.joints[10] - positions[0], axis=-1)
    assert distance[0] < 1e-4 and distance[20] < 1e-4  # the pelvis and the other wrist are met
    del targets


@pytest.mark.slow
def test_reach_pose_meets_reachable_joint_subsets_from_far_starts():
    """A pose whose pinned joints some pose of the skeleton meets is met exactly, whatever the start:
    600 targets (poses of rigid clips moved by up to 2 m) with random joint subsets (any joints, the
    pelvis with end effectors, the torso and legs, limbs), from poses turned at random by up to 3 rad a
    joint. With a whole-body turn and the inverse kinematics of the pinned joints as the only restarts
    (session 9), 2 of these 600 stayed off."""
    import roma

    from keytween.skeleton import inverse_kinematics
    from keytween.solve.reach import reach_pose

    rng = np.random.default_rng(7)
    skeleton = Skeleton.default()
    offsets = skeleton.tensor()
    clips = [torch.from_numpy(rigid_clip(skeleton, frames=30, seed=s, swing=2.0)) for s in range(4)]
    groups = (
        list(range(NUM_JOINTS)),
        [15, 20, 21, 10, 11],
        [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 15],
        [15, 20, 21, 10, 11, 18, 19, 7, 8],
    )
    count = 600
    targets, pinned, starts, roots = [], torch.zeros(count, NUM_JOINTS, dtype=torch.float64), [], []
    for i in range(count):
        clip = clips[rng.integers(len(clips))]
        frame, other = rng.integers(len(clip), size=2)
        group = groups[i % len(groups)]
        chosen = rng.choice(group, size=rng.integers(1, len(group) + 1), replace=False)
        pinned[i, chosen] = 1.0
        if i % len(groups) == 1:
            pinned[i, 0] = 1.0
        targets.append(clip[frame] + torch.from_numpy(rng.uniform(-2, 2, 3) * [1, 0.1, 1]))
        rotations, root = inverse_kinematics(clip[other][None], offsets)
        noise = roma.rotvec_to_rotmat(torch.from_numpy(rng.normal(0, rng.uniform(0.3, 3.0), (NUM_JOINTS, 3))))
        starts.append(rotations[0] @ noise)
        roots.append(root[0])
    targets = torch.stack(targets)
    rotations, root = reach_pose(torch.stack(starts), torch.stack(roots), offsets, targets, pinned)
    distance = (forward_kinematics(rotations, root, offsets) - targets).norm(dim=-1) * pinned
    assert distance.max() < 1e-4, f"{int((distance.amax(-1) > 1e-4).sum())} of {count} poses miss"


def test_reach_pose_leaves_a_near_solution_with_the_pelvis_the_wrong_way_round():
    """The pose CI found (session 10): pelvis, spine, both knees and the left foot pinned after a full-pose
    key; the first solve stops 4 mm off with the pelvis turned 132 degrees from the answer (the legs
    crossed under it). Turning the pelvis alone, its children kept, leaves that basin."""
    from pathlib import Path

    from keytween.solve.reach import reach_pose

    case = np.load(Path(__file__).parent / "data" / "reach-stuck-pose.npz")
    rotations, root, targets = (torch.from_numpy(case[k])[None] for k in ("rotations", "root", "targets"))
    offsets = torch.from_numpy(case["offsets"])
    pinned = torch.from_numpy(case["pinned"])[None].to(torch.float64)
    met_rotations, met_root = reach_pose(rotations, root, offsets, targets, pinned)
    distance = (forward_kinematics(met_rotations, met_root, offsets) - targets).norm(dim=-1) * pinned
    assert distance.max() < 1e-4


def test_bones_stay_rigid_and_feet_planted_on_a_gliding_motion():
    skeleton = Skeleton.default()
    clean = rigid_clip(skeleton, frames=60, speed=0.0, swing=0.3)
    # Stand the feet on the floor; in two contacts of 0.75 s they glide at 30 cm/s.
    clean[..., 1] -= clean[:, list(FOOT_JOINTS), 1].min()
    glide = clean.copy()
    contacts = np.zeros((60, 4))
    for start in (5, 30):
        contacts[start : start + 15] = 1
        glide[start : start + 15, list(FOOT_JOINTS), 2] += 0.3 * np.arange(15)[:, None] / FPS
    result = solve(glide, FPS, skeleton, None, contacts, SolveConfig())
    assert bone_length_deviation(result.joints) < 1e-6
    from keytween.solve.plant import _segments

    planted = result.contacts
    assert planted.sum() > 20
    for k, joint in enumerate(FOOT_JOINTS):
        for start, end in _segments(planted[:, k]):
            held = result.joints[start:end, joint]
            assert np.linalg.norm(held - held.mean(0), axis=-1).max() < 0.01  # within 1 cm while in contact
    assert result.joints[:, list(FOOT_JOINTS), 1].min() > -0.01  # no foot more than 1 cm below the floor


def test_skeleton_from_full_pose_keyframes():
    skeleton = Skeleton(Skeleton.default().offsets * 1.1)
    clean = rigid_clip(skeleton)
    keyframes = Keyframes.from_joints(clean, [0, 20])
    measured = choose_skeleton(keyframes)
    np.testing.assert_allclose(measured.bone_lengths(), skeleton.bone_lengths(), atol=1e-9)
    assert choose_skeleton(Keyframes.from_joints(clean, [0], [0])) == Skeleton.default()


def test_skeletal_motion_round_trips_through_npz_and_bvh(tmp_path):
    skeleton = Skeleton(Skeleton.default().offsets * 0.9)
    clean = rigid_clip(skeleton)
    result = solve(clean, FPS, skeleton)
    motion = Motion.from_pose(result.rotations, result.root, skeleton, FPS, "a test")
    back = Motion.load(motion.save(tmp_path / "m.npz"))
    assert back.is_skeletal and back.skeleton.offsets == pytest.approx(skeleton.offsets, abs=1e-6)
    np.testing.assert_allclose(back.joints, motion.joints, atol=1e-5)
    from keytween.bvh import load_bvh

    for units in ("m", "cm"):
        bvh = load_bvh(save_bvh(motion, tmp_path / f"m_{units}.bvh", units=units))
        assert bvh.is_skeletal
        np.testing.assert_allclose(bvh.joints, motion.joints, atol=1e-5)


def test_cleanup_leaves_a_motion_with_planted_feet_unchanged(tmp_path):
    from keytween.cli import main

    skeleton = Skeleton.default()
    # Standing still on both feet, swaying and waving: the feet never move and touch the floor.
    clean = rigid_clip(skeleton, frames=60, speed=0.0, swing=0.3)
    fitted = solve(clean, FPS, skeleton, None, None, SolveConfig(smoothing=0, contacts=False))
    rotations, root = torch.as_tensor(fitted.rotations), torch.as_tensor(fitted.root)
    legs = [0, 1, 2, 4, 5, 7, 8]
    rotations[:, legs] = rotations[:1, legs]  # the pelvis and legs hold one pose: the feet stay where they are
    root[:] = root[:1]
    joints = forward_kinematics(rotations, root, skeleton.tensor()).numpy()
    joints[..., 1] -= joints[:, list(FOOT_JOINTS), 1].min()
    source = Motion(joints, FPS, "stands and waves")
    source.save(tmp_path / "in.npz")
    assert main(["cleanup", str(tmp_path / "in.npz"), str(tmp_path / "out.npz")]) == 0
    cleaned = Motion.load(tmp_path / "out.npz")
    assert cleaned.is_skeletal and cleaned.contacts is not None and cleaned.contacts.any()
    assert np.linalg.norm(cleaned.joints - joints, axis=-1).max() < 1e-3


def _written_joints(motion: Motion, path) -> np.ndarray:
    """The joints (frames, 22, 3) of the BVH file written for a motion, in keytween's joint order."""
    from keytween.skeleton import JOINT_NAMES

    save_bvh(motion, path)
    parsed = read_bvh(path)
    names = [j.name for j in parsed.joints]
    return bvh_world_positions(parsed).numpy()[:, [names.index(name) for name in JOINT_NAMES]]


def _turn_error(joints: np.ndarray, headings: np.ndarray) -> np.ndarray:
    from keytween.geometry import facing_headings

    return np.abs((facing_headings(joints) - headings + np.pi) % (2 * np.pi) - np.pi)


@pytest.mark.slow
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data(), seed=st.integers(0, 2**16))
def test_facing_keyframes_are_met_in_the_written_bvh(tmp_path, data, seed):
    skeleton = Skeleton.default()
    clean = rigid_clip(skeleton, seed=seed)
    frames = sorted(data.draw(st.sets(st.integers(0, len(clean) - 1), min_size=1, max_size=4)))
    # Any heading with the pelvis (or nothing) pinned; with the pelvis and wrists, within 20 degrees of
    # the pose's own, which its arms can follow.
    pins = data.draw(st.sampled_from([[], [0], [0, 20, 21]]))
    from keytween.geometry import facing_headings

    if pins == [0, 20, 21]:
        turn = np.radians(data.draw(st.lists(st.floats(-20, 20), min_size=len(frames), max_size=len(frames))))
        headings = facing_headings(clean[frames]) + turn
    else:
        headings = np.array(data.draw(st.lists(st.floats(-np.pi, np.pi), min_size=len(frames), max_size=len(frames))))
    mask = np.zeros((len(frames), NUM_JOINTS), bool)
    mask[:, pins] = True
    keyframes = Keyframes(np.array(frames), clean[frames], mask, headings, np.ones(len(frames), bool))
    noisy = clean + np.random.default_rng(seed).normal(0, 0.03, clean.shape)
    result = solve(noisy, FPS, skeleton, keyframes, config=SolveConfig.for_generation())
    assert result.misses == [[]]
    motion = Motion.from_pose(result.rotations, result.root, skeleton, FPS, keyframes=keyframes)
    written = _written_joints(motion, tmp_path / f"f{seed}.bvh")
    assert _turn_error(written[frames], headings).max() < 1e-4  # radians, in the file
    assert max_keyframe_error(written, keyframes) < 1e-4
    # The body turns over the frames around a key, not in one: with keys 0.5 s apart or more (a turn
    # of up to 180 degrees over its 0.5 s window), no frame-to-frame turn above 45 degrees.
    if np.diff(frames).min(initial=len(clean)) >= 10:
        assert np.degrees(np.abs(np.diff(np.unwrap(facing_headings(written))))).max() < 45


def test_a_facing_that_contradicts_its_full_pose_is_reported_and_the_pose_is_kept():
    skeleton = Skeleton.default()
    clean = rigid_clip(skeleton)
    from keytween.geometry import facing_headings

    own = facing_headings(clean[[12]])
    keyframes = Keyframes(np.array([12]), clean[[12]], np.ones((1, NUM_JOINTS), bool), own + 1.0, np.ones(1, bool))
    result = solve(clean, FPS, skeleton, keyframes)
    (misses,) = result.misses
    assert [(m.frame, m.joint) for m in misses] == [(12, "facing")]
    assert "57.3 degrees" in misses[0].describe()
    assert np.linalg.norm(result.joints[12] - clean[12], axis=-1).max() < 1e-4  # every joint met


def test_a_bone_the_network_collapses_for_a_few_frames_does_not_pop_the_hand():
    # A smooth clip whose right forearm shrinks to a tenth of its length for a few frames while its
    # direction swings round and back (as the network's forearm does: 0.45 -> 0.07 -> 0.35 m in four
    # frames): the fixed-length forearm must not follow that swing.
    from keytween.solve.smoothing import steady_directions

    skeleton = Skeleton.default()
    clip = rigid_clip(skeleton, frames=40, seed=4)
    elbow, wrist = 19, 21
    broken = clip.copy()
    squeeze = [0.6, 0.35, 0.2, 0.12, 0.1, 0.12, 0.2, 0.35, 0.6]
    for k, t in enumerate(range(16, 25)):
        turn = np.pi * 0.9 * np.sin(np.pi * k / 8)
        c, s = np.cos(turn), np.sin(turn)
        swung = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ (clip[t, wrist] - clip[t, elbow])
        broken[t, wrist] = clip[t, elbow] + squeeze[k] * swung
    ours = solve(broken, FPS, skeleton, None, None, SolveConfig()).joints

    def peak_acceleration(joints):
        return np.linalg.norm(np.diff(joints[:, wrist], 2, axis=0), axis=-1).max() * FPS**2

    # m/s^2: the clip itself 13; following the collapsed bone's direction 78.
    assert peak_acceleration(ours) < 2 * peak_acceleration(clip), peak_acceleration(ours)
    # A clip whose bones are all near their length keeps its directions exactly.
    data = torch.from_numpy(clip[None])
    assert torch.equal(steady_directions(data, skeleton.tensor(), SolveConfig().stage("smooth")), data)


@settings(max_examples=60, deadline=None)
@given(frames=st.integers(1, 300), smoothing=st.floats(0.01, 1e6))
def test_the_smoothing_band_is_the_third_difference_gram_matrix(frames, smoothing):
    # Whittaker smoothing solves (W + smoothing D3^T D3) x = W y with the band summed row by row; it must
    # be the dense D3^T D3's band, entry for entry.
    from keytween.solve.smoothing import _third_difference_band

    d3 = np.diff(np.eye(frames), n=3, axis=0)
    gram = smoothing * d3.T @ d3
    band = _third_difference_band(frames, smoothing)
    for k in range(4):
        assert np.allclose(band[3 - k, k:], np.diagonal(gram, offset=k), rtol=1e-12, atol=0)
        assert not band[3 - k, :k].any()  # the unused corner of upper band storage


@settings(max_examples=40, deadline=None)
@given(frames=st.integers(4, 200), channels=st.integers(1, 4), seed=st.integers(0, 2**31))
def test_the_third_difference_without_a_matrix_is_the_dense_operator(frames, channels, seed):
    # limit_jerk applies D3 and D3^T as differences (a dense D3 is frames x frames: 80 GB at 100,000 frames);
    # they must be the dense operator's products.
    from keytween.solve.smoothing import third_difference, third_difference_transposed

    rng = np.random.default_rng(seed)
    d3 = np.diff(np.eye(frames), n=3, axis=0)
    values, rows = rng.normal(size=(frames, channels)), rng.normal(size=(frames - 3, channels))
    assert np.allclose(third_difference(values), d3 @ values, rtol=1e-12, atol=1e-12)
    assert np.allclose(third_difference_transposed(rows, frames), d3.T @ rows, rtol=1e-12, atol=1e-12)


def _limit_jerk_dense(values, weights, max_third, stiffness=100.0, iterations=50):
    """limit_jerk as it was written with the dense D3, the reference for the matrix-free one."""
    from scipy.linalg import cho_solve_banded, cholesky_banded

    from keytween.solve.smoothing import _by_weight_pattern, _third_difference_band

    frames = len(values)
    d3 = np.diff(np.eye(frames), n=3, axis=0)
    band = _third_difference_band(frames, stiffness)
    result = values.copy()
    for pattern, columns in _by_weight_pattern(weights):
        x = values[:, columns]
        if np.abs(d3 @ x).max() <= max_third:
            continue
        system = band.copy()
        system[-1] += pattern + 1e-12
        factor = cholesky_banded(system, check_finite=False)
        data = pattern[:, None] * x
        for _ in range(iterations):
            third = d3 @ x
            if np.abs(third).max() <= max_third * 1.01:
                break
            x = cho_solve_banded((factor, False), data + stiffness * (d3.T @ np.clip(third, -max_third, max_third)))
        result[:, columns] = x
    return result


@settings(max_examples=25, deadline=None)
@given(frames=st.integers(4, 150), seed=st.integers(0, 2**31), bound=st.floats(1e-4, 1e-1))
def test_limit_jerk_gives_the_dense_solves_result(frames, seed, bound):
    from keytween.solve.smoothing import limit_jerk

    rng = np.random.default_rng(seed)
    values = np.cumsum(rng.normal(scale=0.05, size=(frames, 6)), axis=0)
    weights = np.where(rng.random((frames, 6)) < 0.2, 0.0, 1.0)
    weights[:, :3] = 1.0
    expected = _limit_jerk_dense(values, weights, bound)
    assert np.allclose(limit_jerk(values, weights, bound), expected, rtol=1e-9, atol=1e-9)


@pytest.mark.slow  # 100,000 frames: about 3 s
def test_limit_jerk_of_100k_frames_asks_for_memory_linear_in_frames():
    # The documented 100,000-frame limit: the dense D3 alone would be 80 GB; the matrix-free solve's peak
    # (tracemalloc counts what numpy allocates) must be a small multiple of the input's size.
    import tracemalloc

    from keytween.solve.smoothing import limit_jerk

    frames = 100_000
    rng = np.random.default_rng(0)
    values = np.cumsum(rng.normal(scale=0.01, size=(frames, 3)), axis=0)
    tracemalloc.start()
    limit_jerk(values, np.ones_like(values), 1e-4, iterations=3)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 200 * frames * values.shape[1] * 8  # a few hundred copies of the input at most, not frames^2


def test_cleanup_keeps_the_pelvis_height_where_a_plant_is_out_of_reach(tmp_path):
    # A body standing on straight legs rises 4 cm onto its toes and back (the legs' pose fixed, so the
    # feet rise too, slowly, staying "in contact"): holding a foot at its median place puts it beyond the
    # straight leg's reach. Generation lowers the pelvis to reach it; cleanup keeps the captured body's
    # height and lets the plant go.
    from keytween.cli import main

    skeleton = Skeleton.default()
    frames = 60
    rotations = torch.eye(3, dtype=torch.float64).expand(frames, NUM_JOINTS, 3, 3).clone()
    root = torch.zeros(frames, 3, dtype=torch.float64)
    root[:, 1] = 0.04 * torch.sin(torch.linspace(0, torch.pi, frames)) ** 2
    joints = forward_kinematics(rotations, root, skeleton.tensor()).numpy()
    joints[..., 1] -= joints[:, list(FOOT_JOINTS), 1].min()
    lowered = solve(joints, FPS, skeleton, None, None, SolveConfig(smoothing=0))
    kept = solve(joints, FPS, skeleton, None, None, SolveConfig(smoothing=0, pelvis_drop=False))
    assert (joints[:, 0, 1] - lowered.joints[:, 0, 1]).max() > 0.005  # the drop this test is about
    assert np.abs(kept.joints[:, 0] - joints[:, 0]).max() < 1e-6
    Motion(joints, FPS, "rises onto the toes").save(tmp_path / "in.npz")
    assert main(["cleanup", str(tmp_path / "in.npz"), str(tmp_path / "out.npz")]) == 0
    cleaned = Motion.load(tmp_path / "out.npz")
    assert np.abs(cleaned.joints[:, 0] - joints[:, 0]).max() < 1e-3
    assert cleaned.joints[:, list(FOOT_JOINTS), 1].min() > -1e-6  # no foot below the floor


@pytest.mark.parametrize(
    ("speed", "behind", "lowered"), [(1.3, 0.40, False), (1.3, 0.10, True), (3.0, 0.40, True), (0.0, 0.10, True)]
)
def test_a_walking_body_is_not_lowered_for_a_heel_far_behind_it(speed, behind, lowered):
    # Two hips 0.85 m up move forward at `speed`; each leg's ankle is held `behind` metres behind its hip,
    # on the floor, out of the straight leg's reach. At a walk a planted ankle that far behind the hip is a
    # heel that should rise, so the body keeps its height; a foot under the body, or a running body, is
    # reached by lowering the pelvis.
    from keytween.solve.plant import _pelvis_drop

    skeleton = Skeleton.default()
    lengths = skeleton.bone_lengths()
    frames = 40
    joints = np.zeros((frames, NUM_JOINTS, 3))
    joints[:, :, 2] = speed * np.arange(frames)[:, None] / FPS
    joints[:, [0, 1, 2], 1] = 0.85
    targets = []
    for hip in (1, 2):
        target = joints[:, hip].copy()
        target[:, 1] = 0.03
        target[:, 2] -= behind
        targets.append(target)
    drop = _pelvis_drop(joints, targets, lengths, np.zeros(frames, dtype=bool), FPS)
    middle = drop[10:30]
    if lowered:
        assert middle.min() > 0.01
    else:
        assert not drop.any()


@pytest.mark.parametrize(
    ("hover", "ground", "on_floor"), [(0.03, True, True), (0.005, True, False), (0.03, False, False)]
)
def test_a_standing_body_whose_planted_feet_hover_is_stood_on_the_floor(hover, ground, on_floor):
    # A body standing still on bent knees (feet level) with both feet `hover` metres above the floor: in
    # generation (ground) planted feet stand on the floor, so a foot 3 cm up is lowered onto it (the legs
    # bend a little more); one a few millimetres up, as captured feet often are, is left where it is, as
    # is any in edits and cleanup (a capture's floor may lie off y = 0).
    import roma

    skeleton = Skeleton.default()
    frames = 40
    rotations = torch.eye(3, dtype=torch.float64).expand(frames, NUM_JOINTS, 3, 3).clone()
    for joint, angle in ((1, -0.35), (2, -0.35), (4, 0.7), (5, 0.7), (7, -0.35), (8, -0.35)):
        rotations[:, joint] = roma.rotvec_to_rotmat(torch.tensor([angle, 0.0, 0.0], dtype=torch.float64))
    root = torch.zeros(frames, 3, dtype=torch.float64)
    joints = forward_kinematics(rotations, root, skeleton.tensor()).numpy()
    joints[..., 1] += hover - joints[:, list(FOOT_JOINTS), 1].min()
    result = solve(joints, FPS, skeleton, None, None, SolveConfig(smoothing=0, ground=ground))
    lowest = result.joints[:, list(FOOT_JOINTS), 1].min(axis=1)
    assert result.contacts.all(axis=1)[5:-5].all()  # both feet held throughout
    if on_floor:
        assert np.abs(lowest).max() < 1e-3
        assert np.abs(result.joints[:, 0] - joints[:, 0]).max() < 1e-6  # the legs bend; the body stays
    else:
        assert np.abs(result.joints - joints).max() < 1e-3


def test_feet_on_the_floor_stay_there_when_the_input_legs_are_longer_than_the_skeletons():
    # A network's bones stretch: here a body stands on bent knees with both feet flat on the floor, its
    # thighs and shins 4 cm longer each than the skeleton's. Fitted to the skeleton at the same pelvis, its
    # feet would hang 6-8 cm in the air; the contacts are found from the input's own foot heights, so in
    # generation the legs straighten and the feet stand on the floor.
    import roma

    skeleton = Skeleton.default()
    long_legs = np.array(skeleton.offsets)
    for joint in (4, 5, 7, 8):
        long_legs[joint] *= 1 + 0.04 / np.linalg.norm(long_legs[joint])
    frames = 40
    rotations = torch.eye(3, dtype=torch.float64).expand(frames, NUM_JOINTS, 3, 3).clone()
    for joint, angle in ((1, -0.35), (2, -0.35), (4, 0.7), (5, 0.7), (7, -0.35), (8, -0.35)):
        rotations[:, joint] = roma.rotvec_to_rotmat(torch.tensor([angle, 0.0, 0.0], dtype=torch.float64))
    joints = forward_kinematics(rotations, torch.zeros(frames, 3, dtype=torch.float64), torch.from_numpy(long_legs))
    joints = joints.numpy()
    joints[..., 1] -= joints[:, list(FOOT_JOINTS), 1].min()
    fitted = solve(joints, FPS, skeleton, None, None, SolveConfig(smoothing=0, contacts=False)).joints
    assert fitted[:, list(FOOT_JOINTS), 1].min() > 0.05  # the skeleton's shorter legs alone leave the feet up
    result = solve(joints, FPS, skeleton, None, None, SolveConfig.for_generation(smoothing=0))
    assert result.contacts.all(axis=1)[5:-5].all()
    assert np.abs(result.joints[:, list(FOOT_JOINTS), 1].min(axis=1)).max() < 1e-3
    assert bone_length_deviation(result.joints) < 1e-6


def test_a_wrist_keyed_overhead_is_reached_with_the_arm_not_by_lifting_the_body():
    from keytween.solve import reach_pose

    skeleton = Skeleton.default()
    offsets = skeleton.tensor()
    rotations = torch.eye(3, dtype=torch.float64).expand(1, NUM_JOINTS, 3, 3).clone()
    root = torch.tensor([[0.0, 0.9, 0.0]], dtype=torch.float64)
    rest = forward_kinematics(rotations, root, offsets)
    targets = rest.clone()
    targets[0, 21] = rest[0, 17] + torch.tensor([-0.15, 0.45, 0.1], dtype=torch.float64)  # above the shoulder
    importance = torch.zeros(1, NUM_JOINTS, dtype=torch.float64)
    importance[0, 21] = 1.0
    met_rotations, met_root = reach_pose(rotations, root, offsets, targets, importance)
    reached = forward_kinematics(met_rotations, met_root, offsets)
    assert (reached[0, 21] - targets[0, 21]).norm() < 1e-4
    # The arm and the back rise, the body barely: 1.7 cm here (9 cm when rising cost what moving across does).
    assert abs(float(met_root[0, 1] - root[0, 1])) < 0.03


def test_a_pelvis_keyed_above_straight_legs_is_warned_about_and_stands_the_feet_off_the_floor():
    # keytween's skeleton stands on straight legs, feet flat, with its pelvis 0.92 m up; a pelvis keyed
    # higher (and no leg joint keyed with it) is warned about, and in the solved motion both heels are off
    # the floor there: the warning says what the file will do. A key at a standing height, or one that
    # keys a foot too, is not warned about.
    from keytween.plausibility import check_keyframes
    from keytween.solve.contacts import ankle_over_toe

    def high_pelvis_keys(keys, skeleton):
        warnings = check_keyframes(keys, skeleton, FPS)
        return [w.describe() for w in warnings if w.kind == "height" and w.joint == "pelvis"]

    skeleton = Skeleton.default()
    standing = skeleton.pelvis_height()
    assert abs(standing - 0.92) < 0.01
    positions = np.zeros((3, NUM_JOINTS, 3))
    positions[:, 0, 1] = [standing - 0.03, standing + 0.03, 1.0]
    positions[2, 10] = [0.1, 0.0, 0.1]
    mask = np.zeros((3, NUM_JOINTS), bool)
    mask[:, 0] = True
    mask[2, 10] = True
    keyframes = Keyframes([0, 20, 30], positions, mask)
    lines = high_pelvis_keys(keyframes, skeleton)
    assert len(lines) == 1 and lines[0].startswith("keyframe at frame 20:") and "tiptoe or in the air" in lines[0]
    clip = np.repeat(skeleton.rest_pose()[None], 40, axis=0)
    clip[..., 1] += standing - 0.03
    two = Keyframes([0, 20], positions[:2], mask[:2])
    result = solve(clip, FPS, skeleton, two, None, SolveConfig.for_generation(plausible_keys=True))
    assert (result.joints[20, [7, 8], 1] > ankle_over_toe(skeleton) + 0.005).all()  # both heels up
    assert abs(result.joints[20, 0, 1] - (standing + 0.03)) < 1e-4
    assert high_pelvis_keys(None, skeleton) == [] and high_pelvis_keys(two, Skeleton.from_joints(clip * 1.1)) == []


@pytest.mark.parametrize("frame", [0, 40])
def test_a_foot_keyed_on_the_floor_is_reached_without_a_pop(walk, frame):
    # The left toe keyed 10 cm ahead of where the walk puts it, on the floor, at the first and a middle
    # frame: the key is met exactly and the heel stands with it, so at its key the toe lies within 5 cm
    # of the mid-point of its neighbours (at the first frame, of the line through the next two), where a
    # toe held at the key with its heel planted apart from it jumped.
    clip = walk.copy()
    clip[..., 1] -= clip[:, [10, 11], 1].min()
    skeleton = Skeleton.from_joints(clip)
    toe = clip[frame, 10] + [0.0, 0.0, 0.10]
    toe[1] = 0.0
    positions = np.zeros((1, NUM_JOINTS, 3))
    positions[0, 10] = toe
    mask = np.zeros((1, NUM_JOINTS), bool)
    mask[0, 10] = True
    result = solve(
        clip, FPS, skeleton, Keyframes([frame], positions, mask), None, SolveConfig.for_generation(plausible_keys=True)
    )
    path = result.joints[:, 10]
    assert np.linalg.norm(path[frame] - toe) < 1e-4
    near = {0: (0, 1, 2), len(path) - 1: (-1, -2, -3)}.get(frame, (frame - 1, frame, frame + 1))
    second = path[near[0]] - 2 * path[near[1]] + path[near[2]]
    assert np.linalg.norm(second) / 2 <= 0.05


# One implausible key added to reachable ones: (kind, joint, the frame before it also keyed for speed).
IMPLAUSIBLE = {
    "reach": "right_wrist",  # keyed 40 cm beyond the arm's reach from the pelvis keyed at its frame
    "speed": "pelvis",  # keyed 3 m from its key of the frame before
    "height": "left_wrist",  # keyed 2.6 m up, no leg keyed there
    "floor": "right_foot",  # keyed 10 cm under the floor
}


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data(), seed=st.integers(0, 2**16), kind=st.sampled_from(sorted(IMPLAUSIBLE)), frame=st.integers(18, 22))
def test_an_implausible_key_is_missed_the_same_way_in_every_sample_and_the_rest_are_exact(
    tmp_path, data, seed, kind, frame
):
    """Reachable keys (a standing body's own poses, away from the implausible one) are met exactly in the
    NPZ and the BVH; the implausible key is missed in every sample of a batch (three network outputs) by
    the same distance, the one the warning names, with its reason."""
    from keytween.skeleton import JOINT_INDEX, JOINT_NAMES
    from keytween.solve.plausible import check_keys, plausible_keys

    skeleton = Skeleton.default()
    clean = rigid_clip(skeleton, seed=seed)
    frames = sorted(data.draw(st.sets(st.sampled_from([*range(0, 8), *range(32, 40)]), min_size=1, max_size=4)))
    rows = {f: data.draw(subsets) for f in frames}
    joint = JOINT_INDEX[IMPLAUSIBLE[kind]]
    bad = clean[frame].copy()
    rows[frame] = [joint]
    if kind == "reach":
        rows[frame] = [0, joint]
        reach = np.linalg.norm(skeleton.rest_pose()[joint] - skeleton.rest_pose()[0])  # arms out: in line
        away = np.array([-1.0, 0.0, 0.0])
        bad[joint] = bad[0] + away * (reach + 0.4)
    elif kind == "speed":
        rows[frame - 1] = [0]
        bad[0] = clean[frame - 1, 0] + [0.0, 0.0, 3.0]
    elif kind == "height":
        bad[joint] = [bad[joint, 0], 2.6, bad[joint, 2]]
    else:
        bad[joint, 1] = -0.1
    order = sorted(rows)
    positions = np.stack([bad if f == frame else clean[f] for f in order])
    mask = np.zeros((len(order), NUM_JOINTS), bool)
    for row, f in enumerate(order):
        mask[row, rows[f]] = True
    keyframes = Keyframes(np.array(order), positions, mask)
    (move,) = plausible_keys(keyframes, skeleton, FPS).moves
    assert (move.joint, move.frame, move.kind) == (joint, frame, kind)
    # Every warning about it (a teleport is too fast and out of reach of the other keys) names that key.
    warned = [w for w in check_keys(keyframes, skeleton, FPS, len(clean), policy=True) if w.missed_joint is not None]
    assert warned and {(w.missed_joint, w.missed_frame) for w in warned} == {(JOINT_NAMES[joint], frame)}
    warning = warned[0]

    noisy = np.stack([clean + np.random.default_rng(seed + k).normal(0, 0.03, clean.shape) for k in range(3)])
    result = solve(noisy, FPS, skeleton, keyframes, config=SolveConfig.for_generation(plausible_keys=True))
    reachable = mask.copy()
    reachable[order.index(frame), joint] = False
    met = Keyframes(np.array(order), positions, reachable)
    for sample in range(3):
        (miss,) = result.misses[sample]
        assert (miss.joint, miss.frame) == (JOINT_NAMES[joint], frame) and miss.reason
        assert miss.distance == pytest.approx(warning.missed_by, abs=1e-4)
        motion = Motion.from_pose(result.rotations[sample], result.root[sample], skeleton, FPS, keyframes=keyframes)
        assert max_keyframe_error(motion.joints, met) < 1e-4
        path = save_bvh(motion, tmp_path / f"s{sample}.bvh")
        bvh = read_bvh(path)
        written = bvh_world_positions(bvh).numpy()
        names = [j.name for j in bvh.joints]
        assert max_keyframe_error(written[:, [names.index(name) for name in JOINT_NAMES]], met) < 1e-4


def test_a_root_key_off_the_path_is_reached_over_the_segment_by_the_velocity_ratio_rule():
    # The pelvis keyed 40 cm further and 10 cm higher at the last frame than the walk puts it: the root path
    # between the keys is corrected in proportion to its speed (refinement.correct_path), so the walk
    # gets there steadily (about half way at the middle, no jump before the key), not at its frame only.
    from conftest import walking_clip

    walk = walking_clip(frames=60, seed=2)
    target = walk[[0, 59]].copy()
    target[1, 0] += [0.0, 0.1, 0.4]
    mask = np.zeros((2, NUM_JOINTS), bool)
    mask[:, 0] = True
    keys = Keyframes(np.array([0, 59]), target, mask)
    moved = solve(walk, FPS, keyframes=keys).root - solve(walk, FPS).root
    assert np.abs(moved[59] - [0.0, 0.1, 0.4]).max() < 0.01
    assert 0.1 < moved[30, 2] < 0.3 and 0.01 < moved[30, 1] < 0.08
    assert np.abs(np.diff(moved[:, 2])).max() < 0.02  # at most 2 cm a frame of the 40: no jump to the key


def test_the_root_path_bends_through_a_moved_middle_key_without_a_kink():
    # The pelvis keyed 30 cm aside at the middle frame of a walk: the velocity-ratio correction meets it
    # with a kink there (its velocity turns in one frame, 10.6 m/s^2 once smoothed no more); the root path is
    # then smoothed through its keys (smoothing.smooth_through), which spreads the turn: the peak
    # acceleration stays under twice the walk's own (2.2 m/s^2 -> 4.1) and the key is met.
    from conftest import walking_clip

    walk = walking_clip(frames=60, seed=2)
    target = walk[[0, 30, 59]].copy()
    target[1, 0] += [0.3, 0.0, 0.0]
    mask = np.zeros((3, NUM_JOINTS), bool)
    mask[:, 0] = True
    keys = Keyframes(np.array([0, 30, 59]), target, mask)

    def peak_acceleration(root: np.ndarray) -> float:
        return float(np.linalg.norm(np.diff(root, 2, axis=0), axis=-1).max() * FPS**2)

    keyed = solve(walk, FPS, keyframes=keys)
    assert max_keyframe_error(keyed.joints, keys) < 1e-4
    assert peak_acceleration(keyed.root) < 2.5 * peak_acceleration(solve(walk, FPS).root)


def test_a_toe_keyed_on_the_floor_mid_swing_is_planted_there(walk):
    # The left toe keyed on the floor at the frame where the walk has it highest in its swing (moving,
    # off the floor: no contact would be detected there): the key says the foot stands, so the solve
    # holds it as a contact at its key (result.contacts, FOOT_JOINTS order: left ankle, left toe, ...).
    clip = walk.copy()
    clip[..., 1] -= clip[:, [10, 11], 1].min()
    frame = int(np.argmax(clip[5:-5, 10, 1])) + 5
    assert clip[frame, 10, 1] > 0.05
    toe = clip[frame, 10].copy()
    toe[1] = 0.0
    positions = np.zeros((1, NUM_JOINTS, 3))
    positions[0, 10] = toe
    mask = np.zeros((1, NUM_JOINTS), bool)
    mask[0, 10] = True
    keys = Keyframes([frame], positions, mask)
    free = solve(clip, FPS, None, None, None, SolveConfig.for_generation())
    keyed = solve(clip, FPS, None, keys, None, SolveConfig.for_generation())
    assert not free.contacts[frame, 1]  # the swinging toe is no contact of its own
    assert keyed.contacts[frame, 1] and np.linalg.norm(keyed.joints[frame, 10] - toe) < 1e-4
