"""The settings of the skeleton solve (typed, saved in reports), its presets and the stage list they make.

SolveConfig is the flat form callers pass and reports save; SolveConfig.plan() turns it into the stage list
(keytween.solve.stages: keys, smooth, route, reach, plant, check), each stage with its own typed config whose
remaining fields (the stage's tuning constants) keep their defaults. Generation and cleanup are two presets
(PRESETS) of that one list: the same stages, generation's settings for a network's output."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from keytween.errors import InputError

# Seconds: in generated motions, root keyframes up to this far apart are joined by a smooth curve through
# them; the network's own path counts more over longer gaps, fully from twice this (solve.route).
GENERATION_ROUTE_GAP = 3.0

# The presets by name: the SolveConfig fields each changes from the defaults. Cleanup (and edits) keep a
# motion's own path, steps and foot heights; generation joins close root keys by a curve, re-times the
# network's swings, plants (or lifts) its skating toes, grounds its hovering feet and moves implausible keys
# where a grounded body meets them.
PRESETS: dict[str, dict[str, object]] = {
    "generation": {
        "route_gap": GENERATION_ROUTE_GAP,
        "swing": True,
        "slides": True,
        "ground": True,
        "plausible_keys": True,
    },
    "cleanup": {},
}


@dataclass(frozen=True)
class SolveConfig:
    """Settings of the skeleton solve (saved in reports); each field goes to the stage named after it."""

    smoothing: float = 16.0  # smooth, route: Whittaker weight on third differences (the network's noise); 0: none
    max_jerk: float = math.inf  # smooth: m/s^3 per coordinate: third differences beyond it are smoothed away
    falloff: float = 0.5  # reach, plant: seconds around a keyframe over which the body reaches it
    contacts: bool = True  # plant: plant feet while in contact
    contact_height: float = 0.05  # plant: m above the floor (toes; ankles: plus their rest height over the toes)
    contact_speed: float = 1.5  # plant: m/s: faster feet are not planted (a network's stance feet glide at 0.4-1.5)
    blend: float = 0.25  # plant: seconds over which a plant blends in and out
    floor: float = 0.0  # plant: height of the floor (m)
    reach_iterations: int = 30  # reach: damped Gauss-Newton iterations per keyframe frame
    # route: seconds: root keyframes this close are joined by a smooth curve; 0 keeps the motion's own path
    # between them (cleanup, edits). Generation uses GENERATION_ROUTE_GAP.
    route_gap: float = 0.0
    swing: bool = False  # plant: re-time each foot's swing between plants (generation; PlantConfig.swing)
    slides: bool = False  # plant: plant (or, off its plants, lift) a toe skating along the floor (generation)
    pelvis_drop: bool = True  # plant: lower the pelvis to a plant beyond a leg's reach (PlantConfig.pelvis_drop)
    ground: bool = False  # plant: lower a foot hovering through a contact onto the floor (generation)
    # keys: meet implausible keys (keytween.plausibility) where a grounded body at human speed meets them, the
    # lower-ranked of two conflicting keys missed, the same in every sample, every other key exact
    # (keytween.solve.plausible). Generation: a network's motion is made to the keys. Off (edits, cleanup: a
    # user's own motion), every key is met as closely as the bones allow and each implausible one is warned
    # about.
    plausible_keys: bool = False

    @classmethod
    def preset(cls, name: str, **changes) -> SolveConfig:
        """The settings of the preset called name (PRESETS: generation, cleanup), with changes."""
        if name not in PRESETS:
            raise InputError(f"no solve preset {name!r}; the presets are {', '.join(PRESETS)}")
        return cls(**{**PRESETS[name], **changes})

    @classmethod
    def for_generation(cls, **changes) -> SolveConfig:
        """The settings generation solves with (the generation preset): the route, the re-timed swings, the
        skating toes planted and hovering feet grounded."""
        return cls.preset("generation", **changes)

    def plan(self):
        """The stage list (keytween.solve.stages.StagePlan) these settings run: keys (with plausible_keys),
        smooth, route, reach, plant, check."""
        from keytween.solve.check import CheckConfig  # lazy: the stage modules read SolveConfig
        from keytween.solve.plant import PlantConfig  # lazy: the stage modules read SolveConfig
        from keytween.solve.plausible import KeysConfig  # lazy: the stage modules read SolveConfig
        from keytween.solve.reach import ReachConfig  # lazy: the stage modules read SolveConfig
        from keytween.solve.route import RouteConfig  # lazy: the stage modules read SolveConfig
        from keytween.solve.smoothing import SmoothConfig  # lazy: the stage modules read SolveConfig
        from keytween.solve.stages import Stage  # lazy: the stage modules read SolveConfig

        plant = PlantConfig(
            contacts=self.contacts,
            contact_height=self.contact_height,
            contact_speed=self.contact_speed,
            blend=self.blend,
            floor=self.floor,
            falloff=self.falloff,
            swing=self.swing,
            slides=self.slides,
            pelvis_drop=self.pelvis_drop,
            ground=self.ground,
        )
        return (
            *((Stage("keys", KeysConfig()),) if self.plausible_keys else ()),
            Stage("smooth", SmoothConfig(smoothing=self.smoothing, max_jerk=self.max_jerk)),
            Stage("route", RouteConfig(route_gap=self.route_gap, smoothing=self.smoothing)),
            Stage("reach", ReachConfig(falloff=self.falloff, iterations=self.reach_iterations)),
            Stage("plant", plant),
            Stage("check", CheckConfig()),
        )

    def stage(self, name: str):
        """The config of the stage called name in plan()."""
        for stage in self.plan():
            if stage.name == name:
                return stage.config
        raise ValueError(f"these settings run no {name} stage")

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
