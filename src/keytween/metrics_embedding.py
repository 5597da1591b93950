"""The benchmark's metrics of evaluator embeddings (docs/evaluation.md, "Metrics (columns)"): diversity,
multimodality, FID, R-precision and MM-Dist.

What the field does, and where we differ:
- Diversity / multimodality: MDM's calculate_diversity / calculate_multimodality (300 / 10 random
  pairs drawn without replacement for each side).
- FID, R-precision, MM-Dist: T2M's calculate_frechet_distance, calculate_R_precision and matching
  score, on embeddings of a learned evaluator (keytween.evaluator). R-precision follows T2M's code:
  each text ranks the motions of its batch of 32 (the paper's prose describes motions ranking texts);
  ties count in the text's favour, where T2M's argsort breaks them arbitrarily. MM-Dist averages over
  every pair, where T2M's loader drops the last incomplete batch.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from keytween.errors import InputError
from keytween.metrics import _to_numpy

DIVERSITY_PAIRS = 300
MULTIMODALITY_PAIRS = 10
# T2M's R-precision: batches of 32 text-motion pairs, top-1, 2 and 3.
R_PRECISION_BATCH = 32
R_PRECISION_TOP_K = 3


# --------------------------------------------------------------------------- diversity, multimodality
def _embeddings(embeddings: Any, ndim: int, layout: str, name: str = "embeddings") -> np.ndarray:
    array = _to_numpy(embeddings, name)
    if array.ndim != ndim or 0 in array.shape:
        raise InputError(f"{name} must have shape {layout} with no empty axis, got {array.shape}")
    if not np.isfinite(array).all():
        raise InputError(f"{name} contain NaN or infinite values")
    return array


def _check_pairs(pairs: Any, available: int, what: str) -> int:
    if isinstance(pairs, bool) or not isinstance(pairs, int | np.integer) or pairs < 1:
        raise InputError(f"pairs must be a positive whole number, got {pairs!r}")
    if pairs > available:
        raise InputError(f"{pairs} pairs need at least {pairs} {what}, got {available}; pass fewer pairs")
    return int(pairs)


def diversity(embeddings: Any, pairs: int | None = DIVERSITY_PAIRS, rng: np.random.Generator | int | None = 0) -> float:
    """Diversity: mean distance between random pairs of embeddings (N, D), as MDM (300 pairs).

    Each side of the pairs is drawn from the N rows without replacement (so N >= pairs), with rng (a
    Generator or a seed; the default seed 0 makes the value reproducible). pairs=None averages over
    all N(N-1)/2 distinct pairs instead, which is exact and needs no rng.
    """
    array = _embeddings(embeddings, 2, "(samples, dims)")
    if pairs is None:
        if len(array) < 2:
            raise InputError(f"diversity needs at least 2 embeddings, got {len(array)}")
        first, second = np.triu_indices(len(array), k=1)
    else:
        count = _check_pairs(pairs, len(array), "embeddings")
        generator = np.random.default_rng(rng)
        first = generator.choice(len(array), count, replace=False)
        second = generator.choice(len(array), count, replace=False)
    return float(np.linalg.norm(array[first] - array[second], axis=-1).mean())


def multimodality(
    embeddings: Any, pairs: int = MULTIMODALITY_PAIRS, rng: np.random.Generator | int | None = 0
) -> float:
    """MultiModality: mean distance between random pairs of motions generated for one text, as MDM (10 pairs).

    embeddings has shape (texts, samples_per_text, D); the same random pairs of sample indices (each
    side drawn without replacement) are used for every text, and the mean is over texts and pairs.
    """
    array = _embeddings(embeddings, 3, "(texts, samples_per_text, dims)")
    count = _check_pairs(pairs, array.shape[1], "samples per text")
    generator = np.random.default_rng(rng)
    first = generator.choice(array.shape[1], count, replace=False)
    second = generator.choice(array.shape[1], count, replace=False)
    return float(np.linalg.norm(array[:, first] - array[:, second], axis=-1).mean())


# ------------------------------------------------------------------- FID, R-precision, MM-Dist
def _paired(text_embeddings: Any, motion_embeddings: Any) -> tuple[np.ndarray, np.ndarray]:
    texts = _embeddings(text_embeddings, 2, "(pairs, dims)", "text_embeddings")
    motions = _embeddings(motion_embeddings, 2, "(pairs, dims)", "motion_embeddings")
    if texts.shape != motions.shape:
        raise InputError(
            f"text_embeddings {texts.shape} and motion_embeddings {motions.shape} must pair row by row (the same shape)"
        )
    return texts, motions


def _check_count(value: Any, name: str, maximum: int, limit: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise InputError(f"{name} must be a positive whole number, got {value!r}")
    if value > maximum:
        raise InputError(f"{name} is {value}, more than {limit} ({maximum})")
    return int(value)


def fid(real: Any, generated: Any) -> float:
    """FID: Fréchet distance between Gaussians fitted to two embedding sets (N, D) and (M, D), as T2M.

    |mu_r - mu_g|^2 + tr(S_r + S_g - 2 (S_r S_g)^(1/2)), with unbiased covariances. Each set needs at
    least two rows, and more rows than dimensions for a full-rank covariance (with fewer the value is
    still finite but biased upwards, as everywhere in the field).
    """
    from scipy.linalg import sqrtm

    real = _embeddings(real, 2, "(samples, dims)", "real")
    generated = _embeddings(generated, 2, "(samples, dims)", "generated")
    if real.shape[1] != generated.shape[1]:
        raise InputError(f"real and generated embeddings have {real.shape[1]} and {generated.shape[1]} dims")
    if len(real) < 2 or len(generated) < 2:
        raise InputError(f"fid needs at least 2 embeddings per set, got {len(real)} and {len(generated)}")
    shift = real.mean(0) - generated.mean(0)
    cov_real = np.atleast_2d(np.cov(real, rowvar=False))
    cov_generated = np.atleast_2d(np.cov(generated, rowvar=False))
    product_root = sqrtm(cov_real @ cov_generated)
    if not np.isfinite(product_root).all():
        # A singular product has no stable root: T2M's fix, a tiny ridge on both covariances.
        ridge = np.eye(len(cov_real)) * 1e-6
        product_root = sqrtm((cov_real + ridge) @ (cov_generated + ridge))
    # The root of a product of two PSD matrices has real eigenvalues: any imaginary part is round-off.
    trace_root = float(np.trace(product_root).real)
    return float(shift @ shift + np.trace(cov_real) + np.trace(cov_generated) - 2.0 * trace_root)


def r_precision(
    text_embeddings: Any,
    motion_embeddings: Any,
    batch_size: int = R_PRECISION_BATCH,
    top_k: int = R_PRECISION_TOP_K,
    rng: np.random.Generator | int | None = 0,
) -> np.ndarray:
    """R-precision top-1..top_k, shape (top_k,): how often a text's own motion is among its k nearest.

    Row i of text_embeddings (N, D) describes row i of motion_embeddings (N, D). As T2M, the pairs are
    shuffled with rng (a Generator or a seed) and cut into batches of batch_size (the last incomplete
    batch is dropped, so N >= batch_size); in each batch every text ranks the batch's motions by
    Euclidean distance. Chance level is k / batch_size.
    """
    rank = retrieval_ranks(text_embeddings, motion_embeddings, batch_size, rng)
    return hit_rates(rank, _check_count(top_k, "top_k", batch_size, "batch_size"))


def hit_rates(ranks: np.ndarray, top_k: int = R_PRECISION_TOP_K) -> np.ndarray:
    """Top-1..top_k hit rates, shape (top_k,), of retrieval_ranks (the dropped pairs, rank -1, left out)."""
    kept = np.asarray(ranks)[np.asarray(ranks) >= 0]
    return (kept[:, None] < np.arange(1, top_k + 1)).mean(axis=0)


def retrieval_ranks(
    text_embeddings: Any,
    motion_embeddings: Any,
    batch_size: int = R_PRECISION_BATCH,
    rng: np.random.Generator | int | None = 0,
) -> np.ndarray:
    """Each pair's rank (N,) in r_precision's batches: how many of its batch's motions lie strictly nearer
    its text than its own motion (0 = the nearest); -1 for the pairs of the dropped last batch. The same
    pairs, seed and batch size give the same batches for any motions, so two models' ranks over one set of
    captions pair up clip by clip."""
    texts, motions = _paired(text_embeddings, motion_embeddings)
    batch_size = _check_count(batch_size, "batch_size", len(texts), "the number of pairs")
    order = np.random.default_rng(rng).permutation(len(texts))
    rank = np.full(len(texts), -1)
    for start in range(0, len(texts) // batch_size * batch_size, batch_size):
        index = order[start : start + batch_size]
        distances = np.linalg.norm(texts[index, None, :] - motions[None, index, :], axis=-1)
        # The own motion's rank (0 = nearest): the motions strictly nearer than it.
        rank[index] = (distances < np.diag(distances)[:, None]).sum(axis=1)
    return rank


def mm_dist(text_embeddings: Any, motion_embeddings: Any) -> float:
    """MM-Dist (T2M's matching score): mean Euclidean distance between paired rows of (N, D) embeddings."""
    texts, motions = _paired(text_embeddings, motion_embeddings)
    return float(np.linalg.norm(texts - motions, axis=-1).mean())
