"""Run the protocols: every method row on the same clips, keyframes and seeds; score each repeat."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from keytween.data import MotionItem
from keytween.errors import InputError
from keytween.evaluation.config import EvalConfig
from keytween.evaluation.making import Examples, keep_example, make, make_many
from keytween.evaluation.methods import EDIT_METHOD_KEYS, EDIT_ONLY_KEYS, SOURCE_LABEL, Method, method
from keytween.evaluation.protocols import (
    PROTOCOL_TITLES,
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
from keytween.evaluation.resume import fingerprint, load_unit, save_unit, weights_digest
from keytween.evaluation.scoring import (
    EDIT_METRICS,
    GENERATION_METRICS,
    UNWRITABLE,
    EmbeddingCache,
    Reference,
    Summary,
    method_notes,
    multimodality_of,
    score,
    summarize,
    unwritable_notes,
)
from keytween.evaluator import RetrievalCheck, retrieval_check

if TYPE_CHECKING:
    pass

logger = logging.getLogger(__name__)
Progress = Callable[[int, int], None]
# Multimodality is measured where the paper reports its text metrics (its main table and partial control):
# every caption costs mm_samples more motions per row.
MULTIMODALITY_PROTOCOLS: tuple[str, ...] = ("inbetween", "partial")


@dataclass
class RowResult:
    """One table row: the method and each metric's value in each repeat."""

    method: Method
    label: str
    values: dict[str, list[float]] = field(default_factory=dict)
    seconds: float = 0.0  # time spent making its motions, over all repeats
    unwritable: int = 0  # its motions no rigid skeleton fits (no BVH), over all repeats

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
class EvalResults:
    """Everything a run measured."""

    config: EvalConfig
    tables: list[TableResult]
    notes: list[str]
    clips: list[list[str]]  # per repeat, the test clips used
    reference_clips: int
    examples: Examples
    seconds: float
    workers: int = 1  # processes that ran the units
    # The evaluator's sanity on the whole eligible test split: R-precision top-1..3 of the real clips
    # against their own captions and against shuffled ones, and chance (evaluator.retrieval_check).
    retrieval: RetrievalCheck | None = None

    def config_dict(self) -> dict:
        """The config as plain JSON values."""
        return {key: list(value) if isinstance(value, tuple) else value for key, value in asdict(self.config).items()}


def _rows(config: EvalConfig, setting: Setting, generators: dict) -> tuple[list[Method], list[str]]:
    """The rows this setting runs, and a note for each selected row left out."""
    keys = [k for k in config.methods if (k in EDIT_METHOD_KEYS if setting.is_edit else k not in EDIT_ONLY_KEYS)]
    rows, notes = [], []
    for key in keys:
        row = method(key)
        if row.model is not None and row.model not in generators:
            notes.append(f"{row.label}: left out, no '{row.model}' model given")
            continue
        rows.append(row)
    return rows, notes


Plan = tuple[Setting, list[Method]]


def has_multimodality(setting: Setting, config: EvalConfig) -> bool:
    """Whether the setting's table measures multimodality."""
    return config.mm_texts > 0 and setting.protocol in MULTIMODALITY_PROTOCOLS


def metrics_for(setting: Setting, config: EvalConfig) -> tuple[str, ...]:
    """The columns of a setting's table."""
    if setting.is_edit:
        return EDIT_METRICS
    return tuple(key for key in GENERATION_METRICS if key != "multimodality" or has_multimodality(setting, config))


def _plans(config: EvalConfig, generators: dict) -> tuple[list[Plan], list[str]]:
    """The settings that have rows to run, with their rows, and the notes on what was left out."""
    settings = settings_for(config.protocols, config.sparsity_levels)
    planned = [(setting, *_rows(config, setting, generators)) for setting in settings]
    notes = sorted({note for _, _, setting_notes in planned for note in setting_notes})
    empty = [setting for setting, rows, _ in planned if not rows]
    notes += [f"{setting.title}: left out, none of the selected rows applies" for setting in empty]
    return [(setting, rows) for setting, rows, _ in planned if rows], notes


