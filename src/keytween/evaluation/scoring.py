"""The metrics of one table row in one repeat, and their summary over repeats (mean ± 95% interval).

Kinematic metrics (keyframe errors, in the joints and in the BVH keytween writes of them, skating,
jitter, bone-length deviation, foot glide, peak joint speed) are means over the row's samples; the learned
ones come from the evaluator's embeddings of all the row's samples together: FID against the
embeddings of the whole test split (the same reference for every row, the Real row included, so Real
scores the sampling noise of `samples` clips), R-precision in batches of min(32, samples), MM-Dist,
Diversity (300 pairs, or every pair when there are fewer than 300 samples), SS Similarity (segments
between adjacent keyframes, against the same segments of the ground truth, pooled over all
segments of all samples) and, for edits, Source
Similarity (cosine of the edited motion's and the source's embeddings).

Beside ours, the field's variants (keytween.metrics_field, each named after its source) and the FID
floor: the FID of the repeat's own real clips against the same reference, i.e. what sample size alone
costs. Multimodality needs several motions per caption, so the runner makes them and passes their
embeddings to multimodality_of. Each column says in `paper` how its definition stands to the paper's table.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from keytween.errors import InputError
from keytween.evaluation.config import FIELD_MM_SAMPLES, FIELD_MM_TEXTS
from keytween.evaluation.protocols import Task
from keytween.limits import MAX_BONE_LENGTH
from keytween.metrics import (
    bone_length_deviation,
    foot_glide,
    jitter,
    keyframe_error,
    kpe,
    kre,
    peak_joint_speed,
    skating_ratio,
)
from keytween.metrics_embedding import (
    DIVERSITY_PAIRS,
    R_PRECISION_BATCH,
    diversity,
    fid,
    mm_dist,
    multimodality,
    r_precision,
)
from keytween.metrics_field import (
    GMD_PADDED_FRAMES,
    TRANSPOSE_JITTER_UNIT,
    jitter_root_fixed,
    keyframe_error_all_joints,
    kpe_with_pelvis,
    kre_xz,
    skating_ratio_gmd,
)

if TYPE_CHECKING:
    from keytween.evaluation.config import EvalConfig


@dataclass(frozen=True)
class Metric:
    """A column: key (CSV), label (tables), which way is better, decimals shown, and how its definition
    stands to the paper's (the tables' "vs the paper" row)."""

    key: str
    label: str
    better: str  # "lower", "higher" or "closer to Real"
    decimals: int = 3
    paper: str = "not in the paper"

    @property
    def arrow(self) -> str:
        """↓, ↑ or → (closer to the Real row)."""
        return {"lower": "↓", "higher": "↑"}.get(self.better, "→")


EVALUATOR = "evaluator differs"
METRICS: tuple[Metric, ...] = (
    Metric("keyframe_error_cm", "Keyframe Err (cm)", "lower", paper="= OmniControl (mask mean)"),
    Metric("keyframe_error_all_joints_cm", "Keyframe Err, 22 joints (cm)", "lower", paper="= CondMDI (all joints)"),
    Metric("bvh_keyframe_error_cm", "Keyframe Err in BVH (cm)", "lower"),
    Metric("kpe_cm", "KPE (cm)", "lower", paper="ours: pelvis left out"),
    Metric("kpe_with_pelvis_cm", "KPE with pelvis (cm)", "lower", paper="pelvis in (aligned MPJPE)"),
    Metric("kre_cm", "KRE (cm)", "lower", paper="ours: 3D"),
    Metric("kre_xz_cm", "KRE x–z (cm)", "lower", paper="= GMD, CondMDI (x–z)"),
    Metric("ss_similarity", "SS Sim", "higher", paper=EVALUATOR),
    Metric("source_similarity", "Source Sim", "higher", paper=EVALUATOR),
    Metric("r_precision_top1", "R-Prec@1", "higher", paper=EVALUATOR),
    Metric("r_precision_top2", "R-Prec@2", "higher", paper=EVALUATOR),
    Metric("r_precision_top3", "R-Prec@3", "higher", paper=EVALUATOR),
    Metric("mm_dist", "MM-Dist", "lower", paper=EVALUATOR),
    Metric("fid", "FID", "lower", paper=EVALUATOR),
    Metric("fid_floor", "FID floor (real vs real)", "lower", paper=EVALUATOR),
    Metric("diversity", "Diversity", "closer to Real", paper=EVALUATOR),
    Metric("multimodality", "MModality", "higher", paper=EVALUATOR),
    Metric("skating_ratio", "Skating", "lower", paper="ours: 0.25 s, own fps and length"),
    Metric("skating_gmd", "Skating (GMD code)", "lower", paper="= GMD code (20 fps, 196 frames)"),
    Metric("jitter", "Jitter (m/s³)", "lower", 2, paper="ours: world, m/s³ (paper: no unit)"),
    Metric("jitter_root_fixed", "Jitter root-fixed (10² m/s³)", "lower", 2, paper="= TransPose (10² m/s³)"),
    Metric("bone_deviation_cm", "Bone dev (cm)", "lower", 2),
    Metric("foot_glide", "Foot glide (cm/s)", "lower", 1),
    Metric("peak_speed", "Peak speed (m/s)", "lower", 2),
)
METRIC_BY_KEY = {metric.key: metric for metric in METRICS}
# Edits have no ground truth (CondMDI's all-joint error), no captions to rank (R-precision, MM-Dist) and one
# motion per source (diversity, multimodality).
GENERATION_METRICS: tuple[str, ...] = tuple(m.key for m in METRICS if m.key != "source_similarity")
EDIT_METRICS: tuple[str, ...] = ("keyframe_error_cm", "bvh_keyframe_error_cm", "kpe_cm", "kpe_with_pelvis_cm",
                                 "kre_cm", "kre_xz_cm", "source_similarity", "fid", "fid_floor", "skating_ratio",
                                 "skating_gmd", "jitter", "jitter_root_fixed", "bone_deviation_cm", "foot_glide",
                                 "peak_speed")  # fmt: skip


def r_precision_batch(samples: int) -> int:
    """The R-precision batch: 32 as in the field, or all the samples when there are fewer."""
    return min(R_PRECISION_BATCH, samples)


def diversity_pairs(samples: int) -> int | None:
    """300 random pairs as in the field, or None (every pair) when there are fewer than 300 samples."""
    return DIVERSITY_PAIRS if samples >= DIVERSITY_PAIRS else None


class EmbeddingCache:
    """An evaluator stand-in whose encode_motions remembers each clip it embedded, by content.

    SS Similarity compares every row's segments with the same ground-truth segments; through this
    cache (one per setting and repeat) they are embedded once instead of once per row. The evaluator
    embeds each clip independently of its batch, so the numbers are the same as without the cache.
    """

    def __init__(self, evaluator):
        self.evaluator = evaluator
        self._embeddings: dict[bytes, np.ndarray] = {}

    @property
    def fps(self) -> float:
        """The evaluator's frame rate."""
        return self.evaluator.fps

    def encode_texts(self, texts: Sequence[str]) -> np.ndarray:
        """The evaluator's text embeddings (N, D)."""
        return self.evaluator.encode_texts(texts)

    def encode_motions(self, motions: Sequence[np.ndarray], fps: float) -> np.ndarray:
        """The evaluator's embeddings (N, D) of clips (frames, 22, 3), each clip embedded at most once."""
        keys = []
        for motion in motions:
            array = np.ascontiguousarray(motion, dtype=np.float64)
            keys.append(hashlib.blake2b(array.tobytes() + repr((array.shape, float(fps))).encode()).digest())
        missing = {key: motion for key, motion in zip(keys, motions, strict=True) if key not in self._embeddings}
        if missing:
            embedded = self.evaluator.encode_motions(list(missing.values()), fps)
            self._embeddings.update(zip(missing, embedded, strict=True))
        return np.stack([self._embeddings[key] for key in keys])


