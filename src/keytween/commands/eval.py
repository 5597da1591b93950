"""`keytween eval`: the benchmark protocols → results.md, results.csv, results.json, config.json, plots/."""

from __future__ import annotations

import argparse

from keytween.commands.bvh_args import add_bvh_arguments, bvh_kwargs
from keytween.defaults import DEFAULT_SPACING, DEFAULT_STEPS
from keytween.sampling import TIMESTEP_SPACINGS

# The field's multimodality sizes (keytween.evaluation.scoring: FIELD_MM_TEXTS, FIELD_MM_SAMPLES), written
# here too so that `keytween --help` does not import the evaluation.
FIELD_MM_TEXTS = 100
FIELD_MM_SAMPLES = 30
# --quick: the sizes of the budget run.
QUICK = {"samples": 32, "mm_texts": 2}


def register(commands: argparse._SubParsersAction) -> None:
    """Add the eval subcommand."""
    from keytween.evaluation.methods import METHOD_KEYS

    parser = commands.add_parser(
        "eval",
        help="run the benchmark protocols (in-betweening, partial control, sparsity, editing) and write tables",
        description="Evaluate every method row on the same test clips, keyframes and seeds; write results.md and "
        "results.csv (a table per protocol, a row per method, mean ± 95% interval over repeats), results.json, "
        "config.json and plots/.",
    )
    parser.add_argument(
        "--protocol",
        default="all",
        help="inbetween, partial, sparsity, edit, a comma-separated list, or all "
        "(default); or real: keys every 2 s from real captures (--data bvh:PATH), scored against the capture "
        "(--samples: windows of clips, N or all, default 32, drawn evenly across content groups)",
    )
    _add_size_arguments(parser)
    parser.add_argument(
        "--doc",
        help="a Markdown page whose section between the 'keytween eval: begin' and "
        "'end' comments is replaced by this run's results.md (e.g. docs/results.md)",
    )
    parser.add_argument("--out", required=True, help="output folder (refused if it is not empty, unless --force)")
    parser.add_argument(
        "--force", action="store_true", help="write into a non-empty folder (replaces an earlier run's files only)"
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue a run stopped part-way in --out: the units (one setting in one repeat) it finished, "
        "kept in OUT/units, are read instead of made again (those of other settings or models are made anew)",
    )
    _add_model_arguments(parser)
    parser.add_argument(
        "--methods", default="all", help=f"rows to run, comma-separated: {', '.join(METHOD_KEYS)} (default all)"
    )
    parser.add_argument("--steps", type=int, default=DEFAULT_STEPS, help=f"DDIM steps (default {DEFAULT_STEPS})")
    parser.add_argument(
        "--timestep-spacing",
        default=DEFAULT_SPACING,
        choices=TIMESTEP_SPACINGS,
        help=f"where the steps lie (default {DEFAULT_SPACING}; leading: the default until session 10)",
    )
    parser.add_argument("--data", default="builtin", help="data source whose test split is used (default builtin)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the clips, keyframes and generation (default 0)")
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    parser.add_argument(
        "--workers",
        default="auto",
        help="processes that share the work, one setting of one repeat at a time, the torch threads split between "
        "them; the tables are the same whatever the number (default auto: on a CPU one per thread keytween would "
        "use, as far as memory allows at 2.5 GiB each; on a GPU 1)",
    )
    parser.add_argument(
        "--baseline-model",
        help="with --protocol real: a second model scored beside --model (e.g. the procedural-only one)",
    )
    parser.add_argument(
        "--split",
        choices=("test", "all"),
        help="with --protocol real: the clips scored, the source's test split (default) or all its clips "
        "(a capture never trained on); a HumanML3D folder without split files is all test",
    )
    parser.add_argument(
        "--window-stride",
        type=float,
        metavar="SECONDS",
        help="with --protocol real: a clip longer than a window (9.8 s) is scored as windows starting this many "
        "seconds apart (default: the window's length, no overlap)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_bvh_arguments(parser)
    parser.set_defaults(handler=run)


def _add_size_arguments(parser: argparse.ArgumentParser) -> None:
    """How much the run measures: clips, repeats, multimodality, the budget run."""
    parser.add_argument(
        "--samples",
        help="test clips per repeat: all (the whole test split, the field's protocol; "
        "the default), a multiple of 32, or fewer than 32 (--quick: 32)",
    )
    parser.add_argument("--repeats", type=int, default=3, help="repeats, each with new clips and keyframes (default 3)")
    parser.add_argument(
        "--mm-texts",
        type=int,
        help="captions per repeat that get --mm-samples motions more per "
        f"row, for MModality (default {FIELD_MM_TEXTS}, the field's; --quick: {QUICK['mm_texts']}; "
        "0: not measured)",
    )
    parser.add_argument(
        "--mm-samples",
        type=int,
        default=FIELD_MM_SAMPLES,
        help=f"motions per caption for MModality (default {FIELD_MM_SAMPLES}: the field's)",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"the budget run: {QUICK['samples']} clips per repeat "
        f"and {QUICK['mm_texts']} MModality captions unless given (every column kept; the FID floor "
        "column states what that size costs); more than 2 h on 2 cores (docs/results.md): --resume continues it",
    )


def _add_model_arguments(parser: argparse.ArgumentParser) -> None:
    """The models and the evaluator a run uses."""
    parser.add_argument(
        "--model", help="the main model: a folder, or a shipped model (default, procedural, vocabulary)"
    )
    parser.add_argument("--locg-model", help="a model trained with --no-global-guidance, for the LocG row")
    parser.add_argument("--glog-model", help="a model trained with --no-local-guidance, for the GloG row")
    parser.add_argument("--evaluator", help="evaluator folder, or a shipped one: default (= procedural), mix")


def _model_paths(args: argparse.Namespace, methods: tuple[str, ...]) -> dict[str, str | None]:
    """The models the selected rows need, by role (None: the shipped main model); ablation rows whose
    model is not given are left out by the runner, with a note."""
    from keytween.evaluation.methods import method
    from keytween.pipeline import default_model_path

    needed = {method(key).model for key in methods} - {None}
    given = {"main": args.model, "locg": args.locg_model, "glog": args.glog_model}
    wanted = [role for role in ("main", "locg", "glog") if role in needed and (role == "main" or given[role])]
    paths = {role: given[role] for role in wanted}
    if "main" in paths and paths["main"] is None and not (default_model_path() / "config.json").is_file():
        from keytween.errors import InputError

        raise InputError("no --model given and no shipped model is installed; pass --model RUN")
    return paths


def load_resources(data: str, paths: dict[str, str | None], evaluator: str | None, device: str) -> tuple:
    """The test split, the Generators by role and the Evaluator: what the run (and each --workers
    process) works with."""
    from keytween.data import sources
    from keytween.evaluator import Evaluator
    from keytween.pipeline import MotionGenerator

    generators = {}
    for role, path in paths.items():  # first: a wrong ablation model is refused before the data loads
        generators[role] = MotionGenerator(path, device=device)
        _check_ablation(role, generators[role])
    loaded_evaluator = Evaluator.load(evaluator, device=device)
    return sources.load_source(data, "test"), generators, loaded_evaluator


# The guidance pathways each role's model must have: (local, global).
ABLATION_SWITCHES = {"locg": (True, False), "glog": (False, True)}
ABLATION_FLAGS = {"locg": "--no-global-guidance", "glog": "--no-local-guidance"}


def _check_ablation(role: str, generator) -> None:
    """An ablation row's model must be the ablation: LocG without global guidance, GloG without local."""
    if role not in ABLATION_SWITCHES:
        return
    from keytween.errors import InputError

    config = generator.loaded.model_config
    if (config.local_guidance, config.global_guidance) != ABLATION_SWITCHES[role]:
        raise InputError(
            f"{generator.loaded.path}: --{role}-model needs a model trained with {ABLATION_FLAGS[role]}, but this "
            f"one has local guidance {'on' if config.local_guidance else 'off'} and global guidance "
            f"{'on' if config.global_guidance else 'off'}"
        )


# What one eval worker process holds (models, evaluator, test split): 2.1 GB resident measured with the
# shipped model, the two ablation models and the built-in test split.
WORKER_MEMORY = int(2.5 * 2**30)


def choose_workers(value: str, device: str) -> int:
    """--workers: a whole number >= 1, or auto (on a CPU one per torch thread, as far as the available
    memory allows; on a GPU 1, since the processes would share the one device)."""
    from keytween.errors import InputError

    if value != "auto":
        try:
            workers = int(value)
        except ValueError:
            raise InputError(f"--workers must be a whole number or auto, got '{value}'") from None
        if not 1 <= workers <= 1024:
            raise InputError(f"--workers must be at least 1 and at most 1024, got {workers}")
        return workers
    if device != "cpu":
        return 1
    import torch

    available = _available_memory()
    by_memory = torch.get_num_threads() if available is None else available // WORKER_MEMORY
    return max(1, min(torch.get_num_threads(), by_memory))


def _available_memory() -> int | None:
    """MemAvailable of /proc/meminfo in bytes (None where there is none)."""
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


# The options of the other protocols, which the real-data protocol does not read.
NOT_REAL = ("repeats", "methods", "mm_texts", "mm_samples", "locg_model", "glog_model", "evaluator", "workers", "doc")


def command_line(args: argparse.Namespace) -> str:
    """The keytween eval command that reruns this evaluation, every option spelled out."""
    import shlex

    parts = ["keytween", "eval"]
    for option in (
        "protocol",
        "samples",
        "repeats",
        "steps",
        "timestep_spacing",
        "seed",
        "methods",
        "mm_texts",
        "mm_samples",
        "data",
        "model",
        "locg_model",
        "glog_model",
        "baseline_model",
        "split",
        "window_stride",
        "evaluator",
        "device",
        "workers",
        "out",
        "doc",
    ):
        value = getattr(args, option, None)
        if args.protocol == "real" and option in NOT_REAL:
            continue  # options the real-data protocol does not use
        if value is not None:
            parts += [f"--{option.replace('_', '-')}", str(value)]
    return " ".join(shlex.quote(part) for part in parts)


def _check_document(path: str) -> None:
    """--doc must be a page with the section markers (checked before the run, not after hours of it)."""
    from keytween.errors import InputError
    from keytween.evaluation.report import DOC_BEGIN, DOC_END

    try:
        page = open(path, encoding="utf-8").read()
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(f"--doc {path}: cannot read it ({error})") from None
    if page.count(DOC_BEGIN) != 1 or page.count(DOC_END) != 1 or page.index(DOC_BEGIN) > page.index(DOC_END):
        raise InputError(f"--doc {path}: needs one '{DOC_BEGIN}' line and, after it, one '{DOC_END}' line")


def run_real(args: argparse.Namespace) -> int:
    """The real-data protocol (keytween.evaluation.real)."""
    import time

    from keytween.bvh import BvhOptions
    from keytween.commands.sampling_options import progress_bar
    from keytween.data.sources import load_source, parse_source
    from keytween.errors import InputError
    from keytween.evaluation.real import RealConfig, evaluate_real, markdown, write_real_report
    from keytween.evaluation.report import check_output_folder
    from keytween.limits import check_device
    from keytween.pipeline import MotionGenerator

    started = time.perf_counter()
    check_device(args.device)
    check_counts(args)
    if parse_source(args.data).kind == "builtin":
        raise InputError("--protocol real scores against real captures: give --data bvh:PATH (or humanml3d:PATH)")
    args.samples = args.samples or "32"
    args.split = args.split or "test"
    config = RealConfig(
        samples=None if args.samples == "all" else _whole_number(args.samples, "--samples", "or all"),
        seed=args.seed,
        steps=args.steps,
        timestep_spacing=args.timestep_spacing,
        window_stride_s=args.window_stride,
    )
    folder = check_output_folder(args.out, args.force)
    options = BvhOptions(**{key: value for key, value in bvh_kwargs(args).items()})
    items = load_source(args.data, args.split, options, whole_clips=True)
    if not items:
        raise InputError(
            f"{args.data}: no {args.split} clips" + (" (--split all scores every clip)" if args.split == "test" else "")
        )
    generators = {"main": MotionGenerator(args.model, device=args.device)}
    if args.baseline_model:
        generators["baseline"] = MotionGenerator(args.baseline_model, device=args.device)
    given = {"main": args.model or "default", "baseline": args.baseline_model}
    titles = {role: f"keytween ({_model_title(given[role])})" for role in generators}
    progress, bar = progress_bar(args.quiet, "eval real")

    try:
        results = evaluate_real(items, generators, config, progress)
    finally:
        if bar is not None:
            bar.close()
    results["command"] = command_line(args)
    results["data"] = args.data
    results["split"] = args.split
    results["models"] = {role: str(generator.loaded.path) for role, generator in generators.items()}
    results["total_seconds"] = round(time.perf_counter() - started, 2)
    files = write_real_report(results, folder, titles)
    print(markdown(results, titles))
    print(f"wrote {len(files)} files to {folder} in {results['total_seconds']:.1f} s")
    return 0


def _model_title(model: str) -> str:
    """A model's name in the tables: a shipped model's name or the folder's (a checkpoint's with its run's)."""
    from pathlib import Path

    path = Path(model)
    if path.name.startswith("ckpt-") and path.parent.name:
        return f"{path.parent.name}/{path.name}"
    return path.name


def _whole_number(text: str, option: str, alternative: str = "") -> int:
    try:
        return int(text)
    except ValueError:
        from keytween.errors import InputError

        raise InputError(
            f"{option} must be a whole number{' ' + alternative if alternative else ''}, got '{text}'"
        ) from None


def check_counts(args: argparse.Namespace) -> None:
    """Refuse repeats, steps, seeds and MModality sizes outside what a run can do (a billion repeats
    would run for ever)."""
    from keytween.limits import MAX_SEED, MAX_STEPS, check_int

    check_int(args.repeats, "--repeats", 1, 1000)
    check_int(args.steps, "--steps", 1, MAX_STEPS)
    check_int(args.seed, "--seed", 0, MAX_SEED)
    if args.mm_texts is not None:
        check_int(args.mm_texts, "--mm-texts", 0, 100_000)
    check_int(args.mm_samples, "--mm-samples", 1, 1000)


def resolve_sizes(args: argparse.Namespace) -> None:
    """--samples, --mm-texts as the run uses them: given, or --quick's, or the field's (samples 'all')."""
    if args.samples is None:
        args.samples = str(QUICK["samples"]) if args.quick else "all"
    if args.samples != "all":
        args.samples = str(_whole_number(args.samples, "--samples"))
    args.mm_texts_chosen = args.mm_texts is not None
    if args.mm_texts is None:
        args.mm_texts = QUICK["mm_texts"] if args.quick else FIELD_MM_TEXTS


def run(args: argparse.Namespace) -> int:
    """Evaluate as asked and write the results."""
    if args.protocol == "real":
        return run_real(args)
    import functools
    import time

    from keytween import __version__
    from keytween.commands.sampling_options import progress_bar
    from keytween.errors import InputError
    from keytween.evaluation import EvalConfig, run_evaluation
    from keytween.evaluation.methods import parse_methods
    from keytween.evaluation.protocols import eligible_clips, parse_protocols
    from keytween.evaluation.report import update_document, write_report
    from keytween.evaluator import default_evaluator_path
    from keytween.limits import check_device
    from keytween.metrics_embedding import R_PRECISION_BATCH, R_PRECISION_TOP_K

    started = time.perf_counter()
    for option, value in (("--split", args.split), ("--window-stride", args.window_stride)):
        if value is not None:
            raise InputError(f"{option} applies to --protocol real only (the other protocols use the test split)")
    check_device(args.device)
    check_counts(args)
    workers = choose_workers(args.workers, args.device)
    resolve_sizes(args)
    whole_split = args.samples == "all"
    sizes = {
        "protocols": parse_protocols(args.protocol),
        "repeats": args.repeats,
        "seed": args.seed,
        "steps": args.steps,
        "timestep_spacing": args.timestep_spacing,
        "methods": parse_methods(args.methods),
        "mm_samples": args.mm_samples,
    }
    # The sizes are checked before anything loads ('all' stands for as many clips as the captions need).
    mm_texts = lambda samples: args.mm_texts if args.mm_texts_chosen else min(args.mm_texts, samples)  # noqa: E731
    checked = max(R_PRECISION_BATCH, args.mm_texts) if whole_split else int(args.samples)
    EvalConfig(samples=checked, whole_split=whole_split, mm_texts=mm_texts(checked), **sizes)
    folder = _output_folder(args)
    if args.doc:
        _check_document(args.doc)
    paths = _model_paths(args, sizes["methods"])
    load = functools.partial(load_resources, args.data, paths, args.evaluator, args.device)
    items, generators, evaluator = load()
    samples = len(eligible_clips(items)) if whole_split else int(args.samples)
    if samples < R_PRECISION_TOP_K + 1:
        raise InputError(
            f"--samples all: the test split has {samples} clips of 40+ frames; the evaluation needs at "
            f"least {R_PRECISION_TOP_K + 1}"
        )
    config = EvalConfig(samples=samples, whole_split=whole_split, mm_texts=mm_texts(samples), **sizes)
    models = {role: str(generator.loaded.path) for role, generator in generators.items()}
    progress, bar = progress_bar(args.quiet, "eval")

    try:
        results = run_evaluation(
            config, items, generators, evaluator, progress, workers=workers, load=load, units_folder=folder / "units"
        )
    finally:
        if bar is not None:
            bar.close()
    run_info = {
        "command": command_line(args),
        "arguments": {key: value for key, value in vars(args).items() if key not in ("handler", "command")},
        "data": args.data,
        "models": models,
        "evaluator": args.evaluator or f"shipped ({default_evaluator_path()})",
        "device": args.device,
        "keytween_version": __version__,
        "total_seconds": round(time.perf_counter() - started, 2),
        "workers": results.workers,
    }
    files = write_report(results, folder, run_info)
    if args.doc:
        print(f"updated the evaluation section of {update_document(args.doc, folder / 'results.md')}")
    _print_summary(results)
    print(f"wrote {len(files)} files to {folder} in {run_info['total_seconds']:.1f} s")
    return 0


def _output_folder(args: argparse.Namespace):
    """--out, checked (--resume: a non-empty folder is taken; without it an earlier run's units go)."""
    import shutil

    from keytween.evaluation.report import check_output_folder

    folder = check_output_folder(args.out, args.force or args.resume)
    if not args.resume and (folder / "units").is_dir():
        shutil.rmtree(folder / "units")  # an earlier run's units: --force replaces them
    return folder


def _print_summary(results) -> None:
    """The tables' sizes, the run's notes and the evaluator's sanity check, one line each."""
    for table in results.tables:
        print(f"{table.setting.title}: {len(table.rows)} rows")
    for note in results.notes:
        print(f"note: {note}")
    if results.retrieval is not None:
        print(f"evaluator sanity: {results.retrieval.describe('real test')}")
