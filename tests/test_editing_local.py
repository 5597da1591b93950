"""Edits keep what they do not touch: frames outside every window and lock stay as they were, keys stay exact."""

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from conftest import walking_clip
from keytween.errors import InputError
from keytween.metrics import max_keyframe_error
from keytween.motion import Keyframes, Motion
from keytween.pipeline import MotionGenerator
from keytween.pipeline.edit_plan import plan_edit
from keytween.sampling import SamplingConfig
from keytween.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS, Skeleton

LENGTH = 60
FPS = 20.0
FAST = SamplingConfig(steps=3)


@pytest.fixture(scope="module")
def generator(tiny_model):
    return MotionGenerator(tiny_model)


@pytest.fixture(scope="module")
def source():
    """A skeletal motion with its own keys (pelvis at 0, 30, 59; a wrist at 20), as generate leaves one."""
    joints = walking_clip(frames=LENGTH, seed=5, turn=1.0)
    motion = Motion(joints, FPS, "a person walks").skeletal()
    keys = Keyframes.from_joints(motion.joints, [0, 30, 59], [0])
    wrist = Keyframes.from_joints(motion.joints, [20], [21])
    merged = Keyframes(
        np.concatenate([keys.frames, wrist.frames]),
        np.concatenate([keys.positions, wrist.positions]),
        np.concatenate([keys.joint_mask, wrist.joint_mask]),
    )
    return Motion(motion.joints, FPS, motion.text, merged, motion.skeleton, motion.rotations)


def moved(motion, frame, joint, offset):
    positions = np.zeros((1, NUM_JOINTS, 3))
    positions[0, joint] = motion.joints[frame, joint] + np.asarray(offset)
    mask = np.zeros((1, NUM_JOINTS), bool)
    mask[0, joint] = True
    return Keyframes(np.array([frame]), positions, mask)


def reach_range(skeleton: Skeleton, a: int, b: int) -> tuple[float, float]:
    """(nearest, farthest) joints a and b of `skeleton` can be from each other in any pose: the bones between
    them are a free chain of links with ball joints (the two bones below their common ancestor are one rigid
    link, both fixed in its frame), which reaches every distance from max(0, 2 longest - sum) to the sum."""
    offsets = np.asarray(skeleton.offsets, np.float64)

    def up(joint):
        chain = [joint]
        while PARENTS[chain[-1]] >= 0:
            chain.append(PARENTS[chain[-1]])
        return chain

    from_a, from_b = up(a), up(b)
    top = next(j for j in from_a if j in from_b)
    below_a, below_b = from_a[: from_a.index(top)], from_b[: from_b.index(top)]
    links = [float(np.linalg.norm(offsets[j])) for j in below_a[:-1] + below_b[:-1]]
    if below_a and below_b:
        links.append(float(np.linalg.norm(offsets[below_a[-1]] - offsets[below_b[-1]])))
    else:
        links.append(float(np.linalg.norm(offsets[(below_a or below_b)[-1]])))
    return max(0.0, 2 * max(links) - sum(links)), sum(links)


# A pair of key joints within this distance (m) of the bones' full stretch (or fold) counts as out of reach: a
# key at the very edge of reach converges too slowly to be owed to 1e-4 m.
REACH_MARGIN = 1e-3


def out_of_reach(skeleton: Skeleton, targets: dict[int, np.ndarray]) -> bool:
    """True when no pose of `skeleton` puts its joints at targets {joint: position} (one frame's keys): for
    one or two joints (all these tests key at one frame) that is exact, by reach_range."""
    assert len(targets) <= 2, "out_of_reach decides one or two joints only"
    if len(targets) < 2:
        return False  # the root is free: one joint reaches anywhere
    (a, at), (b, bt) = targets.items()
    nearest, farthest = reach_range(skeleton, a, b)
    distance = float(np.linalg.norm(at - bt))
    return distance < nearest + REACH_MARGIN or distance > farthest - REACH_MARGIN