@dataclass(frozen=True)
class Reference:
    """What every row of one setting in one repeat is scored against."""

    real_embeddings: np.ndarray  # (test clips, D): the FID reference, the whole test split
    text_embeddings: np.ndarray  # (samples, D): the samples' captions
    clip_embeddings: np.ndarray  # (samples, D): the samples' ground-truth (or source) clips
    rng_seed: int  # R-precision's batching, the same for every row of the repeat

    @property
    def fid_floor(self) -> float:
        """FID of the samples' own real clips against the reference: what the sample size alone scores."""
        return fid(self.real_embeddings, self.clip_embeddings)


def score(
    evaluator, motions: list[np.ndarray], tasks: list[Task], reference: Reference, edit: bool
) -> dict[str, float]:
    """One row's metrics for one repeat: motions[i] (frames, 22, 3) was made for tasks[i] (multimodality,
    which needs more motions, is the runner's: multimodality_of)."""
    from keytween.evaluator import ss_similarity

    fps = tasks[0].clip.fps
    keyframes = [task.keyframes for task in tasks]
    values = {
        "keyframe_error_cm": 100 * float(np.mean(keyframe_error(motions, keyframes))),
        "kpe_cm": 100 * float(np.mean(kpe(motions, keyframes))),
        "kpe_with_pelvis_cm": 100 * float(np.mean(kpe_with_pelvis(motions, keyframes))),
        "kre_cm": 100 * float(np.mean(kre(motions, keyframes))),
        "kre_xz_cm": 100 * float(np.mean(kre_xz(motions, keyframes))),
        "skating_ratio": float(np.mean(skating_ratio(motions, fps))),
        # GMD's batch is padded to 196 frames; a longer crop (max_frames > 196) pads to its own length.
        "skating_gmd": float(np.mean(skating_ratio_gmd(motions, max(GMD_PADDED_FRAMES, *map(len, motions))))),
        "jitter": float(np.mean(jitter(motions, fps))),
        "jitter_root_fixed": float(np.mean(jitter_root_fixed(motions, fps))) / TRANSPOSE_JITTER_UNIT,
        **_bvh_keyframe_error(motions, keyframes, fps),
        "bone_deviation_cm": 100 * float(np.mean(bone_length_deviation(motions))),
        "foot_glide": 100 * float(np.mean(foot_glide(motions, fps))),
        "peak_speed": float(np.mean(peak_joint_speed(motions, fps))),
    }
    embeddings = evaluator.encode_motions(motions, fps)
    values["fid"] = fid(reference.real_embeddings, embeddings)
    values["fid_floor"] = reference.fid_floor
    if edit:
        values["source_similarity"] = float(np.mean(np.sum(embeddings * reference.clip_embeddings, axis=1)))
        return values
    truths = [task.clip.joints for task in tasks]
    all_joints = keyframe_error_all_joints(motions, truths, keyframes)
    values["keyframe_error_all_joints_cm"] = 100 * float(np.mean(all_joints))
    values["ss_similarity"] = ss_similarity(evaluator, motions, truths, [task.keyframes.frames for task in tasks], fps)
    top = r_precision(
        reference.text_embeddings,
        embeddings,
        batch_size=r_precision_batch(len(motions)),
        top_k=3,
        rng=reference.rng_seed,
    )
    values |= {f"r_precision_top{k + 1}": float(top[k]) for k in range(3)}
    values["mm_dist"] = mm_dist(reference.text_embeddings, embeddings)
    values["diversity"] = diversity(embeddings, pairs=diversity_pairs(len(motions)), rng=reference.rng_seed)
    return values


