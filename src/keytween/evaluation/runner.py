"""Run the protocols: every method row on the same clips, keyframes and seeds; score each repeat."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from keytween.data import MotionItem
from keytween.errors import InputError
from keytween.evaluation.methods import (
    EDIT_METHOD_KEYS,
    METHOD_KEYS,
    SOURCE_LABEL,
    Method,
    linear_interpolation,
    method,
)
from keytween.evaluation.protocols import (
    MAX_FRAMES,
    PROTOCOLS,
    SPARSITY_LEVELS,
    Clip,
    Setting,
    Task,
    draw_clips,
    draw_keyframes,
    eligible_clips,
    repeat_generator,
    setting_generator,
    settings_for,
)
from keytween.evaluation.scoring import (
    EDIT_METRICS,
    GENERATION_METRICS,
    EmbeddingCache,
    Reference,
    Summary,
    diversity_pairs,
    r_precision_batch,
    score,
    summarize,
)
from keytween.metrics import R_PRECISION_BATCH, R_PRECISION_TOP_K
from keytween.motion import Motion

logger = logging.getLogger(__name__)
Progress = Callable[[int, int], None]
# Fewer samples make top-3 R-precision meaningless (a batch of 3 always ranks its own motion in the top 3).
MIN_SAMPLES = R_PRECISION_TOP_K + 1


@dataclass(frozen=True)
class EvalConfig:
    """What to run. Samples are test clips per repeat (R-precision batches of 32 need fewer than 32 or a
    multiple of 32); every repeat draws new clips, keyframes and seeds from (seed, repeat)."""

    protocols: tuple[str, ...] = PROTOCOLS
    samples: int = 32
    repeats: int = 3
    seed: int = 0
    steps: int = 50
    guidance_scale: float = 2.5
    edit_guidance_scale: float = 1.0
    refine_fraction: float = 0.2
    fixed_point_iters: int = 3
    max_frames: int = MAX_FRAMES
    sparsity_levels: tuple[int, ...] = SPARSITY_LEVELS
    methods: tuple[str, ...] = METHOD_KEYS

    def __post_init__(self) -> None:
        whole = lambda value: isinstance(value, int | np.integer) and not isinstance(value, bool)  # noqa: E731
        if not self.protocols or any(p not in PROTOCOLS for p in self.protocols):
            raise InputError(f"protocols must be some of {', '.join(PROTOCOLS)}, got {self.protocols}")
        if not whole(self.samples) or self.samples < MIN_SAMPLES:
            raise InputError(f"--samples must be a whole number >= {MIN_SAMPLES}, got {self.samples}")
        if self.samples > R_PRECISION_BATCH and self.samples % R_PRECISION_BATCH:
            batch = R_PRECISION_BATCH
            raise InputError(f"--samples {self.samples}: R-precision uses batches of {batch}, so give a multiple "
                             f"of {batch} (or fewer than {batch}: one batch)")  # fmt: skip
        if not whole(self.repeats) or self.repeats < 1:
            raise InputError(f"--repeats must be a whole number >= 1, got {self.repeats}")
        if not whole(self.steps) or self.steps < 1:
            raise InputError(f"--steps must be a whole number >= 1, got {self.steps}")
        if not whole(self.max_frames) or self.max_frames < 40:
            raise InputError(f"max_frames must be a whole number >= 40, got {self.max_frames}")
        if any(not whole(k) or k < 0 for k in self.sparsity_levels) or not self.sparsity_levels:
            raise InputError(f"sparsity levels must be whole numbers >= 0, got {self.sparsity_levels}")
        if not self.methods:
            raise InputError("give at least one method row")
        for key in self.methods:
            method(key)


@dataclass
class RowResult:
    """One table row: the method and each metric's value in each repeat."""

    method: Method
    label: str
    values: dict[str, list[float]] = field(default_factory=dict)
    seconds: float = 0.0  # time spent making its motions, over all repeats

    def summary(self, key: str) -> Summary:
        """The metric's mean ± 95% interval over repeats."""
        return summarize(self.values[key])


@dataclass
class TableResult:
    """One setting's table: its rows, in METHODS order, and its metric columns."""

    setting: Setting
    metrics: tuple[str, ...]
    rows: list[RowResult]


