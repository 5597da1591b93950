# Long: the real-data protocol's clips and windows, measures, paired differences and report, one data flow.
"""The real-data protocol: keys taken from real captures every 2 s, the motion scored against the capture.

The learned evaluator knows only its own training data; against a real clip the question is simpler
and harder: with keys every 2 seconds, how close does the body come to what the actor did between
them, and does it move like the actor?

Clips. Every clip of the source lasting min_seconds (1 s) or more is cut into windows of at most
max_frames frames (196: 9.8 s at 20 fps), one starting every window stride (default: the window
length, so windows do not overlap), the last one ending at the clip's end; a last window shorter than
min_seconds is not scored. A clip no longer than a window is one window, named as the clip; windows
of a longer clip are named NAME@START (START: the window's first frame at the protocol's frame rate)
and each is placed as a clip of its own (its frame 0 at x = z = 0 facing +Z; heights as the clip's).
Windows are grouped by content (clip_group: Bandai-Namco's dataset-N_CONTENT_STYLE_ID names by
CONTENT, others by their folder, else one group "all"); when `samples` is fewer than the windows,
they are drawn with the seed evenly across groups (each group's windows shuffled, then one from each
group in turn, in a shuffled order of groups, until there are enough; with one group a plain draw
without replacement) and scored in the source's order.

Keys: frames 0, 40, 80, ... and the last of each window (20 fps), in two settings:

- full: every joint at the key frames;
- partial: the pelvis and both wrists at the key frames.

Rows: the real window; linear interpolation of the same keys (keytween.evaluation.methods.linear_interpolation);
Interp, the field's interpolation baseline (LaFAN1's: spherical interpolation of the local joint
rotations between full-pose keys, linear root, posed by forward kinematics;
keytween.interpolation.slerp_interpolation), which needs full poses and so has no values ("–")
with partial keys; and each model given, with the window's caption (window_caption), one seed per
window and the skeleton solve on. Every row sees the same windows, keys, captions and seeds. Measures:

- gap error: mean distance (cm) of every joint to the capture over the frames between the keys;
  root-aligned: the same with both bodies' pelvis moved to the origin on every frame (the pose alone);
  pinned / other: the gap error of the keyed joints / of the others (partial setting);
- jitter (m/s^3, keytween.metrics.jitter), root peak speed (m/s), path length ratio (the pelvis's
  horizontal path over the capture's), foot glide (cm/s, keytween.metrics.foot_glide), feet off the
  floor (% of frames with neither toe within 2 cm of it, keytween.metrics.feet_off_floor), largest
  keyframe error (cm): each beside the capture's own value, which the Real row shows.

Tables give the mean ± the 95 % t-interval over windows; a table by content group gives the full-key
gap error of each row (results.json also the partial keys' pinned-joints error by group); paired
differences give, for each model row, the mean over windows of the model's error less a baseline's on
the same window (gap error against linear and Interp with full keys; gap and pinned-joints error
against linear with partial keys; the first model row also against each other model row) ± its 95 %
t-interval, that mean as a share of the baseline's mean, and on how many windows the model's error is
the lower.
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
from keytween.data.label_captions import name_labels
from keytween.defaults import DEFAULT_SPACING, DEFAULT_STEPS, GENERATE_GUIDANCE
from keytween.errors import InputError
from keytween.evaluation.methods import linear_interpolation
from keytween.evaluation.scoring import summarize
from keytween.features import canonicalize, features_to_joints
from keytween.interpolation import slerp_interpolation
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
# The rows made without a model, and the settings each has values in (Interp needs full-pose keys).
BASELINES: tuple[str, ...] = ("linear", "interp")
BASELINE_SETTINGS: dict[str, tuple[str, ...]] = {"linear": SETTINGS, "interp": ("full",)}
TITLES: dict[str, str] = {
    "real": "Real clip",
    "linear": "Linear interpolation",
    "interp": "Interp (slerp of local rotations, linear root)",
}
# The paired differences: per setting, the baselines and measures each model row is compared with.
PAIRED: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "full": (("linear", "interp"), ("gap_error_cm",)),
    "partial": (("linear",), ("gap_error_cm", "pinned_gap_error_cm")),
}
# The measures of the table by content group, per setting.
GROUP_MEASURES: dict[str, tuple[str, ...]] = {"full": ("gap_error_cm",), "partial": ("pinned_gap_error_cm",)}
ALL_CLIPS = "all"  # the group of clips whose name says nothing of their content


@dataclass(frozen=True)
class RealConfig:
    """Settings of a real-data evaluation; saved beside its results."""

    samples: int | None = 64  # windows scored; None: every window
    seed: int = 0
    steps: int = DEFAULT_STEPS
    timestep_spacing: str = DEFAULT_SPACING
    guidance_scale: float = GENERATE_GUIDANCE
    key_interval_s: float = 2.0
    min_seconds: float = 1.0
    max_frames: int = 196  # the window's length in frames
    window_stride_s: float | None = None  # seconds from one window's start to the next; None: the window length

    def __post_init__(self) -> None:
        if self.samples is not None and self.samples < 1:
            raise InputError(f"--samples must be at least 1, got {self.samples}")
        if self.steps < 1:
            raise InputError(f"--steps must be at least 1, got {self.steps}")
        if self.timestep_spacing not in TIMESTEP_SPACINGS:
            raise InputError(
                f"--timestep-spacing must be one of {', '.join(TIMESTEP_SPACINGS)}, got {self.timestep_spacing!r}"
            )
        if not (math.isfinite(self.min_seconds) and self.min_seconds > 0):
            raise InputError(f"the shortest clip must last a positive number of seconds, got {self.min_seconds}")
        if self.max_frames < 2:
            raise InputError(f"a window needs at least 2 frames, got {self.max_frames}")
        stride = self.window_stride_s
        if stride is not None and not (math.isfinite(stride) and stride > 0):
            raise InputError(f"--window-stride must be a positive number of seconds, got {stride}")

    def key_interval(self, fps: float) -> int:
        """Frames from one key to the next at `fps` (key_interval_s)."""
        return int(round(self.key_interval_s * fps))

    def stride_frames(self, fps: float) -> int:
        """Frames from one window's start to the next (at least 1)."""
        if self.window_stride_s is None:
            return self.max_frames
        return max(1, int(round(self.window_stride_s * fps)))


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


