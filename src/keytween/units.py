"""Length units of motion files (metres per unit) and the names of the BVH joint presets: what the
command line and the studio offer for BVH input, apart from keytween.bvh so that `keytween --help`
need not import torch."""

from __future__ import annotations

import math

from keytween.errors import InputError

# The names keytween.bvh.PRESETS knows (tests/test_bvh.py checks that they agree).
BVH_PRESETS = ("cmu", "lafan1", "mixamo", "keytween", "bandai")
# Metres per unit of the length units BVH files are written in.
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}


def scale_of(units: str | None, what: str = "--bvh-scale") -> float | None:
    """Metres per file unit of a unit name or number (what: the option's name in the error)."""
    if units is None:
        return None
    if units in UNITS:
        return UNITS[units]
    try:
        scale = float(units)
    except ValueError:
        raise InputError(f"{what}: {units[:40]!r} is not one of {', '.join(UNITS)} or a number") from None
    if not (math.isfinite(scale) and 0 < scale <= 1000):
        raise InputError(f"{what}: metres per unit must be a positive number up to 1000, got {units[:40]}")
    return scale
