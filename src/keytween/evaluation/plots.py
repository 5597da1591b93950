"""Figures of an evaluation run (matplotlib, Agg, no pyplot state): bar charts, the sparsity curve, one
trajectory refinement and the foot-contact trace of Full against Imputation only."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from keytween.evaluation.runner import EvalResults, Examples, TableResult
from keytween.evaluation.scoring import METRIC_BY_KEY
from keytween.metrics import SKATING_HEIGHT, SKATING_SPEED, foot_contact_trace

HIGHLIGHT = "#2b6cb0"  # the Full row
OTHER = "#a0aec0"
REFERENCE = "#2d3748"  # Real / Source
COLUMNS = 4


def _figure(width: float, height: float) -> Figure:
    figure = Figure(figsize=(width, height), dpi=100, facecolor="white", layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def _save(figure: Figure, path: Path) -> Path:
    figure.savefig(path, format="png")
    return path


def _grid(figure: Figure, count: int):
    rows = -(-count // COLUMNS)
    axes = np.atleast_1d(figure.subplots(rows, min(COLUMNS, count), squeeze=False)).reshape(-1)
    for extra in axes[count:]:
        extra.set_visible(False)
    return axes[:count]


def _colour(key: str) -> str:
    return HIGHLIGHT if key == "full" else REFERENCE if key == "real" else OTHER


def plot_bars(table: TableResult, path: Path) -> Path:
    """One bar chart per metric of a table: a bar per row, the 95% interval as an error bar."""
    metrics = table.metrics
    figure = _figure(4.0 * min(COLUMNS, len(metrics)), 3.4 * -(-len(metrics) // COLUMNS))
    labels = [row.label for row in table.rows]
    for axis, key in zip(_grid(figure, len(metrics)), metrics, strict=True):
        summaries = [row.summary(key) for row in table.rows]
        means = [s.mean for s in summaries]
        errors = [0.0 if s.ci95 is None else s.ci95 for s in summaries]
        position = np.arange(len(labels))
        axis.bar(position, means, yerr=errors, capsize=3, color=[_colour(row.method.key) for row in table.rows])
        axis.set_xticks(position, labels, rotation=60, ha="right", fontsize=7)
        metric = METRIC_BY_KEY[key]
        axis.set_title(f"{metric.label} {metric.arrow}", fontsize=10)
        axis.grid(axis="y", alpha=0.3)
    figure.suptitle(f"{table.setting.title}: mean and 95% interval over repeats", fontsize=11)
    return _save(figure, path)


def plot_sparsity(tables: list[TableResult], path: Path) -> Path:
    """Each metric against the number K of middle keyframes, a line per row."""
    levels = [table.setting.level for table in tables]
    metrics = tables[0].metrics
    figure = _figure(4.0 * min(COLUMNS, len(metrics)), 3.2 * -(-len(metrics) // COLUMNS))
    axes = _grid(figure, len(metrics))
    for index, row in enumerate(tables[0].rows):
        colour = _colour(row.method.key) if row.method.key in ("full", "real") else f"C{index % 10}"
        for axis, key in zip(axes, metrics, strict=True):
            summaries = [table.rows[index].summary(key) for table in tables]
            errors = [0.0 if s.ci95 is None else s.ci95 for s in summaries]
            axis.errorbar(
                levels,
                [s.mean for s in summaries],
                yerr=errors,
                marker="o",
                ms=3,
                capsize=2,
                color=colour,
                lw=2.0 if row.method.key == "full" else 1.0,
                label=row.label,
            )
    for axis, key in zip(axes, metrics, strict=True):
        metric = METRIC_BY_KEY[key]
        axis.set_title(f"{metric.label} {metric.arrow}", fontsize=10)
        axis.set_xticks(levels)
        axis.set_xlabel("K (middle keyframes)", fontsize=8)
        axis.grid(alpha=0.3)
    axes[0].legend(fontsize=6, loc="best")
    figure.suptitle("Keyframe sparsity: first + last frames + K middle frames, full body", fontsize=11)
    return _save(figure, path)


def plot_foot_contact(examples: Examples, rows: dict[str, str], path: Path) -> Path:
    """Toe heights and horizontal speeds over time for each row given ({key: label}), skating steps shaded."""
    figure = _figure(6.0 * len(rows), 6.0)
    axes = figure.subplots(2, len(rows), squeeze=False, sharex=True)
    fps = examples.fps
    keyframes = [] if examples.keyframe_frames is None else examples.keyframe_frames
    for column, (key, label) in enumerate(rows.items()):
        trace = foot_contact_trace(examples.joints[key], fps)
        height, speed = axes[0, column], axes[1, column]
        steps = trace.times[:-1]
        for foot, (name, colour) in enumerate((("left toe", "#c53030"), ("right toe", "#2f855a"))):
            height.plot(trace.times, trace.heights[:, foot], color=colour, lw=1.3, label=name)
            speed.plot(steps, trace.speeds[:, foot], color=colour, lw=1.0, alpha=0.6)
            speed.plot(steps, trace.mean_speeds[:, foot], color=colour, lw=1.6, label=f"{name}, windowed")
        for axis in (height, speed):
            for start in steps[trace.skating_steps]:
                axis.axvspan(start, start + 1 / fps, color="#feb2b2", alpha=0.6, lw=0)
            for frame in keyframes:
                axis.axvline(frame / fps, color="#d69e2e", lw=0.8, ls=":")
            axis.grid(alpha=0.3)
        height.axhline(SKATING_HEIGHT, color="black", lw=0.8, ls="--", label=f"contact height {SKATING_HEIGHT} m")
        speed.axhline(SKATING_SPEED, color="black", lw=0.8, ls="--", label=f"skating speed {SKATING_SPEED} m/s")
        height.set_title(f"{label}: skating ratio {trace.ratio:.3f}", fontsize=10)
        height.set_ylabel("toe height (m)")
        speed.set_ylabel("toe horizontal speed (m/s)")
        speed.set_xlabel(f"time (s, {fps:g} fps); shaded: skating steps, dotted: keyframes")
        height.legend(fontsize=7)
        speed.legend(fontsize=7)
    title = examples.setting.title if examples.setting is not None else ""
    figure.suptitle(f"Foot contact, {title}, clip {examples.clip_name} (first sample of repeat 0)", fontsize=11)
    return _save(figure, path)


def write_plots(results: EvalResults, folder: Path) -> tuple[list[Path], list[str]]:
    """Every figure the run allows, in folder; and a note for each figure left out."""
    from keytween.evaluation.refinement_plot import plot_refinement

    folder.mkdir(parents=True, exist_ok=True)
    written, notes = [], []
    for table in results.tables:
        name = "_".join(part for part in (table.setting.protocol, table.setting.name.replace("=", "")) if part)
        written.append(plot_bars(table, folder / f"bars_{name}.png"))
    sparsity = [table for table in results.tables if table.setting.protocol == "sparsity"]
    if sparsity:
        written.append(plot_sparsity(sparsity, folder / "sparsity.png"))
    examples = results.examples
    if examples.setting is None:
        notes.append("no trajectory-refinement or foot-contact figure: they come from a generation protocol")
        return written, notes
    if examples.trajectory is not None:
        before, after, weights = examples.trajectory
        label = next(
            row.label for table in results.tables for row in table.rows if row.method.key == examples.trajectory_method
        )
        written.append(
            plot_refinement(
                before,
                after,
                weights,
                examples.root_keyframes,
                folder / "refinement.png",
                fps=examples.fps,
                title=f"{label}: last trajectory refinement, clip {examples.clip_name} ({examples.setting.title})",
            )
        )
    else:
        notes.append("no trajectory-refinement figure: no row with trajectory refinement ran")
    wanted = {"imputation": "Imputation only", "full": "Full"}
    available = {key: label for key, label in wanted.items() if key in examples.joints}
    if len(available) == len(wanted):
        written.append(plot_foot_contact(examples, available, folder / "foot_contact.png"))
    else:
        notes.append("no foot-contact figure: it needs the Imputation only and Full rows")
    return written, notes