@dataclass(frozen=True)
class _Unit:
    """One setting in one repeat: the unit of work a process runs (all its rows, so ground-truth segments
    are embedded once for every row)."""

    repeat: int
    plan: int  # index into the plans
    example: bool  # keep its first sample of every row for the figures


@dataclass
class _UnitResult:
    unit: _Unit
    values: list[dict[str, float]]  # per row, in the plan's order
    seconds: list[float]
    examples: Examples | None


class _Work:
    """What every unit needs, loaded once per process: the clips, the models, the evaluator, the plans."""

    def __init__(
        self,
        config: EvalConfig,
        items: list[MotionItem],
        generators: dict,
        evaluator,
        real_embeddings: np.ndarray | None = None,
    ) -> None:
        self.config, self.items, self.generators, self.evaluator = config, items, generators, evaluator
        self.clips = eligible_clips(items, config.max_frames)
        self.fps = self.clips[0].fps if self.clips else 20.0
        self.plans, self.notes = _plans(config, generators)
        self.real_embeddings = real_embeddings
        self._repeats: dict[int, tuple[list[Clip], list[int], Reference]] = {}

    def draw(self, repeat: int) -> tuple[list[Clip], list[int]]:
        """The repeat's clips and generation seeds."""
        return draw_clips(self.items, self.clips, self.config.samples, repeat_generator(self.config.seed, repeat))

    def fid_reference(self) -> np.ndarray:
        """The embeddings of every eligible test clip (computed once)."""
        if self.real_embeddings is None:
            self.real_embeddings = self.evaluator.encode_motions([clip.joints for clip in self.clips], self.fps)
        return self.real_embeddings

    def reference(self, repeat: int) -> tuple[list[Clip], list[int], Reference]:
        """The repeat's clips, seeds and what its rows are scored against (computed once per repeat)."""
        if repeat not in self._repeats:
            drawn, seeds = self.draw(repeat)
            text_embeddings = self.evaluator.encode_texts([clip.text for clip in drawn])
            clip_embeddings = self.evaluator.encode_motions([clip.joints for clip in drawn], self.fps)
            batching_seed = int(np.random.SeedSequence([self.config.seed, repeat]).generate_state(1)[0])
            reference = Reference(self.fid_reference(), text_embeddings, clip_embeddings, batching_seed)
            self._repeats[repeat] = (drawn, seeds, reference)
        return self._repeats[repeat]

    def run(self, unit: _Unit, tick: Callable[..., None] | None = None) -> _UnitResult:
        """Make every row's motions for the unit's samples and score them."""
        config = self.config
        drawn, seeds, reference = self.reference(unit.repeat)
        setting, rows = self.plans[unit.plan]
        keyframe_rng = setting_generator(config.seed, unit.repeat, setting)
        tasks = [
            Task(clip, draw_keyframes(setting, clip.joints, keyframe_rng), seed)
            for clip, seed in zip(drawn, seeds, strict=True)
        ]
        cache = EmbeddingCache(self.evaluator)
        examples = Examples(setting=setting, fps=self.fps) if unit.example else None
        values, seconds = [], []
        for row in rows:
            started = time.perf_counter()
            motions = []
            for index, task in enumerate(tasks):
                joints, info = make(row, task, setting, self.generators, config)
                motions.append(joints)
                if examples is not None and index == 0:
                    keep_example(examples, row, task, joints, info)
                if tick is not None:
                    tick()
            row_values = score(cache, motions, tasks, reference, setting.is_edit)
            if has_multimodality(setting, config):
                row_values["multimodality"] = self._multimodality(row, tasks, reference, tick)
            seconds.append(time.perf_counter() - started)
            values.append(row_values)
        return _UnitResult(unit, values, seconds, examples)

    def _multimodality(
        self, row: Method, tasks: list[Task], reference: Reference, tick: Callable[..., None] | None
    ) -> float:
        """The row's multimodality over the first mm_texts tasks (NaN for the Real row: one motion a caption)."""
        if row.key == "real":
            return math.nan
        config, groups = self.config, []
        for task in tasks[: config.mm_texts]:
            seed = int(np.random.SeedSequence([task.seed, 1]).generate_state(1)[0] % (2**31 - 1))
            groups.append(make_many(row, Task(task.clip, task.keyframes, seed), self.generators, config))
            if tick is not None:
                tick(config.mm_samples)
        return multimodality_of(self.evaluator, groups, self.fps, reference)


