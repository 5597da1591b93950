"""Writing a run: results.md (tables shaped like the paper's), results.csv, results.json, config.json, plots/.

A folder that already holds a run is overwritten only file by file: config.json lists what the run
wrote, and a forced rerun removes those files and nothing else, so a user's own files stay.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import re
from pathlib import Path

from keytween.errors import InputError
from keytween.evaluation.protocols import PROTOCOL_DESCRIPTIONS, PROTOCOL_TITLES
from keytween.evaluation.runner import EvalResults, TableResult
from keytween.evaluation.scoring import METRIC_BY_KEY, METRICS, Summary, r_precision_batch
from keytween.files import read_json
from keytween.metrics_embedding import R_PRECISION_BATCH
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
        record = read_json(folder / "config.json")
    except InputError:
        return []
    if not isinstance(record, dict) or record.get("written_by") != WRITER:
        return []
    root = folder.resolve()
    paths = [(folder / name) for name in record.get("files", []) if isinstance(name, str)]
    return [path for path in paths if path.resolve().parent in (root, root / PLOTS) and path.is_file()]


# ------------------------------------------------------------------------------------------- cells
def _number(value: float, decimals: int) -> str:
    return f"{value:.{decimals}f}"


NOT_MEASURED = "—"
PAPER_ROW = "*vs the paper*"


def cell(summary: Summary, decimals: int) -> str:
    """'mean ± half-width', 'mean ± n/a' with one repeat, or '—' where the row has no such value."""
    if math.isnan(summary.mean):
        return NOT_MEASURED
    interval = "n/a" if summary.ci95 is None else _number(summary.ci95, decimals)
    return f"{_number(summary.mean, decimals)} ± {interval}"


def column_label(key: str, samples: int) -> str:
    """A metric's table header, with the R-precision batch when it is not the field's 32."""
    metric = METRIC_BY_KEY[key]
    label = f"{metric.label} {metric.arrow}"
    batch = r_precision_batch(samples)
    if key.startswith("r_precision") and batch < R_PRECISION_BATCH:
        label += f" (batch {batch})"
    if key == "fid_floor":
        label += f" ({samples} clips)"
    return label


def markdown_table(table: TableResult, samples: int) -> str:
    """One table: a row per method, a column per metric; its first row says how each column's definition
    stands to the paper's (Metric.paper)."""
    header = ["Method", *(column_label(key, samples) for key in table.metrics)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines.append("| " + " | ".join([PAPER_ROW, *(f"*{METRIC_BY_KEY[key].paper}*" for key in table.metrics)]) + " |")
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
        "→ closer to the Real row; — not measured for that row. Every row of a table saw the same clips, "
        "captions, keyframes and seeds.",
        f"- {PAPER_ROW} (each table's first row): how the column's definition stands to the paper's table. "
        "`= SOURCE`: that source's code, the field's variant (docs/evaluation.md, Field variants); `ours: …`: "
        "keytween's own variant, beside the field's; `evaluator differs`: a learned metric on keytween's "
        "evaluator, not comparable in value; `not in the paper`: keytween's own measure. Every column is "
        f"measured on {run.get('data', '?')} data, not the paper's HumanML3D at 30 fps, so even an `=` column "
        "is comparable in definition, not in value.",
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
            record = {
                "protocol": table.setting.protocol,
                "setting": table.setting.name,
                "method": row.method.key,
                "label": row.label,
                "samples": results.config.samples,
                "repeats": results.config.repeats,
            }
            for metric in METRICS:
                summary = row.summary(metric.key) if metric.key in table.metrics else None
                if summary is not None and not math.isnan(summary.mean):
                    record[metric.key] = repr(summary.mean)
                    record[f"{metric.key}_ci95"] = "n/a" if summary.ci95 is None else repr(summary.ci95)
                else:
                    record[metric.key] = record[f"{metric.key}_ci95"] = ""
            rows.append(record)
    return rows


def _finite(value: float | None) -> float | None:
    """JSON has no NaN: a value a row does not have is null."""
    return None if value is None or math.isnan(value) else value


def _json(results: EvalResults) -> dict:
    tables = []
    for table in results.tables:
        rows = []
        for row in table.rows:
            values = {}
            for key in table.metrics:
                summary = row.summary(key)
                values[key] = {
                    "mean": _finite(summary.mean),
                    "ci95": _finite(summary.ci95),
                    "per_repeat": [_finite(value) for value in summary.values],
                }
            rows.append(
                {
                    "method": row.method.key,
                    "label": row.label,
                    "model": row.method.model,
                    "refinement": row.method.refinement,
                    "paper_row": row.method.paper_row,
                    "values": values,
                }
            )
        tables.append(
            {
                "protocol": table.setting.protocol,
                "setting": table.setting.name,
                "title": table.setting.title,
                "metrics": list(table.metrics),
                "rows": rows,
            }
        )
    record = {
        "tables": tables,
        "notes": results.notes,
        "paper_comparison": {metric.key: metric.paper for metric in METRICS},
    }
    if results.retrieval is not None:
        check = results.retrieval
        record["evaluator_sanity"] = {
            "clips": check.clips,
            "own_captions": check.own.tolist(),
            "shuffled_captions": check.shuffled.tolist(),
            "chance": check.chance.tolist(),
        }
    return record


def write_report(results: EvalResults, folder: str | Path, run: dict) -> list[Path]:
    """Write the run into folder (replacing an earlier run's files only); returns the files written.

    run: what the library cannot know, for config.json and the header: the command line, the data
    source, model and evaluator paths, the device.
    """
    from keytween.extras import require

    require("plots", "the evaluation report's plots")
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
    seconds = {
        f"{table.setting.protocol}{'/' + table.setting.name if table.setting.name else ''}/{row.method.key}": round(
            row.seconds, 2
        )
        for table in results.tables
        for row in table.rows
    }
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


# ------------------------------------------------------------------------------- a page's section
DOC_BEGIN = "<!-- keytween eval: begin (written by keytween eval --doc; edits here are replaced) -->"
DOC_END = "<!-- keytween eval: end -->"


def update_document(document: str | Path, results_md: str | Path) -> Path:
    """Replace the section between DOC_BEGIN and DOC_END of a Markdown page with a run's results.md (its
    headings one level down, its links made relative to the page); the rest of the page stays."""
    document, results_md = Path(document), Path(results_md)
    try:
        page = document.read_text()
    except OSError as error:
        raise InputError(f"{document}: cannot read it ({error.strerror})") from None
    if page.count(DOC_BEGIN) != 1 or page.count(DOC_END) != 1 or page.index(DOC_BEGIN) > page.index(DOC_END):
        raise InputError(f"{document}: needs one '{DOC_BEGIN}' line and, after it, one '{DOC_END}' line")
    prefix = Path(os.path.relpath(results_md.parent.resolve(), document.parent.resolve())).as_posix()
    body = results_md.read_text()
    body = re.sub(r"^(#+) ", r"#\1 ", body, flags=re.MULTILINE)
    body = re.sub(r"\]\((?!https?:|/|#)([^)]+)\)", lambda match: f"]({prefix}/{match.group(1)})", body)
    head, rest = page.split(DOC_BEGIN)
    _, tail = rest.split(DOC_END)
    document.write_text(f"{head}{DOC_BEGIN}\n\n{body.strip()}\n\n{DOC_END}{tail}")
    return document