def multimodality_of(evaluator, motions: list[list[np.ndarray]], fps: float, reference: Reference) -> float:
    """MDM's multimodality of motions[caption][sample] (frames, 22, 3), all made for one caption and its
    keyframes per list: 10 random pairs per caption, on the evaluator's embeddings."""
    embedded = np.stack([evaluator.encode_motions(group, fps) for group in motions])
    return multimodality(embedded, rng=reference.rng_seed)


def _as_written(motions: list[np.ndarray], fps: float) -> list[np.ndarray | None]:
    """The joints each motion's BVH file holds as keytween writes it: the motion on a rigid skeleton of
    its own median bone lengths (Motion.skeletal; a skeletal motion is that already); None for a motion
    no skeleton fits (a bone over MAX_BONE_LENGTH: linear interpolation of a wrist keyed far from its
    unkeyed elbow, a raw sample gone wrong), which has no BVH."""
    from keytween.motion import Motion

    written = []
    for joints in motions:
        try:
            written.append(Motion(joints, fps).skeletal().joints.astype(np.float64))
        except InputError:
            written.append(None)
    return written


# The key of score()'s count of motions with no BVH: a count the runner keeps per row, not a column.
UNWRITABLE = "unwritable"


def _bvh_keyframe_error(motions: list[np.ndarray], keyframes: list, fps: float) -> dict[str, float]:
    """The mean keyframe error (cm) of the motions' BVH files, over the motions that can be written
    (NaN if none can), and how many cannot (UNWRITABLE): a run does not stop at one such motion."""
    written = _as_written(motions, fps)
    kept = [(joints, keys) for joints, keys in zip(written, keyframes, strict=True) if joints is not None]
    error = 100 * float(np.mean(keyframe_error([j for j, _ in kept], [k for _, k in kept]))) if kept else math.nan
    return {"bvh_keyframe_error_cm": error, UNWRITABLE: float(len(motions) - len(kept))}