def run_evaluation(
    config: EvalConfig,
    items: list[MotionItem],
    generators: dict,
    evaluator,
    progress: Progress | None = None,
    workers: int = 1,
    load: Callable[[], tuple[list[MotionItem], dict, object]] | None = None,
    units_folder: Path | None = None,
) -> EvalResults:
    """Run config's protocols on test items with generators ({'main'|'locg'|'glog': MotionGenerator}) and score
    each row with the evaluator; rows whose model is missing are left out with a note.

    With workers > 1 the units (one setting in one repeat) run in that many processes, each of which
    calls `load` (picklable, no arguments) once for its own (items, generators, evaluator). Every unit
    draws its clips, keyframes and seeds from (seed, repeat, setting), so the tables are the same as
    from one process. units_folder: each finished unit is kept there, and a unit kept there by a run of
    the same settings, models and evaluator is read instead of made (evaluation.resume)."""
    started = time.perf_counter()
    if not isinstance(workers, int) or workers < 1:
        raise InputError(f"--workers must be a whole number >= 1, got {workers}")
    if workers > 1 and load is None:
        raise ValueError("workers > 1 needs `load`, which each worker process calls for its models and data")
    work = _Work(config, items, generators, evaluator)
    _check_work(work, generators, config)
    mm_tables = " and ".join(PROTOCOL_TITLES[protocol] for protocol in MULTIMODALITY_PROTOCOLS)
    notes = work.notes + method_notes(config, len(work.clips), mm_tables)
    tables = [
        TableResult(
            setting,
            metrics_for(setting, config),
            [RowResult(row, SOURCE_LABEL if setting.is_edit and row.key == "real" else row.label) for row in rows],
        )
        for setting, rows in work.plans
    ]
    example_plan = next((i for i, (setting, _) in enumerate(work.plans) if not setting.is_edit), None)
    units = [
        _Unit(repeat, plan, repeat == 0 and plan == example_plan)
        for repeat in range(config.repeats)
        for plan in range(len(work.plans))
    ]
    counts = {
        plan: config.samples * len(rows) + _multimodal_motions(config, setting, rows)
        for plan, (setting, rows) in enumerate(work.plans)
    }
    total, done = sum(counts[unit.plan] for unit in units), 0

    def tick(count: int = 1) -> None:
        nonlocal done
        done += count
        if progress is not None:
            progress(done, total)

    tick(0)  # the total, before the first unit ends
    finished = _run_units(work, units, counts, workers, load, tick, units_folder)
    examples = Examples(fps=work.fps)
    for result in sorted(finished, key=lambda result: (result.unit.repeat, result.unit.plan)):
        for row, values, seconds in zip(tables[result.unit.plan].rows, result.values, result.seconds, strict=True):
            for key, value in values.items():
                if key == UNWRITABLE:  # a count (scoring._bvh_keyframe_error), not a column
                    row.unwritable += int(value)
                    continue
                row.values.setdefault(key, []).append(value)
            row.seconds += seconds
        if result.examples is not None:
            examples = result.examples
    notes += unwritable_notes(tables, config.samples * config.repeats)
    used = [[clip.name for clip in work.draw(repeat)[0]] for repeat in range(config.repeats)]
    eligible = {clip.name for clip in work.clips}
    retrieval = retrieval_check(evaluator, [item for item in items if item.name in eligible], rng=config.seed)
    return EvalResults(
        config, tables, notes, used, len(work.clips), examples, time.perf_counter() - started, workers, retrieval
    )


