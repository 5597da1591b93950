"""A Gaussian smoothing along one axis: scipy.ndimage.gaussian_filter1d with mode "nearest", in numpy.

The same weights (truncated at 4 sigma) and the same arithmetic, term by term, as scipy's correlate1d for a
symmetric kernel (in float64), so results are bit-identical to it (tests/test_filters.py compares them);
written out because importing scipy.ndimage costs a third of a second of every command's start, for
the facing smoothing of each generation.
"""

from __future__ import annotations

import numpy as np

TRUNCATE = 4.0  # standard deviations the kernel reaches (scipy's default)


def gaussian_filter1d(values: np.ndarray, sigma: float, axis: int = 0) -> np.ndarray:
    """values smoothed along axis by a Gaussian of standard deviation sigma (samples); the edges extended by
    repeating the end values. Same dtype as values (a float type)."""
    values = np.asarray(values)
    if not np.issubdtype(values.dtype, np.floating):
        raise TypeError(f"gaussian_filter1d smooths floating-point values, got {values.dtype}")
    radius = int(TRUNCATE * float(sigma) + 0.5)
    offsets = np.arange(-radius, radius + 1)
    kernel = np.exp(-0.5 / (sigma * sigma) * offsets**2)
    weights = (kernel / kernel.sum())[::-1]
    lines = np.moveaxis(values, axis, -1).astype(np.float64)
    count = lines.shape[-1]
    padded = np.concatenate(
        [np.repeat(lines[..., :1], radius, -1), lines, np.repeat(lines[..., -1:], radius, -1)], axis=-1
    )
    smoothed = padded[..., radius : radius + count] * weights[radius]
    for step in range(radius, 0, -1):  # the farthest pair first, as scipy sums them
        before, after = (
            padded[..., radius - step : radius - step + count],
            padded[..., radius + step : radius + step + count],
        )
        smoothed += (before + after) * weights[radius - step]
    return np.moveaxis(smoothed, -1, axis).astype(values.dtype, copy=False)
