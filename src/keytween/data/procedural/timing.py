"""Timing curves: smoothstep, eased ramps, splines through keyed values, times snapped to frames."""

from __future__ import annotations

import numpy as np

from keytween.data.procedural.body import FPS


# ------------------------------------------------------------------------------------- timing curves
def smoothstep(u: np.ndarray) -> np.ndarray:
    """3u^2 - 2u^3 on [0, 1], clipped: an ease-in, ease-out ramp."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def ease(t: np.ndarray, start: float, end: float) -> np.ndarray:
    """0 before start, 1 after end, a smoothstep in between."""
    return smoothstep((t - start) / max(end - start, 1e-9))


def spline(t: np.ndarray, keys: np.ndarray, values: np.ndarray, slopes: np.ndarray | None = None) -> np.ndarray:
    """A C1 cubic through (keys, values), sampled at times t; values (K, ...) give (len(t), ...).

    Slopes are the harmonic mean of the neighbouring chords (zero at extrema and at both ends), so the
    curve never overshoots a key and holds (equal successive values) stay still; where `slopes` is given
    and not NaN it overrides them (ballistic phases state their take-off and landing speeds).
    """
    keys = np.asarray(keys, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    shape = (-1,) + (1,) * (values.ndim - 1)
    widths = np.maximum(np.diff(keys), 1e-9)  # equal keys make a jump, not a division by zero
    chords = np.diff(values, axis=0) / widths.reshape(shape)
    tangents = np.zeros_like(values)
    if len(keys) > 2:
        a, b = chords[:-1], chords[1:]
        same_sign = a * b > 0
        tangents[1:-1] = np.where(same_sign, 2.0 * a * b / np.where(same_sign, a + b, 1.0), 0.0)
    if slopes is not None:
        slopes = np.broadcast_to(np.asarray(slopes, dtype=np.float64), values.shape)
        tangents = np.where(np.isnan(slopes), tangents, slopes)
    index = np.clip(np.searchsorted(keys, t, side="right") - 1, 0, len(keys) - 2)
    width = widths[index].reshape(shape)
    u = np.clip((t - keys[index]) / widths[index], 0.0, 1.0).reshape(shape)
    u2, u3 = u * u, u * u * u
    return (
        (2 * u3 - 3 * u2 + 1) * values[index]
        + (u3 - 2 * u2 + u) * width * tangents[index]
        + (-2 * u3 + 3 * u2) * values[index + 1]
        + (u3 - u2) * width * tangents[index + 1]
    )


def snap(seconds: float, fps: float = FPS) -> float:
    """A time moved onto the frame grid (take-offs and landings happen on a frame)."""
    return round(seconds * fps) / fps
