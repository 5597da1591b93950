"""SS Similarity (the segments between adjacent keyframes, embedded and compared with the real clip's) and
the retrieval check of an evaluator against its clips' captions."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from keytween.data import MotionItem
from keytween.errors import InputError
from keytween.evaluator.config import MIN_MOTION_FRAMES, MIN_SEGMENT_SECONDS
from keytween.evaluator.inputs import check_fps, item_rows
from keytween.evaluator.model import Evaluator
from keytween.geometry import check_joints


def segment_bounds(keyframe_frames: np.ndarray, frames: int, fps: float) -> list[tuple[int, int]]:
    """Inclusive (first, last) frames of the segments between adjacent keyframes of a clip of `frames` frames.

    A segment shorter than MIN_SEGMENT_SECONDS is widened symmetrically about its middle to that length
    and shifted inwards where it would leave the clip (the whole clip when the clip is shorter). A clip
    with fewer than two distinct keyframes has one segment: the whole clip.
    """
    keys = np.asarray(keyframe_frames)
    if keys.ndim != 1 or (keys.size and not np.all(np.equal(np.mod(keys, 1), 0))):
        raise InputError(f"keyframe frames must be a 1-D list of whole frame numbers, got {keys.tolist()!r}")
    keys = np.unique(keys.astype(np.int64))
    if keys.size and (keys[0] < 0 or keys[-1] >= frames):
        raise InputError(f"keyframe frames must lie in 0..{frames - 1}, got {keys[0]}..{keys[-1]}")
    if len(keys) < 2:
        return [(0, frames - 1)]
    minimum = min(frames, int(math.ceil(MIN_SEGMENT_SECONDS * fps - 1e-9)) + 1)
    bounds = []
    for first, last in zip(keys[:-1].tolist(), keys[1:].tolist(), strict=True):
        missing = minimum - (last - first + 1)
        if missing > 0:
            first, last = first - missing // 2, last + missing - missing // 2
            shift = max(0, -first) - max(0, last - (frames - 1))
            first, last = first + shift, last + shift
        bounds.append((first, last))
    return bounds


def ss_similarity(
    evaluator: Evaluator,
    generated: Sequence[np.ndarray],
    real: Sequence[np.ndarray],
    keyframe_frames: Sequence[np.ndarray],
    fps: float,
) -> float:
    """SS Similarity: mean cosine between the embeddings of each generated segment between adjacent
    keyframes and the same segment of the real clip, over all segments of all clips (see segment_bounds).

    generated[i] and real[i] are world joints (frames, 22, 3) of the same length at fps; keyframe_frames[i]
    lists clip i's keyframed frame numbers.
    """
    fps = check_fps(fps)
    if not (len(generated) == len(real) == len(keyframe_frames)) or not len(generated):
        raise InputError(
            f"give one real clip and one list of keyframe frames per generated clip, got "
            f"{len(generated)}, {len(real)} and {len(keyframe_frames)}"
        )
    generated_segments, real_segments = [], []
    for i, (ours, theirs, keys) in enumerate(zip(generated, real, keyframe_frames, strict=True)):
        ours, theirs = np.asarray(ours), np.asarray(theirs)
        check_joints(ours, 1, f"generated[{i}]")
        check_joints(theirs, 1, f"real[{i}]")
        if len(ours) != len(theirs):
            raise InputError(f"generated[{i}] has {len(ours)} frames and real[{i}] {len(theirs)}; they must match")
        for first, last in segment_bounds(keys, len(ours), fps):
            generated_segments.append(ours[first : last + 1])
            real_segments.append(theirs[first : last + 1])
    ours = evaluator.encode_motions(generated_segments, fps)
    theirs = evaluator.encode_motions(real_segments, fps)
    return float((ours * theirs).sum(axis=1).mean())


def first_captions(items: Sequence[MotionItem]) -> list[str]:
    """Each item's first caption: the fixed text of a clip in retrieval checks."""
    return [item.captions[0].text for item in items]


@dataclass(frozen=True)
class RetrievalCheck:
    """R-precision top-1..3 of clips against their own captions, shuffled captions, and chance."""

    clips: int
    own: np.ndarray
    shuffled: np.ndarray
    chance: np.ndarray

    def describe(self, split: str = "test") -> str:
        """The figures in one sentence, for a command's output."""
        from keytween.metrics_embedding import R_PRECISION_BATCH

        figures = lambda values: " / ".join(f"{value:.3f}" for value in values)  # noqa: E731
        batch = min(R_PRECISION_BATCH, self.clips)
        return (
            f"R-precision top-1/2/3 of {self.clips} {split} clips (batches of {batch}): own captions "
            f"{figures(self.own)}, shuffled captions {figures(self.shuffled)}, "
            f"chance {figures(self.chance)}"
        )


def retrieval_check(evaluator: Evaluator, items: Sequence[MotionItem], rng: int = 0) -> RetrievalCheck:
    """How well an evaluator matches clips (at its fps) with their first captions, in batches of 32 (fewer
    when there are fewer clips); shuffled captions should sit at chance."""
    from keytween.metrics_embedding import R_PRECISION_BATCH, R_PRECISION_TOP_K, r_precision

    items = [item for item in items if item.num_frames >= MIN_MOTION_FRAMES - 1]
    if len(items) < R_PRECISION_TOP_K:
        raise InputError(f"a retrieval check needs at least {R_PRECISION_TOP_K} clips, got {len(items)}")
    motions = evaluator.embed_rows([item_rows(item, evaluator.fps) for item in items])
    texts = evaluator.encode_texts(first_captions(items))
    batch = min(R_PRECISION_BATCH, len(items))
    shuffled = texts[np.random.default_rng(rng).permutation(len(texts))]
    chance = np.arange(1, R_PRECISION_TOP_K + 1) / batch
    return RetrievalCheck(
        len(items), r_precision(texts, motions, batch, rng=rng), r_precision(shuffled, motions, batch, rng=rng), chance
    )