# ------------------------------------------------------------------------------------------ summary
@dataclass(frozen=True)
class Summary:
    """A metric over repeats: the mean, the half-width of its 95% t-interval (None with one repeat)."""

    mean: float
    ci95: float | None
    values: tuple[float, ...]


def summarize(values: list[float] | tuple[float, ...]) -> Summary:
    """Mean ± t(0.975, R-1) · s / sqrt(R) over R repeats."""
    from scipy.stats import t

    array = np.asarray(values, dtype=np.float64)
    if len(array) < 2:
        return Summary(float(array.mean()), None, tuple(float(v) for v in array))
    half = float(t.ppf(0.975, len(array) - 1) * array.std(ddof=1) / math.sqrt(len(array)))
    return Summary(float(array.mean()), half, tuple(float(v) for v in array))


def unwritable_notes(tables, motions: int) -> list[str]:
    """A note for each table row (tables: runner.TableResult) some of whose `motions` (over all repeats)
    no rigid skeleton fits: their count is the row's `unwritable` (from _bvh_keyframe_error)."""
    notes = []
    for table in tables:
        for row in table.rows:
            count = row.unwritable
            if count:
                notes.append(
                    f"{table.setting.title}, {row.label}: {count} of {motions} motions give a bone over "
                    f"{MAX_BONE_LENGTH:g} m, which no rigid skeleton fits, so they have no BVH; its Keyframe "
                    "Err in BVH is over the others"
                )
    return notes


def method_notes(config: EvalConfig, reference_clips: int, mm_tables: str) -> list[str]:
    """The notes under a run's tables that its sizes call for: the FID reference and floor, R-precision's
    batches, multimodality's captions (in the tables named mm_tables), diversity's pairs, one repeat."""
    notes = [
        f"FID is measured against all {reference_clips} eligible test clips (the same reference for every "
        f"row). The FID floor column is the FID of the repeat's own {config.samples} real clips against that "
        "reference: what the sample size alone scores; read each FID against it"
    ]
    if config.samples % R_PRECISION_BATCH and config.samples > R_PRECISION_BATCH:
        used = config.samples // R_PRECISION_BATCH * R_PRECISION_BATCH
        notes.append(
            f"R-precision over {used // R_PRECISION_BATCH} batches of {R_PRECISION_BATCH} ({used} of the "
            f"{config.samples} clips; as T2M's loader, the last incomplete batch is left out)"
        )
    if config.mm_texts:
        captions = f"{config.mm_texts} caption{'s' if config.mm_texts > 1 else ''}"
        notes.append(
            f"MModality: {captions} per repeat, {config.mm_samples} motions each, 10 random pairs per "
            f"caption (MDM; the field uses {FIELD_MM_TEXTS} captions of {FIELD_MM_SAMPLES}), in the "
            f"{mm_tables} tables; — for Real, which has one motion per caption"
        )
    else:
        notes.append("MModality not measured (--mm-texts 0)")
    batch = r_precision_batch(config.samples)
    if batch < R_PRECISION_BATCH:
        notes.append(
            f"R-precision in one batch of {batch} samples (fewer than {R_PRECISION_BATCH}), so chance is "
            f"k/{batch}, not k/{R_PRECISION_BATCH}: not comparable with tables in batches of 32"
        )
    if diversity_pairs(config.samples) is None:
        notes.append(
            f"Diversity averages every pair of the {config.samples} samples (fewer than 300 for the field's "
            "300 random pairs)"
        )
    if config.repeats == 1:
        notes.append("one repeat: no confidence interval (n/a)")
    return notes