def windows(length: int, window: int, stride: int, min_frames: int) -> list[tuple[int, int]]:
    """Frames [start, end) of the windows of a clip of `length` frames: one starting every `stride`
    frames, each at most `window` long, the last one ending at the clip's end; windows shorter than
    min_frames are left out."""
    if window < 1 or stride < 1:
        raise InputError(f"the window and its stride must be at least 1 frame, got {window} and {stride}")
    spans = []
    for start in range(0, max(length, 1), stride):
        end = min(start + window, length)
        if end - start >= min_frames:
            spans.append((start, end))
        if end == length:
            break
    return spans


def clip_group(name: str) -> str:
    """The content group of a clip: CONTENT of a Bandai-Namco name dataset-N_CONTENT_STYLE_ID, else the
    clip's folder (the name's part before its last '/'), else "all"."""
    folder, _, stem = name.rpartition("/")
    labels = name_labels(stem)
    if labels is not None:
        return labels[0]
    return folder or ALL_CLIPS


@dataclass(frozen=True)
class RealClip:
    """One scored window: its joints (frames, 22, 3), where it lies in its source clip, and its group."""

    name: str
    source: str
    start: int
    joints: np.ndarray
    group: str
    text: str

    def describe(self) -> dict:
        """Where the window comes from, for results.json."""
        return {"name": self.name, "source": self.source, "start": self.start, "frames": len(self.joints),
                "group": self.group}  # fmt: skip


def window_caption(item: MotionItem, start: float, end: float) -> str:
    """The caption of a clip's window [start, end) (seconds): its first whole-clip caption, else the one
    whose time span overlaps the window most."""
    for caption in item.captions:
        if caption.whole_clip:
            return caption.text
    overlap = [min(end, caption.end) - max(start, caption.start) for caption in item.captions]
    return item.captions[int(np.argmax(overlap))].text