def key_targets(kept: Keyframes, new: Keyframes) -> dict[int, dict[int, np.ndarray]]:
    """{frame: {joint: position}} of the source's kept keys with the new keys' joints put over them."""
    targets: dict[int, dict[int, np.ndarray]] = {}
    for keys in (kept, new):
        for row, frame in enumerate(keys.frames):
            for joint in np.flatnonzero(keys.joint_mask[row]):
                targets.setdefault(int(frame), {})[int(joint)] = keys.positions[row, joint]
    return targets


def assert_keys_met_or_reported(edited: Motion, targets: dict[int, dict[int, np.ndarray]], misses) -> None:
    """Every key joint in targets {frame: {joint: position}} is met to 1e-4 m, or its frame's keys are out of
    the bones' reach and the edit reports the miss with its distance; no miss is reported that is not one."""
    reported = {(m.frame, m.joint): m.distance for m in misses}
    missed = {}
    for frame, joints in targets.items():
        for joint, position in joints.items():
            distance = float(np.linalg.norm(edited.joints[frame, joint] - position))
            if distance >= 1e-4:
                missed[frame, JOINT_NAMES[joint]] = distance
                assert out_of_reach(edited.skeleton, joints), (frame, JOINT_NAMES[joint], distance)
    assert reported.keys() == missed.keys(), (reported, missed)
    for entry, distance in missed.items():
        assert abs(reported[entry] - distance) < 1e-6, (entry, reported[entry], distance)


def test_the_reach_range_holds_every_pose(source):
    """The test's own yardstick: every pair of joints in every frame of the source lies within reach_range,
    and a pair joined by one bone is exactly that bone apart."""
    for a, b in [(0, 15), (16, 21), (0, 7), (20, 21), (10, 11), (15, 20)]:
        nearest, farthest = reach_range(source.skeleton, a, b)
        distance = np.linalg.norm(source.joints[:, a] - source.joints[:, b], axis=-1)
        assert nearest - 1e-9 <= distance.min() and distance.max() <= farthest + 1e-9
    bone = float(np.linalg.norm(source.skeleton.offsets[10]))
    assert np.allclose(reach_range(source.skeleton, 7, 10), (bone, bone))


def test_an_edit_that_changes_nothing_gives_the_source_back(generator, source):
    for mode in ("local", "resample"):
        result = generator.edit(source, mode=mode, sampling=FAST)
        assert np.array_equal(result.motion.joints, source.joints)
        assert np.array_equal(result.motion.keyframes.frames, source.keyframes.frames)
    # Restating the source's own keys, or its text, changes nothing either.
    restated = Keyframes.from_joints(source.joints, [10, 40], [0, 15])
    result = generator.edit(source, restated, text="a person walks", sampling=FAST)
    assert result.info.edit.unchanged and np.array_equal(result.motion.joints, source.joints)
    assert list(result.motion.keyframes.frames) == [0, 10, 20, 30, 40, 59]


@pytest.mark.slow
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    frame=st.integers(2, LENGTH - 3),
    joint=st.sampled_from([0, 10, 15, 20, 21]),
    offset=st.tuples(st.floats(-0.25, 0.25), st.floats(-0.1, 0.1), st.floats(-0.25, 0.25)),
    lock=st.one_of(st.none(), st.tuples(st.integers(0, LENGTH - 2), st.integers(1, 15))),
    window=st.sampled_from([0.3, 0.75]),
    mode=st.sampled_from(["local", "resample"]),
)
def test_frames_outside_windows_and_locks_stay_and_keys_are_exact(
    generator, source, frame, joint, offset, lock, window, mode
):
    locked = [] if lock is None else [(lock[0], min(LENGTH, lock[0] + lock[1]))]
    if any(a <= frame < b for a, b in locked) or frame in source.keyframes.frames:
        locked = []
    keys = moved(source, frame, joint, offset)
    result = generator.edit(source, keys, locked=locked, window=window, mode=mode, sampling=FAST, fixed_point_iters=1)
    edited, plan = result.motion, result.info.edit
    change = np.linalg.norm(edited.joints.astype(np.float64) - source.joints, axis=-1).max(-1)
    assert change[plan.weight == 0].max(initial=0.0) < 1e-6
    for start, end in locked:
        assert change[start:end].max() < 1e-6
    radius = window * FPS
    far = np.abs(np.arange(LENGTH) - frame) > radius
    assert (plan.weight[far] == 0).all()
    # Every key (the source's kept ones and the new one) is met, or out of the bones' reach and reported
    # (the new one at a frame the source keys too); none is dropped.
    assert set(source.keyframes.frames) <= set(edited.keyframes.frames)
    assert_keys_met_or_reported(edited, key_targets(source.keyframes, keys), result.info.misses[0])