@dataclass
class Examples:
    """Material for the figures, from the first sample of the first repeat of the first generation setting."""

    setting: Setting | None = None
    clip_name: str = ""
    fps: float = 20.0
    joints: dict[str, np.ndarray] = field(default_factory=dict)  # method key -> (frames, 22, 3)
    keyframe_frames: np.ndarray | None = None
    trajectory_method: str | None = None
    trajectory: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # before, after, weights (frames, 3)
    root_keyframes: np.ndarray | None = None


@dataclass
class EvalResults:
    """Everything a run measured."""

    config: EvalConfig
    tables: list[TableResult]
    notes: list[str]
    clips: list[list[str]]  # per repeat, the test clips used
    reference_clips: int
    examples: Examples
    seconds: float

    def config_dict(self) -> dict:
        """The config as plain JSON values."""
        return {key: list(value) if isinstance(value, tuple) else value for key, value in asdict(self.config).items()}


def _rows(config: EvalConfig, setting: Setting, generators: dict) -> tuple[list[Method], list[str]]:
    """The rows this setting runs, and a note for each selected row left out."""
    keys = [key for key in config.methods if not setting.is_edit or key in EDIT_METHOD_KEYS]
    rows, notes = [], []
    for key in keys:
        row = method(key)
        if row.model is not None and row.model not in generators:
            notes.append(f"{row.label}: left out, no '{row.model}' model given")
            continue
        rows.append(row)
    return rows, notes


def run_evaluation(
    config: EvalConfig,
    items: list[MotionItem],
    generators: dict,
    evaluator,
    progress: Progress | None = None,
) -> EvalResults:
    """Run config's protocols on test items with generators ({'main'|'locg'|'glog': Generator}) and score
    each row with the evaluator; rows whose model is missing are left out with a note."""
    started = time.perf_counter()
    clips = eligible_clips(items, config.max_frames)
    if not clips:
        raise InputError("the test split has no clip long enough to evaluate")
    fps = clips[0].fps
    for role, generator in generators.items():
        if abs(generator.fps - fps) > 1e-6:
            raise InputError(f"the {role} model works at {generator.fps:g} fps and the test data is at {fps:g} fps")
        if generator.max_frames < config.max_frames:
            raise InputError(f"the {role} model makes at most {generator.max_frames} frames; evaluate with "
                             f"max_frames <= {generator.max_frames}")  # fmt: skip
    settings = settings_for(config.protocols, config.sparsity_levels)
    plans = [(setting, *_rows(config, setting, generators)) for setting in settings]
    notes = sorted({note for _, _, setting_notes in plans for note in setting_notes})
    notes += [f"{setting.title}: left out, none of the selected rows applies" for setting, rows, _ in plans if not rows]
    plans = [plan for plan in plans if plan[1]]
    if not plans:
        raise InputError("no method row can run: give the models the selected rows need")
    real_embeddings = evaluator.encode_motions([clip.joints for clip in clips], fps)
    notes += _method_notes(config, len(clips))
    tables = {setting: TableResult(setting, EDIT_METRICS if setting.is_edit else GENERATION_METRICS,
                                   [RowResult(row, SOURCE_LABEL if setting.is_edit and row.key == "real" else row.label)
                                    for row in rows]) for setting, rows, _ in plans}  # fmt: skip
    total = config.repeats * config.samples * sum(len(rows) for _, rows, _ in plans)
    done = 0
    examples = Examples(fps=fps)
    used: list[list[str]] = []
    for repeat in range(config.repeats):
        drawn, seeds = draw_clips(items, clips, config.samples, repeat_generator(config.seed, repeat))
        used.append([clip.name for clip in drawn])
        text_embeddings = evaluator.encode_texts([clip.text for clip in drawn])
        clip_embeddings = evaluator.encode_motions([clip.joints for clip in drawn], fps)
        batching_seed = int(np.random.SeedSequence([config.seed, repeat]).generate_state(1)[0])
        reference = Reference(real_embeddings, text_embeddings, clip_embeddings, batching_seed)
        for setting, _, _ in plans:
            keyframe_rng = setting_generator(config.seed, repeat, setting)
            tasks = [Task(clip, draw_keyframes(setting, clip.joints, keyframe_rng), seed)
                     for clip, seed in zip(drawn, seeds, strict=True)]  # fmt: skip
            cache = EmbeddingCache(evaluator)
            watch = repeat == 0 and not setting.is_edit and examples.setting is None
            for row in tables[setting].rows:
                tick = time.perf_counter()
                motions = []
                for index, task in enumerate(tasks):
                    motions.append(_make(row.method, task, setting, generators, config))
                    if watch and index == 0:
                        _keep_example(examples, row.method, task, motions[0], generators)
                    done += 1
                    if progress is not None:
                        progress(done, total)
                row.seconds += time.perf_counter() - tick
                for key, value in score(cache, motions, tasks, reference, setting.is_edit).items():
                    row.values.setdefault(key, []).append(value)
            if watch:
                examples.setting = setting
    return EvalResults(config, list(tables.values()), notes, used, len(clips), examples,
                       time.perf_counter() - started)  # fmt: skip


