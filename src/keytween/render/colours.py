"""The colours a frame is drawn in: RGB, or the MP4's own Y'CbCr, so that the encoder has nothing to convert.

Agg blends a stroke into the frame as a weighted mean of colours (antialiasing, alpha), and Y'CbCr is an
affine function of R'G'B' (BT.709, limited range), so drawing every colour already converted gives the
converted frame up to rounding. A converted pixel's four bytes hold Cr, Cb, Y' and alpha (ffmpeg's
`vuya` order); keytween.render.encode cuts them into the planes x264 takes. Converting each frame's RGB
took the encoder's process more CPU than encoding it.
"""

from __future__ import annotations

import numpy as np

Colour = tuple[float, float, float, float]

# BT.709 luma weights; limited range: Y' in 16..235, Cb and Cr in 16..240 (of 255).
KR, KB = 0.2126, 0.0722
_LUMA = np.array([KR, 1 - KR - KB, KB])
_ROWS = np.array(
    [
        [0.5, -0.5 * (1 - KR - KB) / (1 - KR), -0.5 * KB / (1 - KR)],  # Cr
        [-0.5 * KR / (1 - KB), -0.5 * (1 - KR - KB) / (1 - KB), 0.5],  # Cb
        _LUMA,  # Y'
    ]
)
_SCALE = np.array([224.0, 224.0, 219.0]) / 255.0
_OFFSET = np.array([128.0, 128.0, 16.0]) / 255.0
# What the converted frames hold, in ffmpeg's words, for its input and output options.
FFMPEG_COLOUR_TAGS = ["-colorspace", "bt709", "-color_primaries", "bt709", "-color_trc", "bt709", "-color_range", "tv"]


def rgb_to_vuya(colour: Colour) -> Colour:
    """An RGBA colour (0..1) as the (Cr, Cb, Y', alpha) a converted frame holds, in the same place."""
    converted = _OFFSET + _SCALE * (_ROWS @ np.asarray(colour[:3], dtype=np.float64))
    return (float(converted[0]), float(converted[1]), float(converted[2]), float(colour[3]))


# Rows of an image converted at a time: an 8K frame's pixels in float64 at once are 760 MB an array.
_BAND_ROWS = 256


def image_to_vuya(image: np.ndarray) -> np.ndarray:
    """An RGBA image (H, W, 4) uint8 converted pixel by pixel (alpha kept), _BAND_ROWS rows at a time."""
    out = image.copy()
    for start in range(0, len(image), _BAND_ROWS):
        rgb = image[start : start + _BAND_ROWS, :, :3].astype(np.float64) / 255.0
        converted = 255.0 * (_OFFSET + _SCALE * (rgb @ _ROWS.T))
        out[start : start + _BAND_ROWS, :, :3] = np.clip(np.rint(converted), 0, 255).astype(np.uint8)
    return out


def vuya_to_rgb(image: np.ndarray) -> np.ndarray:
    """A converted image (H, W, 4) back to RGB (H, W, 3) uint8: what a player shows (chroma not subsampled)."""
    converted = (image[..., :3].astype(np.float64) / 255.0 - _OFFSET) / _SCALE
    rgb = converted @ np.linalg.inv(_ROWS).T
    return np.clip(np.rint(255.0 * rgb), 0, 255).astype(np.uint8)