move = st.tuples(
    st.integers(1, LENGTH - 2),
    st.sampled_from([0, 7, 10, 15, 16, 20, 21]),
    st.tuples(st.floats(-0.3, 0.3), st.floats(-0.15, 0.15), st.floats(-0.3, 0.3)),
)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
# Keys the bones cannot meet together, found by the search: the left shoulder keyed 33 cm off at frame 20,
# 3.1 cm farther from the kept right wrist key than the arms and collars reach (the shoulder is missed);
# the head keyed 23 cm off at frame 30, where the kept pelvis key holds the spine's base (the pelvis is missed).
@example(moves=[(20, 16, (0.24576117070221742, 0.07416701466281014, 0.1938613930373126))], locks=[(30, 4), (3, 2)],
         drop={0, 59}, window=0.9543241588062504)  # fmt: skip
@example(moves=[(30, 15, (0.22114990984019595, 0.07577045445381103, 0.0))], locks=[], drop=set(), window=0.1)
# The same joints moved within reach: every key met.
@example(moves=[(30, 15, (0.0, -0.1, 0.05)), (20, 16, (-0.05, 0.0, 0.05))], locks=[], drop=set(), window=0.5)
@given(
    moves=st.lists(move, min_size=1, max_size=3, unique_by=lambda m: m[0]),
    locks=st.lists(st.tuples(st.integers(0, LENGTH - 2), st.integers(1, 12)), max_size=2),
    drop=st.sets(st.sampled_from([0, 20, 30, 59]), max_size=2),
    window=st.floats(0.1, 1.2),
)
def test_several_moves_locks_and_dropped_keys(generator, source, moves, locks, drop, window):
    """Random key moves (one to three, any joint, up to 30 cm) with random locks and some of the source's
    keys dropped: frames outside every window and every lock stay within 1e-4 cm of the source, every
    kept key of the source and every new key is met to 1e-4 m unless the bones cannot meet its frame's
    keys together (then the edit reports that miss), and a dropped key is no key of the edit."""
    locked = [(a, min(LENGTH, a + n)) for a, n in locks]
    moves = [m for m in moves if not any(a <= m[0] < b for a, b in locked)]
    if not moves:
        return
    rows = [moved(source, frame, joint, offset) for frame, joint, offset in moves]
    keys = Keyframes(
        np.concatenate([k.frames for k in rows]),
        np.concatenate([k.positions for k in rows]),
        np.concatenate([k.joint_mask for k in rows]),
    )
    drop = sorted(drop - {m[0] for m in moves})
    result = generator.edit(source, keys, locked=locked, window=window, drop_keys=drop, sampling=FAST)
    edited, plan = result.motion, result.info.edit
    change = np.linalg.norm(edited.joints.astype(np.float64) - source.joints, axis=-1).max(-1)
    assert change[plan.weight == 0].max(initial=0.0) < 1e-6  # 1e-4 cm
    for start, end in locked:
        assert change[start:end].max() < 1e-6
    # A frame farther than the window from every moved key does not change.
    reach = np.min([np.abs(np.arange(LENGTH) - m[0]) for m in moves], axis=0)
    assert change[reach > window * FPS + 1].max(initial=0.0) < 1e-6
    kept = [f for f in source.keyframes.frames if f not in drop]
    assert set(kept) <= set(edited.keyframes.frames) and not set(drop) & set(plan.kept)
    rows = np.isin(source.keyframes.frames, kept)
    source_kept = Keyframes(source.keyframes.frames[rows], source.keyframes.positions[rows],
                            source.keyframes.joint_mask[rows])  # fmt: skip
    # A new key at a source key's frame replaces the joints it names there; the source's others stay. A new
    # key there may ask for a pose the bones cannot take (a shoulder 30 cm from where a kept wrist key
    # holds the hand): only such keys are missed, and the edit reports each by how much.
    assert_keys_met_or_reported(edited, key_targets(source_kept, keys), result.info.misses[0])


