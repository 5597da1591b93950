"""The real-data protocol: keys taken from real captures every 2 s, the motion scored against the capture.

The learned evaluator knows only its own training data; against a real clip the question is simpler
and harder: with keys every 2 seconds, how close does the body come to what the actor did between
them, and does it move like the actor? For each test clip (frames 0, 40, 80, ... and the last are
keyed at 20 fps; clips of 3 to 9.8 s) and each setting:

- full: every joint at the key frames;
- partial: the pelvis and both wrists at the key frames;

each method (linear interpolation of the same keys, and each model given, with the clip's caption
and the skeleton solve on) is scored by:

- gap error: mean distance (cm) of every joint to the capture over the frames between the keys;
  root-aligned: the same with both bodies' pelvis moved to the origin on every frame (the pose alone);
  pinned / other: the gap error of the keyed joints / of the others (partial setting);
- jitter (m/s^3, keytween.metrics.jitter), root peak speed (m/s), path length ratio (the pelvis's
  horizontal path over the capture's), foot glide (cm/s, keytween.metrics.foot_glide), feet off the
  floor (% of frames with neither toe within 2 cm of it, keytween.metrics.feet_off_floor), largest
  keyframe error (cm): each beside the capture's own value, which the Real row shows.

Every method sees the same clips, keys, captions and seeds.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from keytween.data import MotionItem
from keytween.defaults import DEFAULT_SPACING, DEFAULT_STEPS, GENERATE_GUIDANCE
from keytween.errors import InputError
from keytween.evaluation.methods import linear_interpolation
from keytween.evaluation.scoring import summarize
from keytween.features import features_to_joints
from keytween.metrics import feet_off_floor, foot_glide, jitter, max_keyframe_error
from keytween.motion import Keyframes
from keytween.sampling import TIMESTEP_SPACINGS, SamplingConfig
from keytween.skeleton import JOINT_INDEX, NUM_JOINTS

SETTINGS: tuple[str, ...] = ("full", "partial")
PARTIAL_JOINTS: tuple[str, ...] = ("pelvis", "left_wrist", "right_wrist")
MEASURES: tuple[str, ...] = ("gap_error_cm", "gap_error_aligned_cm", "pinned_gap_error_cm", "other_gap_error_cm",
                             "jitter", "root_peak_speed", "path_length_ratio", "foot_glide_cm_s",
                             "feet_off_floor_pct", "max_key_error_cm")  # fmt: skip
LABELS: dict[str, str] = {
    "gap_error_cm": "Gap error (cm)", "gap_error_aligned_cm": "Root-aligned (cm)",
    "pinned_gap_error_cm": "Pinned joints (cm)", "other_gap_error_cm": "Other joints (cm)",
    "jitter": "Jitter (m/s³)", "root_peak_speed": "Root peak (m/s)", "path_length_ratio": "Path ratio",
    "foot_glide_cm_s": "Foot glide (cm/s)", "feet_off_floor_pct": "Feet off floor (%)",
    "max_key_error_cm": "Key error max (cm)",
}  # fmt: skip


@dataclass(frozen=True)
class RealConfig:
    """Settings of a real-data evaluation; saved beside its results."""

    samples: int = 64
    seed: int = 0
    steps: int = DEFAULT_STEPS
    timestep_spacing: str = DEFAULT_SPACING
    guidance_scale: float = GENERATE_GUIDANCE
    key_interval_s: float = 2.0
    min_seconds: float = 3.0
    max_frames: int = 196

    def __post_init__(self) -> None:
        if self.samples < 1:
            raise InputError(f"--samples must be at least 1, got {self.samples}")
        if self.steps < 1:
            raise InputError(f"--steps must be at least 1, got {self.steps}")
        if self.timestep_spacing not in TIMESTEP_SPACINGS:
            raise InputError(
                f"--timestep-spacing must be one of {', '.join(TIMESTEP_SPACINGS)}, got {self.timestep_spacing!r}"
            )


def key_frames(length: int, interval: int) -> np.ndarray:
    """Frames 0, interval, 2 interval, ... and the last (a gap shorter than a quarter interval at the end
    is closed by moving the last multiple onto the last frame)."""
    frames = list(range(0, length, interval))
    if length - 1 - frames[-1] < interval / 4 and len(frames) > 1:
        frames[-1] = length - 1
    elif frames[-1] != length - 1:
        frames.append(length - 1)
    return np.asarray(frames)


def real_keyframes(joints: np.ndarray, setting: str, interval: int) -> Keyframes:
    """The keys of one setting taken from a real clip (frames, 22, 3)."""
    if setting not in SETTINGS:
        raise InputError(f"unknown real-data setting '{setting}'; choose one of {', '.join(SETTINGS)}")
    frames = key_frames(len(joints), interval)
    mask = np.zeros((len(frames), NUM_JOINTS), bool)
    if setting == "full":
        mask[:] = True
    else:
        mask[:, [JOINT_INDEX[name] for name in PARTIAL_JOINTS]] = True
    return Keyframes(frames, joints[frames], mask)


def measure(joints: np.ndarray, real: np.ndarray, keyframes: Keyframes, fps: float) -> dict[str, float]:
    """The measures of one motion (frames, 22, 3) against the capture it was keyed from."""
    gaps = np.ones(len(real), bool)
    gaps[keyframes.frames] = False
    distance = np.linalg.norm(joints - real, axis=-1)[gaps]  # (gap frames, 22)
    aligned = np.linalg.norm((joints - joints[:, :1]) - (real - real[:, :1]), axis=-1)[gaps]
    pinned = keyframes.joint_mask.any(axis=0)
    horizontal = np.linalg.norm(np.diff(joints[:, 0, [0, 2]], axis=0), axis=-1).sum()
    real_path = np.linalg.norm(np.diff(real[:, 0, [0, 2]], axis=0), axis=-1).sum()
    return {
        "gap_error_cm": 100 * float(distance.mean()),
        "gap_error_aligned_cm": 100 * float(aligned.mean()),
        "pinned_gap_error_cm": 100 * float(distance[:, pinned].mean()),
        "other_gap_error_cm": 100 * float(distance[:, ~pinned].mean()) if (~pinned).any() else math.nan,
        "jitter": float(jitter(joints, fps)),
        "root_peak_speed": float(np.linalg.norm(np.diff(joints[:, 0], axis=0), axis=-1).max() * fps),
        "path_length_ratio": float(horizontal / real_path) if real_path > 0.05 else math.nan,
        "foot_glide_cm_s": 100 * float(foot_glide(joints, fps)),
        "feet_off_floor_pct": 100 * float(feet_off_floor(joints)),
        "max_key_error_cm": 100 * float(max_keyframe_error(joints, keyframes)),
    }


def real_clips(items: list[MotionItem], config: RealConfig) -> list[tuple[MotionItem, np.ndarray]]:
    """The clips the protocol uses, with their joints (cropped at max_frames), drawn with config.seed."""
    eligible = [item for item in items if item.num_frames / item.fps >= config.min_seconds]
    if not eligible:
        raise InputError(f"no test clip lasts {config.min_seconds:g} s or more")
    rng = np.random.default_rng(config.seed)
    chosen = rng.permutation(len(eligible))[: config.samples]
    return [
        (eligible[i], features_to_joints(eligible[i].features, "absolute")[: config.max_frames]) for i in sorted(chosen)
    ]


def _summary(values: list[float]) -> dict[str, float]:
    """Mean ± the 95 % t-interval over clips (scoring.summarize), median and count of the finite values."""
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return {"mean": math.nan, "ci95": math.nan, "median": math.nan, "n": 0}
    summary = summarize(finite)
    return {"mean": summary.mean, "ci95": summary.ci95 or 0.0, "median": float(np.median(finite)), "n": len(finite)}


def evaluate_real(
    items: list[MotionItem],
    generators: dict[str, object],
    config: RealConfig = RealConfig(),
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Score linear interpolation and each generator (by row name) on the real clips; see the module."""
    clips = real_clips(items, config)
    fps = float(clips[0][0].fps)
    interval = int(round(config.key_interval_s * fps))
    rows = ["real", "linear", *generators]
    per_clip: dict[str, dict[str, dict[str, list[float]]]] = {
        setting: {row: {key: [] for key in MEASURES} for row in rows} for setting in SETTINGS
    }
    seconds = {row: 0.0 for row in generators}
    done, total = 0, len(clips) * len(SETTINGS)
    names = []
    for number, (item, real) in enumerate(clips):
        names.append(item.name)
        text = item.captions[0].text
        for setting in SETTINGS:
            keyframes = real_keyframes(real, setting, interval)
            motions = {"real": real, "linear": linear_interpolation(keyframes, len(real))}
            for row, generator in generators.items():
                started = time.perf_counter()
                sampling = SamplingConfig(
                    steps=config.steps, guidance_scale=config.guidance_scale, timestep_spacing=config.timestep_spacing
                )
                motion = generator.generate(
                    text, keyframes, len(real), seed=config.seed * 100_003 + number, sampling=sampling
                ).motions[0]
                seconds[row] += time.perf_counter() - started
                motions[row] = motion.joints
            for row, joints in motions.items():
                for key, value in measure(np.asarray(joints, np.float64), real, keyframes, fps).items():
                    per_clip[setting][row][key].append(value)
            done += 1
            if progress is not None:
                progress(done, total)
    tables = {
        setting: {row: {key: _summary(values) for key, values in measures.items()} for row, measures in by_row.items()}
        for setting, by_row in per_clip.items()
    }
    return {
        "config": asdict(config),
        "clips": names,
        "fps": fps,
        "key_interval_frames": interval,
        "tables": tables,
        "per_clip": per_clip,
        "seconds_per_motion": {row: seconds[row] / (len(clips) * len(SETTINGS)) for row in generators},
    }


