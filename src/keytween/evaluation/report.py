"""Writing a run: results.md (tables shaped like the paper's), results.csv, results.json, config.json, plots/.

A folder that already holds a run is overwritten only file by file: config.json lists what the run
wrote, and a forced rerun removes those files and nothing else, so a user's own files stay.
"""

from __future__ import annotations

import csv
import json
import logging
from pathlib import Path

from keytween.evaluation.protocols import PROTOCOL_DESCRIPTIONS, PROTOCOL_TITLES
from keytween.evaluation.runner import EvalResults, TableResult
from keytween.evaluation.scoring import METRIC_BY_KEY, METRICS, Summary, r_precision_batch
from keytween.metrics import R_PRECISION_BATCH
from keytween.outputs import check_folder

logger = logging.getLogger(__name__)
WRITER = "keytween eval"
RESULT_FILES = ("results.md", "results.csv", "results.json", "config.json")
PLOTS = "plots"


def check_output_folder(folder: str | Path, force: bool) -> Path:
    """Refuse an existing non-empty folder unless force is set, or one that cannot be written (checked
    before any work); with force the report replaces only the files its earlier run wrote there."""
    return check_folder(folder, force, ours=None)


def _previous_outputs(folder: Path) -> list[Path]:
    """The files an earlier run wrote into folder (from its config.json), to replace."""
    try:
        record = json.loads((folder / "config.json").read_text())
    except (OSError, ValueError):
        return []
    if not isinstance(record, dict) or record.get("written_by") != WRITER:
        return []
    root = folder.resolve()
    paths = [(folder / name) for name in record.get("files", []) if isinstance(name, str)]
    return [path for path in paths if path.resolve().parent in (root, root / PLOTS) and path.is_file()]


# ------------------------------------------------------------------------------------------- cells
def _number(value: float, decimals: int) -> str:
    return f"{value:.{decimals}f}"


def cell(summary: Summary, decimals: int) -> str:
    """'mean ± half-width', or 'mean ± n/a' with one repeat."""
    interval = "n/a" if summary.ci95 is None else _number(summary.ci95, decimals)
    return f"{_number(summary.mean, decimals)} ± {interval}"


def column_label(key: str, samples: int) -> str:
    """A metric's table header, with the R-precision batch when it is not the field's 32."""
    metric = METRIC_BY_KEY[key]
    label = f"{metric.label} {metric.arrow}"
    batch = r_precision_batch(samples)
    if key.startswith("r_precision") and batch < R_PRECISION_BATCH:
        label += f" (batch {batch})"
    return label


