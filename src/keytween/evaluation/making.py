"""How each method row makes its motions for a task: the real clip, linear interpolation of the keys, or
a model's generate() / edit() with the row's refinement mode and skeleton solve; and the examples the
report's figures show."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from keytween.evaluation.methods import Method, linear_interpolation
from keytween.evaluation.protocols import Clip, Setting, Task
from keytween.motion import Motion
from keytween.sampling import SamplingConfig
from keytween.solve import SolveConfig

if TYPE_CHECKING:
    from keytween.evaluation.config import EvalConfig
    from keytween.pipeline import GenerationInfo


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


def row_sampling(row: Method, config: EvalConfig, guidance_scale: float) -> SamplingConfig:
    """How a row's model samples: the run's steps and refine fraction, the row's refinement mode."""
    return SamplingConfig(
        steps=config.steps,
        timestep_spacing=config.timestep_spacing,
        guidance_scale=guidance_scale,
        refinement=row.refinement,
        refine_fraction=config.refine_fraction,
    )


def make_many(row: Method, task: Task, generators: dict, config: EvalConfig) -> list[np.ndarray]:
    """mm_samples generated motions (frames, 22, 3) of a row for one task's caption and keyframes, in one
    batch from the task's seed (the linear baseline's are all the same motion)."""
    clip = task.clip
    if row.key == "linear":
        return [linear_interpolation(task.keyframes, clip.num_frames)] * config.mm_samples
    solve = SolveConfig.for_generation() if row.solve else None
    result = generators[row.model].generate(
        clip.text,
        task.keyframes,
        length=clip.num_frames,
        num_samples=config.mm_samples,
        seed=task.seed,
        sampling=row_sampling(row, config, config.guidance_scale),
        skeleton_solve=solve,
    )
    return [motion.joints.astype(np.float64) for motion in result.motions]


def make(
    row: Method, task: Task, setting: Setting, generators: dict, config: EvalConfig
) -> tuple[np.ndarray, GenerationInfo | None]:
    """The motion (frames, 22, 3) that a row makes for a task, and how the model made it (None: no model)."""
    clip = task.clip
    if row.key == "real":
        return clip.joints, None
    if row.key == "linear":
        return linear_interpolation(task.keyframes, clip.num_frames), None
    generator = generators[row.model]
    # The skeleton solve (generation's settings, or an edit's), or the network's joints.
    solve = (SolveConfig() if setting.is_edit else SolveConfig.for_generation()) if row.solve else None
    sampling = row_sampling(row, config, config.edit_guidance_scale if setting.is_edit else config.guidance_scale)
    if setting.is_edit:
        result = generator.edit(
            Motion(clip.joints, clip.fps, clip.text),
            task.keyframes,
            sampling=sampling,
            fixed_point_iters=config.fixed_point_iters,
            skeleton_solve=solve,
            mode=row.edit_mode,
        )
    else:
        result = generator.generate(
            clip.text,
            task.keyframes,
            length=clip.num_frames,
            num_samples=1,
            seed=task.seed,
            sampling=sampling,
            skeleton_solve=solve,
        )
    return result.motion.joints.astype(np.float64), result.info


# Rows whose last trajectory refinement the figure shows, best first.
TRAJECTORY_ROWS: tuple[str, ...] = ("full", "trar", "full_uniform", "trar_uniform")


def keep_example(examples: Examples, row: Method, task: Task, joints: np.ndarray, info: GenerationInfo | None) -> None:
    """Keep a row's motion of the figures' task in examples, and the trajectory refinement of the best
    row that shows one (TRAJECTORY_ROWS)."""
    clip: Clip = task.clip
    examples.clip_name = clip.name
    examples.keyframe_frames = task.keyframes.frames
    examples.joints[row.key] = joints
    if row.key not in TRAJECTORY_ROWS or row.model is None:
        return
    rank = TRAJECTORY_ROWS.index(row.key)
    if examples.trajectory_method is not None and TRAJECTORY_ROWS.index(examples.trajectory_method) <= rank:
        return
    if info is None or info.trajectory is None:
        return
    examples.trajectory_method = row.key
    examples.trajectory = (info.trajectory.before[0], info.trajectory.after[0], info.trajectory.weights[0])
    keyframes = task.keyframes
    examples.root_keyframes = keyframes.frames[keyframes.joint_mask[:, 0]]
