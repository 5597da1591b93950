"""The benchmark (`keytween eval`, docs/evaluation.md): protocols, method rows, metrics over repeats, reports.

Three names, three jobs: keytween.evaluation (this package) runs the benchmark; keytween.metrics holds
the metric functions it and the reports call (keyframe errors, skating, FID, ...); keytween.evaluator
is the learned text/motion network whose embeddings FID, R-precision and SS Similarity are taken on.

    results = run_evaluation(EvalConfig(protocols=("inbetween",), samples=32, repeats=3),
                             load_source("builtin", "test"), {"main": MotionGenerator(None)}, Evaluator.load())
    write_report(results, "eval-out", {"data": "builtin"})

Submodules: protocols (clips, keyframes, seeds), methods (rows, the linear baseline), scoring (the
metrics of a row, mean ± 95% interval), config (EvalConfig: what a run runs), runner (run_evaluation),
report and plots.
"""

from keytween.evaluation.config import EvalConfig
from keytween.evaluation.methods import METHOD_KEYS, METHODS, Method, linear_interpolation
from keytween.evaluation.protocols import PROTOCOLS, SPARSITY_LEVELS, parse_protocols
from keytween.evaluation.report import check_output_folder, write_report
from keytween.evaluation.runner import EvalResults, run_evaluation
from keytween.evaluation.scoring import METRICS, Summary, summarize

__all__ = [
    "METHODS", "METHOD_KEYS", "METRICS", "PROTOCOLS", "SPARSITY_LEVELS", "EvalConfig", "EvalResults", "Method",
    "Summary", "check_output_folder", "linear_interpolation", "parse_protocols", "run_evaluation", "summarize",
    "write_report",
]  # fmt: skip
