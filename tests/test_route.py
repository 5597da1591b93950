"""The route: the root follows a smooth curve through root keyframes that are close together."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from keytween.motion import Keyframes
from keytween.skeleton import NUM_JOINTS, Skeleton
from keytween.solve import SolveConfig, solve
from keytween.solve.route import follow_route, pace_path, route_weights

FPS = 20.0


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(frames=st.integers(3, 200), data=st.data(), gap=st.floats(0.1, 5.0), seed=st.integers(0, 2**16))
def test_keys_stay_exact_and_long_gaps_keep_their_own_path(frames, data, gap, seed):
    keys = sorted(data.draw(st.sets(st.integers(0, frames - 1), min_size=2, max_size=8)))
    rng = np.random.default_rng(seed)
    path = torch.from_numpy(np.cumsum(rng.normal(0, 0.05, (2, frames, 3)), axis=1))
    targets = torch.from_numpy(rng.normal(0, 2.0, (len(keys), 3)))
    path[:, keys] = targets
    out = follow_route(path, keys, targets, FPS, gap)
    assert torch.equal(out[:, keys], targets.expand(2, -1, -1))
    assert torch.equal(out[..., 1], path[..., 1])  # the pelvis height is the path's own
    keep = route_weights(keys, frames, FPS, gap)
    own = keep == 1.0
    # Outside the keys, and over gaps of 2 * route_gap or more, the path keeps its own way (paced along it).
    for b in range(2 if own.any() else 0):
        assert _distance_to_polyline(out[b, own][:, [0, 2]].numpy(), path[b][:, [0, 2]].numpy()).max() < 1e-9
    assert torch.isfinite(out).all()


def _distance_to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distance of each point (n, 2) to the polyline through `line` (m, 2)."""
    start, end = line[:-1], line[1:]
    along = end - start
    t = np.clip(np.einsum("nmk,mk->nm", points[:, None] - start, along) / np.maximum((along**2).sum(-1), 1e-300), 0, 1)
    nearest = start + t[..., None] * along
    return np.linalg.norm(points[:, None] - nearest, axis=-1).min(axis=1)


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(frames=st.integers(3, 200), data=st.data(), seed=st.integers(0, 2**16))
def test_a_paced_path_keeps_its_shape_its_keys_and_its_ends(frames, data, seed):
    keys = sorted(data.draw(st.sets(st.integers(0, frames - 1), max_size=6)))
    rng = np.random.default_rng(seed)
    path = np.cumsum(rng.normal(0, 0.05, (frames, 2)) * rng.integers(0, 2, (frames, 1)), axis=0)  # with stalls
    paced = pace_path(path, keys, FPS)
    kept = sorted({0, frames - 1, *keys})
    assert np.array_equal(paced[kept], path[kept])
    assert _distance_to_polyline(paced, path).max() < 1e-9
    assert np.all(np.isfinite(paced))


def test_a_long_gap_keeps_its_way_but_not_its_stall_and_sprint():
    frames = 181  # keys 9 s apart: the network's own path counts
    time = np.arange(frames) / FPS
    # A walk that wanders 50 cm to the side and surges: every 2 s it nearly stops, then runs at 2.1 m/s.
    z = 1.1 * (time - 0.9 / np.pi * np.cos(np.pi * time) + 0.9 / np.pi)
    path = np.stack([0.5 * np.sin(np.pi * time / 9), np.full(frames, 0.9), z], -1)
    keys = [0, frames - 1]
    out = follow_route(torch.from_numpy(path)[None], keys, torch.from_numpy(path[keys]), FPS, route_gap=3.0)[0]
    out = out.numpy()
    speed = np.linalg.norm(np.diff(out[:, [0, 2]], axis=0), axis=-1) * FPS
    own = np.linalg.norm(np.diff(path[:, [0, 2]], axis=0), axis=-1) * FPS
    assert own.max() > 2.0 and own.min() < 0.2  # the sprints and the stalls
    assert speed[20:160].max() < 1.5 and speed[20:160].min() > 0.7  # paced: steady (real walks vary 10-20 %)
    assert _distance_to_polyline(out[:, [0, 2]], path[:, [0, 2]]).max() < 1e-9  # the same way
    assert np.array_equal(out[keys], path[keys])


def test_a_path_that_stalls_and_sprints_between_keys_becomes_steady():
    frames, keys = 121, [0, 40, 80, 120]
    speed = 1.2  # m/s along z: keys every 2 s on a straight walk
    time = np.arange(frames) / FPS
    steady = np.stack([np.zeros(frames), np.full(frames, 0.9), speed * time], -1)
    # The network's way: it stands still for half of each gap, then covers the gap at twice the speed.
    stalled = steady.copy()
    for start, end in zip(keys[:-1], keys[1:], strict=True):
        middle = (start + end) // 2
        stalled[start:middle, 2] = steady[start, 2]
        stalled[middle : end + 1, 2] = np.linspace(steady[start, 2], steady[end, 2], end - middle + 1)
    stalled[:, 0] += 0.2 * np.sin(np.pi * time)  # and it strays 20 cm to the side
    path = torch.from_numpy(stalled)[None]
    targets = torch.from_numpy(steady[keys])
    out = follow_route(path, keys, targets, FPS, route_gap=3.0)[0].numpy()
    # Collinear keys at equal times: the natural spline through them is the steady walk itself.
    assert np.abs(out - steady).max() < 1e-9
    assert follow_route(path, keys, targets, FPS, route_gap=0.0) is path  # off: the path as it was


def test_generation_settings_steady_the_root_between_close_keys_and_stay_exact():
    skeleton = Skeleton.default()
    frames = 81
    time = np.arange(frames) / FPS
    from keytween.skeleton import forward_kinematics

    rotations = torch.eye(3, dtype=torch.float64).expand(frames, NUM_JOINTS, 3, 3).clone()
    lift = -float(
        forward_kinematics(rotations[:1], torch.zeros(1, 3, dtype=torch.float64), skeleton.tensor())[0, :, 1].min()
    )
    walk = np.stack([np.zeros(frames), np.full(frames, lift), 1.0 * time], -1)
    lurch = walk.copy()
    local = time % 2.0  # in each 2 s gap: still for 1 s, then 2 m/s
    lurch[:, 2] = 2.0 * (time // 2.0) + 2.0 * np.clip(local - 1.0, 0.0, None)
    joints = forward_kinematics(rotations, torch.from_numpy(lurch), skeleton.tensor()).numpy()
    keys = [0, 40, 80]
    keyframes = Keyframes(
        np.array(keys),
        forward_kinematics(rotations, torch.from_numpy(walk), skeleton.tensor()).numpy()[keys],
        np.ones((3, NUM_JOINTS), bool),
    )
    plain = solve(joints, FPS, skeleton, keyframes, config=SolveConfig(contacts=False))
    routed = solve(joints, FPS, skeleton, keyframes, config=SolveConfig.for_generation(contacts=False))
    for result in (plain, routed):
        assert result.misses == [[]]
    peak = {
        name: np.linalg.norm(np.diff(r.root, axis=0), axis=-1).max() * FPS
        for name, r in (("plain", plain), ("routed", routed))
    }
    assert peak["routed"] < 1.1  # the steady walk's 1 m/s, where the lurch peaks at 2
    assert peak["plain"] > 1.5
    assert np.abs(routed.root[:, 2] - walk[:, 2]).max() < 0.02