def test_without_the_solve_the_network_redraws_the_windows_alone(generator, source):
    """skeleton_solve=None: the network re-samples the windows (its keyframe imputation meets the key) and
    its joints are blended into the source's own there; a motion without a skeleton keeps its joints."""
    plain = Motion(source.joints + 0.001 * np.sin(np.arange(LENGTH))[:, None, None], FPS, source.text)
    keys = moved(plain, 40, 21, (0.2, 0.0, 0.1))
    result = generator.edit(plain, keys, locked=[(0, 10)], skeleton_solve=None, sampling=FAST, fixed_point_iters=1)
    plan = result.info.edit
    assert plan.windows == [(25, 56)]
    still = plan.weight == 0
    assert np.array_equal(result.motion.joints[still], plain.joints[still])
    assert max_keyframe_error(result.motion.joints, keys) < 1e-4
    assert np.abs(result.motion.joints[~still] - plain.joints[~still]).max() > 1e-3


@pytest.mark.slow
def test_a_new_text_changes_its_range_alone(generator, source):
    result = generator.edit(source, text="a person jumps", text_range=(30, 60), sampling=FAST, fixed_point_iters=1)
    change = np.linalg.norm(result.motion.joints.astype(np.float64) - source.joints, axis=-1).max(-1)
    assert change[:30].max() < 1e-6
    assert result.info.edit.windows == [(30, 60)]
    assert max_keyframe_error(result.motion.joints, result.info.edit.keyframes) < 1e-4
    assert result.motion.text == "a person jumps"


def test_the_plan(source):
    keys = moved(source, 40, 21, (0.2, 0.0, 0.0))
    plan = plan_edit(source, keys, locked=[(0, 10)], window=0.5)
    assert plan.changed == (40,) and plan.windows == [(30, 51)]
    assert plan.weight[40] == 1.0 and plan.weight[29] == 0 and plan.weight[51] == 0
    assert np.all(np.diff(plan.weight[30:41]) > 0) and np.all(np.diff(plan.weight[40:51]) < 0)
    # A lock cuts the window short: the change fades to 0 at it.
    near = plan_edit(source, keys, locked=[(44, 50)], window=0.5)
    assert near.weight[44:50].max() == 0 and near.windows == [(30, 44)]
    # A new key at a frame the source keys merges joint by joint: the source's pelvis stays keyed.
    at_key = plan_edit(source, moved(source, 30, 21, (0.1, 0, 0)))
    row = list(at_key.keyframes.frames).index(30)
    assert at_key.keyframes.joint_mask[row, [0, 21]].all()
    # Dropped keys are gone from the plan and from nothing else.
    dropped = plan_edit(source, drop_keys=[20])
    assert dropped.dropped == (20,) and 20 not in dropped.keyframes.frames and dropped.unchanged
    assert plan_edit(source, drop_keys="all").kept == ()
    with pytest.raises(InputError, match="no source keyframe at frame"):
        plan_edit(source, drop_keys=[21])
    with pytest.raises(InputError, match="both locked"):
        plan_edit(source, keys, locked=[(35, 45)])
    with pytest.raises(InputError, match="window"):
        plan_edit(source, keys, window=-1.0)
    with pytest.raises(InputError, match="text range"):
        plan_edit(source, text_changed=True, text_range=(50, 70))