def all_windows(items: list[MotionItem], config: RealConfig) -> list[RealClip]:
    """Every window of every clip lasting config.min_seconds or more, in the items' order."""
    if not items:
        raise InputError("the data source has no clips")
    rates = sorted({float(item.fps) for item in items})
    if len(rates) > 1:
        raise InputError(f"the clips come at several frame rates ({', '.join(f'{r:g}' for r in rates)} fps)")
    fps = rates[0]
    min_frames = max(2, math.ceil(config.min_seconds * fps - 1e-9))
    stride = config.stride_frames(fps)
    clips = []
    for item in items:
        if item.num_frames < min_frames:
            continue
        joints = features_to_joints(item.features, "absolute")
        spans = windows(len(joints), config.max_frames, stride, min_frames)
        for start, end in spans:
            whole = (start, end) == (0, len(joints))
            placed = joints if start == 0 else canonicalize(joints[start:end], floor=False)
            clips.append(
                RealClip(
                    item.name if whole else f"{item.name}@{start}",
                    item.name,
                    start,
                    np.asarray(placed[: end - start], np.float64),
                    clip_group(item.name),
                    window_caption(item, start / fps, end / fps),
                )
            )
    if not clips:
        raise InputError(f"no clip lasts {config.min_seconds:g} s or more")
    return clips


def draw(clips: list[RealClip], samples: int | None, seed: int) -> list[RealClip]:
    """`samples` of the windows (all for None), drawn evenly across their groups (see the module), in
    their own order."""
    if samples is None or samples >= len(clips):
        return list(clips)
    rng = np.random.default_rng(seed)
    groups = sorted({clip.group for clip in clips})
    queues = [list(rng.permutation([i for i, clip in enumerate(clips) if clip.group == group])) for group in groups]
    order = rng.permutation(len(groups))
    chosen: list[int] = []
    while len(chosen) < samples:
        for group in order:
            if queues[group] and len(chosen) < samples:
                chosen.append(int(queues[group].pop(0)))
    return [clips[i] for i in sorted(chosen)]


def real_clips(items: list[MotionItem], config: RealConfig) -> list[RealClip]:
    """The windows the protocol scores: all_windows, then config.samples of them drawn with config.seed."""
    return draw(all_windows(items, config), config.samples, config.seed)


def _summary(values: list[float]) -> dict[str, float]:
    """Mean ± the 95 % t-interval over clips (scoring.summarize), median and count of the finite values."""
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return {"mean": math.nan, "ci95": math.nan, "median": math.nan, "n": 0}
    summary = summarize(finite)
    return {"mean": summary.mean, "ci95": summary.ci95 or 0.0, "median": float(np.median(finite)), "n": len(finite)}


def paired_difference(values: list[float], baseline: list[float]) -> dict[str, float]:
    """The mean per-clip difference values - baseline ± its 95 % t-interval, on how many clips (of n,
    those where both are finite) values is the lower, and the mean difference as a share of the
    baseline's mean over those clips (relative_pct: -15 is 15 % below the baseline)."""
    pairs = [(a, b) for a, b in zip(values, baseline, strict=True) if math.isfinite(a) and math.isfinite(b)]
    summary = _summary([a - b for a, b in pairs])
    reference = float(np.mean([b for _, b in pairs])) if pairs else math.nan
    relative = 100 * summary["mean"] / reference if pairs and reference > 0 else math.nan
    return {**summary, "wins": sum(a < b for a, b in pairs), "relative_pct": relative}


def _paired(per_clip: dict, models: list[str]) -> dict:
    """For each setting and model row, paired_difference against each baseline on each measure (PAIRED);
    the first model row also against each other model row."""
    paired: dict = {}
    for setting, (baselines, measures) in PAIRED.items():
        rows = per_clip[setting]
        paired[setting] = {
            row: {
                other: {key: paired_difference(rows[row][key], rows[other][key]) for key in measures}
                for other in (*baselines, *(models[1:] if row == models[0] else ()))
            }
            for row in models
        }
    return paired


