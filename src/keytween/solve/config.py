"""The settings of the skeleton solve (typed, saved in reports)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from keytween.errors import InputError

# Seconds: in generated motions, root keyframes up to this far apart are joined by a smooth curve through
# them; the network's own path counts more over longer gaps, fully from twice this (solve.route).
GENERATION_ROUTE_GAP = 3.0


@dataclass(frozen=True)
class SolveConfig:
    """Settings of the skeleton solve (saved in reports)."""

    smoothing: float = 16.0  # Whittaker weight on third differences (the network's frame-to-frame noise); 0: none
    max_jerk: float = math.inf  # m/s^3 per coordinate: third differences beyond it are smoothed away; inf: none
    falloff: float = 0.5  # seconds around a keyframe over which the body reaches it
    contacts: bool = True  # plant feet while in contact
    contact_height: float = 0.05  # m above the floor (toes; ankles: plus their rest height over the toes)
    contact_speed: float = 1.5  # m/s: faster feet are not planted (the network's stance feet glide at 0.4-1.5)
    blend: float = 0.25  # seconds over which a plant blends in and out
    floor: float = 0.0  # height of the floor (m)
    reach_iterations: int = 30  # damped Gauss-Newton iterations per keyframe frame
    # Seconds: root keyframes this close are joined by a smooth curve (solve.route); 0 keeps the motion's
    # own path between them (cleanup, edits). Generation uses GENERATION_ROUTE_GAP.
    route_gap: float = 0.0
    # Re-time each foot's swing between plants (solve.swing). Generation only: a network's feet land late
    # and drag; a motion being edited or cleaned keeps its own steps.
    swing: bool = False
    # Plant a toe that stays on the floor however fast it moves (contacts._slides). Generation only: a
    # network's running foot skates along the floor; a motion being edited or cleaned keeps its timing.
    slides: bool = False
    # Lower the pelvis where a planted foot lies beyond its leg's reach (solve.plant). Off in cleanup: a
    # captured body's legs are its own, and holding a real stance foot's heel down through its roll
    # lowered a real walk by 5 cm on average (its peak acceleration 45 -> 118 m/s^2).
    pelvis_drop: bool = True
    # Lower a planted foot that hovers over the floor through a whole contact onto it (solve.plant).
    # Generation only: a network's body fitted to other bones, or led up to a keyed pelvis, stands its
    # feet in the air; a motion being edited or cleaned keeps its feet's heights (a capture's floor may
    # lie a little off y = 0).
    ground: bool = False
    # Meet implausible keys (keytween.plausibility) where a grounded body at human speed meets them, the
    # lower-ranked of two conflicting keys missed (keytween.solve.plausible). Off by default, in generation
    # too: moving some keys of a partial key set can leave the others a set no skeleton meets, so a
    # plausible key is then missed (tests/test_pipeline.py's exactness property finds such sets); off, every
    # key is met as closely as the bones allow and each implausible one is warned about.
    plausible_keys: bool = False

    @classmethod
    def for_generation(cls, **changes) -> SolveConfig:
        """The settings generation solves with: these defaults, the route, the re-timed swings, the
        skating toes planted and hovering feet grounded."""
        settings = {"route_gap": GENERATION_ROUTE_GAP, "swing": True, "slides": True, "ground": True}
        return cls(**{**settings, **changes})

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if isinstance(value, bool) or (name == "max_jerk" and value == math.inf):
                continue
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise InputError(f"solve setting {name} must be a finite number, got {value!r}")
            if name != "floor" and value < 0:
                raise InputError(f"solve setting {name} must be >= 0, got {value!r}")
            # Far past any use (Whittaker weights of 1e308 overflow the banded solve to inf and NaN).
            bound = {"smoothing": 1e6, "floor": 1e4}.get(name, 1e9)
            if abs(value) > bound:
                raise InputError(f"solve setting {name} must be at most {bound:g} in size, got {value!r}")