def markdown_table(table: TableResult, samples: int) -> str:
    """One table: a row per method, a column per metric."""
    header = ["Method", *(column_label(key, samples) for key in table.metrics)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in table.rows:
        cells = [cell(row.summary(key), METRIC_BY_KEY[key].decimals) for key in table.metrics]
        lines.append("| " + " | ".join([row.label, *cells]) + " |")
    return "\n".join(lines)


def _markdown(results: EvalResults, run: dict, plots: list[Path], plot_notes: list[str], folder: Path) -> str:
    config = results.config
    repeats = "1 repeat (no interval: n/a)" if config.repeats == 1 else f"{config.repeats} repeats"
    lines = [
        "# keytween evaluation",
        "",
        f"`{run.get('command', 'keytween eval')}`",
        "",
        f"- data: {run.get('data', '?')} test split, {results.reference_clips} clips of 40+ frames (cropped to "
        f"{config.max_frames}); {config.samples} clips per repeat, {repeats}, seed {config.seed}",
        f"- sampling: {config.steps} DDIM steps, guidance scale {config.guidance_scale:g} (edits: "
        f"{config.edit_guidance_scale:g}, {config.fixed_point_iters} fixed-point iterations), trajectory refinement "
        f"in the last {config.refine_fraction:.0%} of the steps",
        f"- models: {', '.join(f'{role} = {path}' for role, path in run.get('models', {}).items()) or 'none'}; "
        f"evaluator: {run.get('evaluator', '?')}",
        "- cells: mean ± half-width of the 95% t-interval over the repeats; ↓ lower is better, ↑ higher, "
        "→ closer to the Real row. Every row of a table saw the same clips, captions, keyframes and seeds.",
        "- config.json holds everything needed to rerun and the wall time; results.csv and results.json the "
        "same numbers unrounded, results.json also per repeat.",
    ]
    notes = results.notes + plot_notes
    if notes:
        lines += ["", "Notes:", "", *(f"- {note}" for note in notes)]
    if results.retrieval is not None:
        lines += ["", "Evaluator sanity:", "", f"- {results.retrieval.describe('real test')}"]
    protocol = None
    for table in results.tables:
        setting = table.setting
        if setting.protocol != protocol:
            protocol = setting.protocol
            lines += ["", f"## {PROTOCOL_TITLES[protocol]}", "", PROTOCOL_DESCRIPTIONS[protocol]]
        if setting.name:
            lines += ["", f"### {setting.name}"]
        lines += ["", markdown_table(table, config.samples)]
    if plots:
        lines += ["", "## Figures", ""]
        lines += [f"![{path.stem}]({path.relative_to(folder).as_posix()})" for path in plots]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------- csv, json
def _csv_rows(results: EvalResults) -> list[dict]:
    rows = []
    for table in results.tables:
        for row in table.rows:
            record = {"protocol": table.setting.protocol, "setting": table.setting.name,
                      "method": row.method.key, "label": row.label, "samples": results.config.samples,
                      "repeats": results.config.repeats}  # fmt: skip
            for metric in METRICS:
                if metric.key in table.metrics:
                    summary = row.summary(metric.key)
                    record[metric.key] = repr(summary.mean)
                    record[f"{metric.key}_ci95"] = "n/a" if summary.ci95 is None else repr(summary.ci95)
                else:
                    record[metric.key] = record[f"{metric.key}_ci95"] = ""
            rows.append(record)
    return rows


def _json(results: EvalResults) -> dict:
    tables = []
    for table in results.tables:
        rows = []
        for row in table.rows:
            values = {}
            for key in table.metrics:
                summary = row.summary(key)
                values[key] = {"mean": summary.mean, "ci95": summary.ci95, "per_repeat": list(summary.values)}
            rows.append({"method": row.method.key, "label": row.label, "model": row.method.model,
                         "refinement": row.method.refinement, "paper_row": row.method.paper_row,
                         "values": values})  # fmt: skip
        tables.append({"protocol": table.setting.protocol, "setting": table.setting.name,
                       "title": table.setting.title, "metrics": list(table.metrics), "rows": rows})  # fmt: skip
    record = {"tables": tables, "notes": results.notes}
    if results.retrieval is not None:
        check = results.retrieval
        record["evaluator_sanity"] = {"clips": check.clips, "own_captions": check.own.tolist(),
                                      "shuffled_captions": check.shuffled.tolist(),
                                      "chance": check.chance.tolist()}  # fmt: skip
    return record


def write_report(results: EvalResults, folder: str | Path, run: dict) -> list[Path]:
    """Write the run into folder (replacing an earlier run's files only); returns the files written.

    run: what the library cannot know, for config.json and the header: the command line, the data
    source, model and evaluator paths, the device.
    """
    from keytween.evaluation.plots import write_plots

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for path in _previous_outputs(folder):
        path.unlink()
    plots, plot_notes = write_plots(results, folder / PLOTS)
    (folder / "results.md").write_text(_markdown(results, run, plots, plot_notes, folder))
    rows = _csv_rows(results)
    with open(folder / "results.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (folder / "results.json").write_text(json.dumps(_json(results), indent=2) + "\n")
    files = [folder / name for name in RESULT_FILES] + plots
    seconds = {f"{table.setting.protocol}{'/' + table.setting.name if table.setting.name else ''}/{row.method.key}":
               round(row.seconds, 2) for table in results.tables for row in table.rows}  # fmt: skip
    record = {
        "written_by": WRITER,
        **run,
        "config": results.config_dict(),
        "wall_seconds": round(results.seconds, 2),
        "generation_seconds": seconds,
        "reference_clips": results.reference_clips,
        "clips_per_repeat": results.clips,
        "notes": results.notes + plot_notes,
        "files": [path.relative_to(folder).as_posix() for path in files],
    }
    (folder / "config.json").write_text(json.dumps(record, indent=2) + "\n")
    return files