def test_a_local_edit_keeps_the_source_skeleton(generator, source):
    other = Skeleton(source.skeleton.offsets * 1.1)
    with pytest.raises(InputError, match="keeps the source's skeleton"):
        generator.edit(source, moved(source, 40, 21, (0.1, 0, 0)), skeleton=other, sampling=FAST)
    with pytest.raises(InputError, match="unknown edit mode"):
        generator.edit(source, mode="magic")


@pytest.fixture(scope="module")
def generated(tiny_model, tmp_path_factory):
    """A motion `keytween generate` wrote (skeletal, with its keys and contacts), and its folder."""
    import json

    from keytween.cli import main

    folder = tmp_path_factory.mktemp("generated")
    clip = walking_clip(frames=LENGTH, seed=3)
    keys = {"format": "keytween-keyframes/1", "length": LENGTH, "keyframes": []}
    for frame in (0, 25, 59):
        keys["keyframes"].append({"frame": frame, "joints": {"pelvis": clip[frame, 0].tolist()}})
    keys["keyframes"].append({"frame": 40, "joints": {"right_wrist": clip[40, 21].tolist()}})
    (folder / "keys.json").write_text(json.dumps(keys))
    out = folder / "out"
    arguments = ["generate", "--text", "a person walks", "--keyframes", str(folder / "keys.json")]
    code = main(
        [*arguments, "--model", str(tiny_model), "--steps", "3", "--out", str(out), "--video", "none", "--quiet"]
    )
    assert code == 0
    return out / "sample_0.npz"


def edit_command(tiny_model, source, out, *words):
    from keytween.cli import main

    arguments = ["edit", "--motion", str(source), "--model", str(tiny_model), "--steps", "3", "--out", str(out)]
    return main([*arguments, "--video", "none", "--quiet", "--fixed-point-iters", "1", *map(str, words)])


@pytest.mark.slow
def test_the_cli_gives_the_source_back_in_the_npz_and_the_bvh(tiny_model, generated, tmp_path, capsys):
    import json

    from keytween.io import load_motion

    source = Motion.load(generated)
    assert edit_command(tiny_model, generated, tmp_path / "same") == 0
    line = capsys.readouterr().out
    assert "keeps the source's keys at frames 0, 25, 40, 59; changes nothing" in line
    edited = Motion.load(tmp_path / "same" / "sample_0.npz")
    assert np.abs(edited.joints - source.joints).max() == 0.0
    bvh = load_motion(tmp_path / "same" / "sample_0.bvh")
    assert np.linalg.norm(bvh.joints - source.joints, axis=-1).max() < 1e-6  # 1e-4 cm
    report = json.loads((tmp_path / "same" / "report.json").read_text())
    assert report["kept_keys"] == [0, 25, 40, 59] and report["windows"] == []
    assert report["max_joint_change_outside_windows_cm"] == 0.0