def _run_units(
    work: _Work, units: list[_Unit], counts: dict[int, int], workers: int, load, tick, units_folder: Path | None
) -> list[_UnitResult]:
    """Every unit's result: read from units_folder where a matching one is kept there, else made (in
    `workers` processes) and kept there as it ends."""
    digests = {} if units_folder is None else _fingerprints(work)
    finished, pending = [], []
    for unit in units:
        kept = None if units_folder is None else load_unit(units_folder, unit.repeat, unit.plan, digests[unit.plan])
        if kept is None:
            pending.append(unit)
        else:
            finished.append(_UnitResult(unit, *kept))
            tick(counts[unit.plan])

    def keep(result: _UnitResult) -> None:
        if units_folder is not None:
            unit = result.unit
            save_unit(
                units_folder, unit.repeat, unit.plan, digests[unit.plan], result.values, result.seconds, result.examples
            )

    workers = min(workers, len(pending))  # more processes than units would only load the models
    if workers == 1:
        for unit in pending:
            finished.append(work.run(unit, tick))
            keep(finished[-1])
    elif pending:
        work.fid_reference()  # embedded here once instead of in every worker
        finished += _run_in_processes(pending, counts, work, workers, load, tick, keep)
    return finished


def _fingerprints(work: _Work) -> dict[int, str]:
    """What the units of each plan depend on (evaluation.resume.fingerprint): the run's settings, the
    plan's setting and rows, and the weights of the models and of the evaluator, each digested once."""
    models = {role: weights_digest(g.loaded.model, g.normalizer) for role, g in work.generators.items()}
    evaluator = weights_digest(work.evaluator, work.evaluator.normalizer)
    config = asdict(work.config)
    return {
        plan: fingerprint(config, setting, [row.key for row in rows], models, evaluator)
        for plan, (setting, rows) in enumerate(work.plans)
    }


def _check_work(work: _Work, generators: dict, config: EvalConfig) -> None:
    """Refuse a run that cannot be made: no clip long enough, a model at another frame rate or too short
    for the clips, no row whose models are given."""
    if not work.clips:
        raise InputError("the test split has no clip long enough to evaluate")
    for role, generator in generators.items():
        if abs(generator.fps - work.fps) > 1e-6:
            raise InputError(
                f"the {role} model works at {generator.fps:g} fps and the test data is at {work.fps:g} fps"
            )
        if generator.max_frames < config.max_frames:
            raise InputError(
                f"the {role} model makes at most {generator.max_frames} frames; evaluate with "
                f"max_frames <= {generator.max_frames}"
            )
    if not work.plans:
        raise InputError("no method row can run: give the models the selected rows need")


# ------------------------------------------------------------------------------------ worker processes
_worker: _Work | None = None


def _start_worker(load: Callable, config: EvalConfig, real_embeddings: np.ndarray, threads: int) -> None:
    import torch

    from keytween.parallel import exit_with_parent

    global _worker
    exit_with_parent()  # a killed `keytween eval` leaves no workers behind
    torch.set_num_threads(threads)
    items, generators, evaluator = load()
    _worker = _Work(config, items, generators, evaluator, real_embeddings)


def _run_unit(unit: _Unit) -> _UnitResult:
    assert _worker is not None, "worker not started"
    return _worker.run(unit)


def _run_in_processes(
    units: list[_Unit],
    counts: dict[int, int],
    work: _Work,
    workers: int,
    load: Callable,
    tick: Callable[[int], None],
    keep: Callable[[_UnitResult], None],
) -> list[_UnitResult]:
    """Run the units in `workers` spawned processes, the costliest first (edits cost about five
    generations), splitting this process's torch threads between them."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    import torch

    cost = lambda unit: counts[unit.plan] * (5 if work.plans[unit.plan][0].is_edit else 1)  # noqa: E731
    threads = max(1, torch.get_num_threads() // workers)
    context = multiprocessing.get_context("spawn")
    arguments = (load, work.config, work.fid_reference(), threads)
    pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_start_worker, initargs=arguments)
    try:
        pending = {pool.submit(_run_unit, unit): unit for unit in sorted(units, key=cost, reverse=True)}
        finished: list[_UnitResult] = []
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                finished.append(future.result())  # a worker's error is raised here, as it was raised there
                keep(finished[-1])
                tick(counts[pending.pop(future).plan])
        return finished
    except BrokenProcessPool as error:
        raise InputError(
            f"an eval worker process died ({error}); it may have run out of memory: rerun with fewer --workers"
        ) from error
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _multimodal_motions(config: EvalConfig, setting: Setting, rows: list[Method]) -> int:
    """The motions a setting's rows make for multimodality in one repeat."""
    if not has_multimodality(setting, config):
        return 0
    return config.mm_texts * config.mm_samples * sum(row.key != "real" for row in rows)