def _cell(summary: dict[str, float]) -> str:
    if not summary["n"]:
        return "–"
    return f"{summary['mean']:.2f} ± {summary['ci95']:.2f}"


def markdown(results: dict, row_titles: dict[str, str] | None = None) -> str:
    """The results as markdown tables, one per setting."""
    titles = {"real": "Real clip", "linear": "Linear interpolation", **(row_titles or {})}
    lines = [
        f"Real-data protocol: {len(results['clips'])} clips, keys every {results['key_interval_frames']} "
        f"frames ({results['config']['key_interval_s']:g} s) and on the last frame, at "
        f"{results['fps']:g} fps; mean ± 95% interval over clips.",
        "",
    ]
    for setting, table in results["tables"].items():
        what = "every joint" if setting == "full" else ", ".join(PARTIAL_JOINTS)
        keys = [
            k for k in MEASURES if k not in (("pinned_gap_error_cm", "other_gap_error_cm") if setting == "full" else ())
        ]
        lines += [
            f"### {setting.capitalize()} keys ({what})",
            "",
            "| Method | " + " | ".join(LABELS[k] for k in keys) + " |",
            "|---|" + "---|" * len(keys),
        ]
        for row, measures in table.items():
            cells = []
            for key in keys:
                if row == "real" and key.endswith("error_cm") or (row == "real" and key == "path_length_ratio"):
                    cells.append("–")
                else:
                    cells.append(_cell(measures[key]))
            lines.append(f"| {titles.get(row, row)} | " + " | ".join(cells) + " |")
        lines.append("")
    timing = ", ".join(f"{titles.get(row, row)} {value:.2f} s" for row, value in results["seconds_per_motion"].items())
    if timing:
        lines += [f"Seconds per generated motion: {timing}.", ""]
    return "\n".join(lines)


def write_real_report(results: dict, folder: str | Path, row_titles: dict[str, str] | None = None) -> list[Path]:
    """results.md and results.json in folder."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    text = "# Real-data evaluation\n\n" + markdown(results, row_titles)
    paths = [folder / "results.md", folder / "results.json"]
    paths[0].write_text(text, encoding="utf-8")
    paths[1].write_text(json.dumps(results, indent=1, allow_nan=True) + "\n", encoding="utf-8")
    return paths