@pytest.mark.slow
def test_the_cli_moves_one_key_and_keeps_the_rest(tiny_model, generated, tmp_path, capsys):
    import json

    source = Motion.load(generated)
    wrist = (source.joints[30, 20] + [0.0, 0.1, 0.2]).tolist()
    keys = {"format": "keytween-keyframes/1", "keyframes": [{"frame": 30, "joints": {"left_wrist": wrist}}]}
    (tmp_path / "move.json").write_text(json.dumps(keys))
    out = tmp_path / "moved"
    assert edit_command(tiny_model, generated, out, "--keyframes", tmp_path / "move.json", "--window", "0.5") == 0
    assert "may change frames 20-40, the others stay as they were" in capsys.readouterr().out
    edited = Motion.load(out / "sample_0.npz")
    change = np.linalg.norm(edited.joints - source.joints, axis=-1).max(-1)
    assert change[:20].max() < 1e-6 and change[41:].max() < 1e-6
    assert np.linalg.norm(edited.joints[30, 20] - wrist) < 1e-4
    assert max_keyframe_error(edited.joints, source.keyframes) < 1e-4
    report = json.loads((out / "report.json").read_text())
    assert report["changed_keys"] == [30] and report["windows"] == [[20, 41]] and report["mode"] == "local"
    assert report["max_joint_change_outside_windows_cm"] < 1e-4
    # The source's key at frame 40 dropped: it is no longer in the output's keys.
    assert edit_command(tiny_model, generated, tmp_path / "dropped", "--drop-key", "40") == 0
    assert list(Motion.load(tmp_path / "dropped" / "sample_0.npz").keyframes.frames) == [0, 25, 59]


@pytest.mark.parametrize(
    "words,message",
    [
        (["--window", "-1"], "--window"),
        (["--text", "a person jumps", "--text-range", "5"], "--text-range"),
        (["--text-range", "5:9"], "give --text too"),
        (["--text", "a person jumps", "--text-range", "50:90"], "text range 50:90 is outside"),
        (["--drop-key", "7"], "no source keyframe at frame(s) 7"),
        (["--drop-key", "x"], "--drop-key"),
        (["--skeleton", "BIG"], "keeps the source's skeleton"),
    ],
)
def test_bad_edits_are_one_line(tiny_model, generated, tmp_path, capsys, words, message):
    big = tmp_path / "big.npz"
    Motion(walking_clip(frames=10) * 1.2, FPS).save(big)
    words = [str(big) if word == "BIG" else word for word in words]
    if "--skeleton" in words:
        words += ["--keyframes", str(tmp_path / "move.json")]
        moved_wrist = (Motion.load(generated).joints[30, 20] + 0.1).tolist()
        keys = {"format": "keytween-keyframes/1", "keyframes": [{"frame": 30, "joints": {"left_wrist": moved_wrist}}]}
        (tmp_path / "move.json").write_text(__import__("json").dumps(keys))
    code = edit_command(tiny_model, generated, tmp_path / "bad", *words)
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and err.count("\n") == 1
    assert message in err


@pytest.mark.parametrize("seed", [0, 2, 4])
def test_moving_the_pelvis_away_does_not_lift_a_standing_foot(generator, seed):
    """The pelvis keyed 20-30 cm sideways in a walk: the feet it leaves on the floor stay there (the
    pelvis is lowered a little where a leg could not reach down), so the share of frames with both feet
    off the floor does not grow and no toe stands more than 5 mm above the source's lowest toe."""
    from keytween.metrics import feet_off_floor
    from keytween.skeleton import TOE_JOINTS

    walk = Motion(walking_clip(frames=LENGTH, seed=seed, turn=1.0), FPS, "a person walks").skeletal()
    keys = Keyframes.from_joints(walk.joints, [0, 30, 59], [0])
    walk = Motion(walk.joints, FPS, walk.text, keys, walk.skeleton, walk.rotations)
    toes = list(TOE_JOINTS)
    for side in (0.2, -0.2, 0.3):
        result = generator.edit(walk, moved(walk, 40, 0, (side, 0.0, 0.0)), sampling=FAST)
        edited = np.asarray(result.motion.joints, np.float64)
        assert feet_off_floor(edited) <= feet_off_floor(walk.joints)
        rise = edited[:, toes, 1].min(-1) - walk.joints[:, toes, 1].min(-1)
        assert rise.max() < 0.005, (side, int(rise.argmax()), rise.max())
        assert max_keyframe_error(edited, result.info.edit.keyframes) < 1e-4 and not result.info.misses[0]
        change = np.linalg.norm(edited - walk.joints, axis=-1).max(-1)
        assert change[result.info.edit.weight == 0].max() < 1e-6
