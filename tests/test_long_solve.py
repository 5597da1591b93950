"""A long motion's solve, its loading and its BVH text in pieces: each piece-wise way gives the numbers of the
one-piece way (the pieces made small here, so short clips cross their edges), and memory is bounded by work:
numpy's peak in the banded solves scales with frames, and `keytween cleanup`'s resident peak grows by at most a
few KB a frame, so that at the 100,000-frame limit it stays under 1 GB."""

from __future__ import annotations

import os
import subprocess
import sys
import tracemalloc

import numpy as np
import pytest
import torch

from conftest import walking_clip
from keytween import skeleton as skeleton_module
from keytween.bvh import export, format_bvh, parse_bvh, save_bvh
from keytween.errors import InputError
from keytween.motion import Keyframes, Motion
from keytween.skeleton import NUM_JOINTS, Skeleton, forward_kinematics, inverse_kinematics
from keytween.solve import SolveConfig, smoothing, solve

FPS = 20.0


def noisy(frames: int, seed: int = 0) -> np.ndarray:
    clip = walking_clip(frames=frames, seed=seed, speed=0.8)
    return clip + np.random.default_rng(seed).normal(0, 0.01, clip.shape)


def keys_of(clip: np.ndarray) -> Keyframes:
    frames = np.array([3, len(clip) // 2, len(clip) - 4])
    mask = np.zeros((3, NUM_JOINTS), bool)
    mask[:, [0, 10, 20]] = True
    return Keyframes(frames, clip[frames] + 0.03, mask)


def test_kinematics_in_pieces_give_the_numbers_of_one_piece(monkeypatch):
    joints = torch.as_tensor(noisy(50)[None].repeat(2, 0))  # (2, 50, 22, 3): pieces cross the batch too
    offsets = Skeleton.from_joints(joints[0].numpy()).tensor()
    rotations, root = inverse_kinematics(joints, offsets)
    posed = forward_kinematics(rotations, root, offsets)
    monkeypatch.setattr(skeleton_module, "KINEMATICS_CHUNK", 7)
    rotations_in_pieces, root_in_pieces = inverse_kinematics(joints, offsets)
    assert torch.equal(rotations_in_pieces, rotations) and torch.equal(root_in_pieces, root)
    assert torch.equal(forward_kinematics(rotations, root, offsets), posed)
    # Gradients go through one piece (autograd), with the same numbers.
    leaf = rotations.clone().requires_grad_(True)
    assert torch.equal(forward_kinematics(leaf, root, offsets).detach(), posed)


@pytest.mark.parametrize("generation", [False, True])
def test_the_solve_in_pieces_gives_the_numbers_of_one_piece(monkeypatch, generation):
    """Kinematics and the legs' IK a few poses at a time, the banded solves a few channels at a time."""
    clip = noisy(60, seed=1)
    config = SolveConfig.for_generation(max_jerk=300.0) if generation else SolveConfig(max_jerk=300.0)
    whole = solve(clip, FPS, keyframes=keys_of(clip), config=config)
    monkeypatch.setattr(skeleton_module, "KINEMATICS_CHUNK", 7)
    monkeypatch.setattr("keytween.solve.plant.KINEMATICS_CHUNK", 7)
    monkeypatch.setattr(smoothing, "SOLVE_VALUES", 60 * 4)  # 4 channels at a time
    pieces = solve(clip, FPS, keyframes=keys_of(clip), config=config)
    for name in ("rotations", "root", "joints", "contacts"):
        np.testing.assert_array_equal(getattr(pieces, name), getattr(whole, name), err_msg=name)
    assert repr(pieces.misses) == repr(whole.misses)


def test_banded_solves_a_few_channels_at_a_time_are_the_same_and_their_memory_scales_with_frames(monkeypatch):
    rng = np.random.default_rng(0)

    def solved(frames: int):
        values = np.cumsum(rng.normal(0, 0.01, (frames, 66)), axis=0)
        weights = np.where(rng.random((frames, 66)) < 0.05, 0.0, 1.0)
        tracemalloc.start()
        try:
            out = smoothing.limit_jerk(smoothing.whittaker(values, weights, 16.0), weights, 1e-4, iterations=5)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        return values, weights, out, peak

    monkeypatch.setattr(smoothing, "SOLVE_VALUES", 8_000 * 8)  # 8 channels at a time at 8,000 frames
    values, weights, out, peak = solved(8_000)
    monkeypatch.setattr(smoothing, "SOLVE_VALUES", 1 << 40)  # every channel at once
    whole = smoothing.limit_jerk(smoothing.whittaker(values, weights, 16.0), weights, 1e-4, iterations=5)
    np.testing.assert_array_equal(out, whole)
    monkeypatch.setattr(smoothing, "SOLVE_VALUES", 16_000 * 8)
    twice = solved(16_000)[3]
    # The result and its input are 2 x 4 MB at 8,000 frames: a few such arrays, twice as many at twice the frames.
    assert peak < 4 * values.nbytes and twice < 2.2 * peak, (peak, twice, values.nbytes)


def test_a_bvh_text_written_in_pieces_is_the_text_of_one_piece(monkeypatch, tmp_path):
    clip = walking_clip(frames=45, seed=2)
    motion = Motion(clip, FPS)
    texts = {(units, positions): format_bvh(motion, units, positions) for units in ("m", "cm") for positions in
             (False, True)}  # fmt: skip
    monkeypatch.setattr(export, "ROWS_AT_A_TIME", 4)
    for (units, positions), text in texts.items():
        assert format_bvh(motion, units, positions) == text
        written = save_bvh(motion, tmp_path / f"{units}{positions}.bvh", units, positions)
        assert written.read_text() == text
    np.testing.assert_array_equal(parse_bvh(texts["m", False]).motion, parse_bvh(format_bvh(motion)).motion)


def test_a_pose_in_pieces_is_the_motion_of_one_piece_and_checked_the_same(monkeypatch):
    clip = noisy(40, seed=3)
    skeleton = Skeleton.from_joints(clip)
    rotations, root = (t.numpy() for t in inverse_kinematics(torch.as_tensor(clip), skeleton.tensor()))
    whole = Motion.from_pose(rotations, root, skeleton, FPS)
    monkeypatch.setattr(skeleton_module, "KINEMATICS_CHUNK", 6)
    pieces = Motion.from_pose(rotations, root, skeleton, FPS)
    assert pieces.joints.dtype == np.float32
    np.testing.assert_array_equal(pieces.joints, whole.joints)
    far = root.copy()
    far[30] = 1e300  # beyond float32: refused by its size, not turned into inf
    with pytest.raises(InputError, match="from the origin"):
        Motion.from_pose(rotations, far, skeleton, FPS)
    far[10] = np.nan
    with pytest.raises(InputError, match="NaN or infinite"):
        Motion.from_pose(rotations, far, skeleton, FPS)


# ------------------------------------------------------------------------------------- cleanup's peak
# The child's own peak is its VmHWM: ru_maxrss would carry over the resident size of the process it was
# forked from (Linux keeps it across exec), so under a pytest process of 1 GB every child would "peak" there.
_CHILD = r"""
import os, sys
import keytween.cli, keytween.commands.cleanup, keytween.io, keytween.solve
start = int(open("/proc/self/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
code = keytween.cli.main(["cleanup", sys.argv[1], sys.argv[2]])
peak = next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM:"))
print(code, start, peak * 1024)
"""


def _cleanup_peak(tmp_path, frames: int) -> int:
    """How far `keytween cleanup` of a walk of `frames` frames (a BVH) rises above the resident size of a
    process that has imported keytween (bytes)."""
    lines = format_bvh(Motion(walking_clip(frames=400, seed=5, speed=0.9), FPS)).splitlines()
    motion_at = lines.index("MOTION")
    rows = lines[motion_at + 3 :]
    rows = (rows * (frames // len(rows) + 1))[:frames]
    source = tmp_path / f"walk_{frames}.bvh"
    head = lines[: motion_at + 1] + [f"Frames: {frames}", lines[motion_at + 2]]
    source.write_text("\n".join(head + rows) + "\n")
    # One hash seed: with Python's random one, the order of some set or dict walked in the solve moves the
    # peak by 10-25 MB from run to run (per frame 5.2-8.4 KB over three runs; 6.0-6.3 KB with one seed).
    answer = subprocess.run(
        [sys.executable, "-c", _CHILD, str(source), str(tmp_path / f"clean_{frames}.bvh")],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "PYTHONHASHSEED": "0", "OMP_NUM_THREADS": "1"},
    )
    code, start, peak = (int(word) for word in answer.stdout.split()[-3:])
    assert code == 0, answer.stderr
    return peak - start


@pytest.mark.slow  # two child processes: cleanup of 10,000 and 30,000 frames
@pytest.mark.skipif(sys.platform != "linux", reason="reads /proc/self/statm")
def test_cleanup_memory_grows_by_a_few_kb_a_frame_and_stays_under_1_gb_at_the_frame_limit(tmp_path):
    frames = 10_000
    # 20,000 frames apart: the peaks of two runs of one size differ by up to ~20 MB (allocator and thread
    # timing), 1 KB a frame over 10,000 frames, half that over 20,000.
    once, thrice = _cleanup_peak(tmp_path, frames), _cleanup_peak(tmp_path, 3 * frames)
    per_frame = (thrice - once) / (2 * frames)
    # Before the solve went in pieces, rotation matrices of every joint in float64 through every stage: about
    # 14 KB a frame (1.7 GB at 100,000 frames). Now about 6 KB, most of it the float64 rotations and joints
    # that the stages pass on.
    assert per_frame < 7.5 * 1024, per_frame
    at_limit = thrice + per_frame * (100_000 - 3 * frames)
    assert at_limit < 1024**3 - 300 * 1024**2, at_limit / 2**20  # plus ~250 MB of Python, torch and keytween