def _method_notes(config: EvalConfig, reference_clips: int) -> list[str]:
    notes = [f"FID is measured against all {reference_clips} eligible test clips (the same reference for every row)"]
    batch = r_precision_batch(config.samples)
    if batch < R_PRECISION_BATCH:
        notes.append(f"R-precision in one batch of {batch} samples (fewer than {R_PRECISION_BATCH}), so chance is "
                     f"k/{batch}, not k/{R_PRECISION_BATCH}: not comparable with tables in batches of 32")  # fmt: skip
    if diversity_pairs(config.samples) is None:
        notes.append(f"Diversity averages every pair of the {config.samples} samples (fewer than 300 for the field's "
                     "300 random pairs)")  # fmt: skip
    if config.repeats == 1:
        notes.append("one repeat: no confidence interval (n/a)")
    return notes


def _make(row: Method, task: Task, setting: Setting, generators: dict, config: EvalConfig) -> np.ndarray:
    """The motion (frames, 22, 3) that a row makes for a task."""
    clip = task.clip
    if row.key == "real":
        return clip.joints
    if row.key == "linear":
        return linear_interpolation(task.keyframes, clip.num_frames)
    generator = generators[row.model]
    if setting.is_edit:
        edited = generator.edit(Motion(clip.joints, clip.fps, clip.text), task.keyframes,
                                inversion_steps=config.steps, fixed_point_iters=config.fixed_point_iters,
                                guidance_scale=config.edit_guidance_scale, refinement=row.refinement,
                                refine_fraction=config.refine_fraction)  # fmt: skip
        return edited.joints.astype(np.float64)
    (motion,) = generator.generate(clip.text, task.keyframes, length=clip.num_frames, num_samples=1, seed=task.seed,
                                   steps=config.steps, guidance_scale=config.guidance_scale,
                                   refinement=row.refinement, refine_fraction=config.refine_fraction)  # fmt: skip
    return motion.joints.astype(np.float64)


# Rows whose last trajectory refinement the figure shows, best first.
TRAJECTORY_ROWS: tuple[str, ...] = ("full", "trar", "full_uniform", "trar_uniform")


def _keep_example(examples: Examples, row: Method, task: Task, joints: np.ndarray, generators: dict) -> None:
    clip: Clip = task.clip
    examples.clip_name = clip.name
    examples.keyframe_frames = task.keyframes.frames
    examples.joints[row.key] = joints
    if row.key not in TRAJECTORY_ROWS or row.model is None:
        return
    rank = TRAJECTORY_ROWS.index(row.key)
    if examples.trajectory_method is not None and TRAJECTORY_ROWS.index(examples.trajectory_method) <= rank:
        return
    info = generators[row.model].info
    if info is None or info.trajectory_before is None:
        return
    examples.trajectory_method = row.key
    examples.trajectory = (info.trajectory_before[0], info.trajectory_after[0], info.trajectory_weights[0])
    keyframes = task.keyframes
    examples.root_keyframes = keyframes.frames[keyframes.joint_mask[:, 0]]