def _by_group(per_clip: dict, groups: list[str]) -> dict:
    """Per setting, group and row: the summary of each GROUP_MEASURES measure over the group's clips."""
    names = sorted(set(groups))
    tables: dict = {}
    for setting, measures in GROUP_MEASURES.items():
        tables[setting] = {}
        for group in names:
            members = [i for i, g in enumerate(groups) if g == group]
            tables[setting][group] = {
                "clips": len(members),
                **{
                    row: {key: _summary([values[key][i] for i in members]) for key in measures}
                    for row, values in per_clip[setting].items()
                    if row != "real"
                },
            }
    return tables


def evaluate_real(
    items: list[MotionItem],
    generators: dict[str, object],
    config: RealConfig = RealConfig(),
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Score the baselines and each generator (by row name) on the real clips' windows; see the module."""
    available = all_windows(items, config)
    clips = draw(available, config.samples, config.seed)
    fps = float(items[0].fps)
    interval = config.key_interval(fps)
    rows = {setting: ["real", *(b for b in BASELINES if setting in BASELINE_SETTINGS[b]), *generators]
            for setting in SETTINGS}  # fmt: skip
    per_clip: dict[str, dict[str, dict[str, list[float]]]] = {
        setting: {row: {key: [] for key in MEASURES} for row in rows[setting]} for setting in SETTINGS
    }
    seconds = {row: 0.0 for row in generators}
    done, total = 0, len(clips) * len(SETTINGS)
    sampling = SamplingConfig(
        steps=config.steps, guidance_scale=config.guidance_scale, timestep_spacing=config.timestep_spacing
    )
    for number, clip in enumerate(clips):
        real, length = clip.joints, len(clip.joints)
        for setting in SETTINGS:
            keyframes = real_keyframes(real, setting, interval)
            motions = {"real": real, "linear": linear_interpolation(keyframes, length)}
            if setting in BASELINE_SETTINGS["interp"]:
                motions["interp"] = slerp_interpolation(keyframes, length)
            for row, generator in generators.items():
                started = time.perf_counter()
                motion = generator.generate(
                    clip.text, keyframes, length, seed=config.seed * 100_003 + number, sampling=sampling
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
    groups = [clip.group for clip in clips]
    return {
        "config": asdict(config),
        "clips": [clip.name for clip in clips],
        "windows": [clip.describe() for clip in clips],
        "available_windows": len(available),
        "groups": groups,
        "fps": fps,
        "key_interval_frames": interval,
        "window_frames": config.max_frames,
        "stride_frames": config.stride_frames(fps),
        "tables": tables,
        "by_group": _by_group(per_clip, groups),
        "paired": _paired(per_clip, list(generators)),
        "per_clip": per_clip,
        "seconds_per_motion": {row: seconds[row] / (len(clips) * len(SETTINGS)) for row in generators},
    }


def _cell(summary: dict[str, float]) -> str:
    if not summary["n"]:
        return "–"
    if summary["n"] < 2:
        return f"{summary['mean']:.2f}"
    return f"{summary['mean']:.2f} ± {summary['ci95']:.2f}"


def _signed(summary: dict[str, float]) -> str:
    if not summary["n"]:
        return "–"
    if summary["n"] < 2:
        return f"{summary['mean']:+.2f}"
    return f"{summary['mean']:+.2f} ± {summary['ci95']:.2f}"


def _describe_clips(results: dict) -> str:
    """How the windows were cut and drawn, in a sentence."""
    config, fps = results["config"], results["fps"]
    window, stride = results["window_frames"], results["stride_frames"]
    scored, available = len(results["clips"]), results["available_windows"]
    cut = (
        f"windows of at most {window} frames ({window / fps:g} s), one every {stride} frames ({stride / fps:g} s), "
        f"of clips lasting {config['min_seconds']:g} s or more (a last window under {config['min_seconds']:g} s "
        "is not scored)"
    )
    if scored == available:
        drawn = f"all {available} windows"
    else:
        drawn = f"{scored} of {available} windows drawn with seed {config['seed']} evenly across content groups"
    return f"{drawn}; {cut}"


def markdown(results: dict, row_titles: dict[str, str] | None = None) -> str:
    """The results as markdown: a table per setting, the paired differences and the table by group."""
    titles = {**TITLES, **(row_titles or {})}
    models = list(results["seconds_per_motion"])
    lines = [
        f"Real-data protocol: {len(results['clips'])} clips ({_describe_clips(results)}), keys every "
        f"{results['key_interval_frames']} frames ({results['config']['key_interval_s']:g} s) and on the last frame, "
        f"at {results['fps']:g} fps; mean ± 95% interval over clips.",
        "",
    ]
    if "data" in results:
        lines += [f"Source: `{results['data']}`, {results.get('split', 'test')} clips.", ""]
    if "command" in results:
        lines += [f"Command: `{results['command']}`", ""]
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
        shown = ["real", *BASELINES, *models]
        for row in shown:
            measures = table.get(row)
            cells = []
            for key in keys:
                reference_only = row == "real" and ("error" in key or key == "path_length_ratio")
                cells.append("–" if measures is None or reference_only else _cell(measures[key]))
            lines.append(f"| {titles.get(row, row)} | " + " | ".join(cells) + " |")
        if "interp" not in table:
            lines += ["", "Interp needs full-pose keys: with pelvis and wrist keys it has no values (–)."]
        lines.append("")
    lines += _paired_lines(results, titles, models)
    lines += _group_lines(results, titles, models)
    timing = ", ".join(f"{titles.get(row, row)} {value:.2f} s" for row, value in results["seconds_per_motion"].items())
    if timing:
        lines += [f"Seconds per generated motion: {timing}.", ""]
    return "\n".join(lines)


def _paired_lines(results: dict, titles: dict[str, str], models: list[str]) -> list[str]:
    """The paired differences as a markdown table (none without a model row)."""
    if not models:
        return []
    lines = [
        "### Paired differences per clip",
        "",
        "A model's error less the baseline's on the same clip (cm; negative: the model is closer to the "
        "capture), mean ± 95% interval over clips; relative: that mean as a share of the baseline's mean; "
        "and the clips where the model's error is the lower.",
        "",
        "| Keys | Measure | Model | Against | Difference (cm) | Relative | Model closer |",
        "|---|---|---|---|---|---|---|",
    ]
    for setting, by_model in results["paired"].items():
        for row in models:
            for baseline, by_measure in by_model[row].items():
                for key, difference in by_measure.items():
                    relative = difference["relative_pct"]
                    lines.append(
                        f"| {setting} | {LABELS[key]} | {titles.get(row, row)} | {titles.get(baseline, baseline)} | "
                        f"{_signed(difference)} | {'–' if math.isnan(relative) else f'{relative:+.1f} %'} | "
                        f"{difference['wins']} of {difference['n']} |"
                    )
    return [*lines, ""]


def _group_lines(results: dict, titles: dict[str, str], models: list[str]) -> list[str]:
    """The full-key gap error by content group as a markdown table."""
    table = results["by_group"]["full"]
    rows = [row for row in (*BASELINES, *models) if row in results["tables"]["full"]]
    lines = [
        "### Full-key gap error by content (cm)",
        "",
        "| Content | Clips | " + " | ".join(titles.get(row, row) for row in rows) + " |",
        "|---|---|" + "---|" * len(rows),
    ]
    for group, entry in table.items():
        cells = [_cell(entry[row]["gap_error_cm"]) for row in rows]
        lines.append(f"| {group} | {entry['clips']} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def write_real_report(results: dict, folder: str | Path, row_titles: dict[str, str] | None = None) -> list[Path]:
    """results.md and results.json in folder."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    text = "# Real-data evaluation\n\n" + markdown(results, row_titles)
    paths = [folder / "results.md", folder / "results.json"]
    paths[0].write_text(text, encoding="utf-8")
    paths[1].write_text(json.dumps(results, indent=1, allow_nan=True) + "\n", encoding="utf-8")
    return paths
