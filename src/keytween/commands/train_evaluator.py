"""`keytween train-evaluator`: train the contrastive text-motion evaluator behind FID, R-precision and SS Similarity."""

from __future__ import annotations

import argparse

from keytween.errors import InputError


def register(commands: argparse._SubParsersAction) -> None:
    """Add the train-evaluator subcommand."""
    from keytween.data.sources import SOURCE_HELP

    parser = commands.add_parser(
        "train-evaluator",
        help="train the learned evaluator (FID, R-precision, SS Similarity)",
        description="Train TMR-style text and motion encoders on a data source's train split, validating on its "
        "val split each epoch (metrics.jsonl), and save them in OUT (config.json, evaluator.safetensors, "
        "normalizer.safetensors). Ends with R-precision on the test split against own and shuffled captions.",
    )
    parser.add_argument(
        "--data",
        action="append",
        metavar="SOURCE",
        help=f"data source: {SOURCE_HELP} (default builtin); repeat it to train on several "
        "(every clip of each, whatever its weight)",
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="evaluator folder to write")
    parser.add_argument("--steps", type=int, help="optimizer steps (default 800: about 9 min on one free CPU core)")
    parser.add_argument("--batch-size", type=int, help="clip-caption pairs per step (default 64)")
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    parser.add_argument("--seed", type=int, help="seed of every random choice (default 0)")
    parser.add_argument("--force", action="store_true", help="replace an evaluator already in DIR")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Train, save, and print the retrieval sanity figures."""
    from keytween.data.sources import load_sources
    from keytween.evaluator import CONFIG_FILE, METRICS_FILE, EvaluatorConfig, retrieval_check, train_evaluator
    from keytween.limits import MAX_BATCH_SIZE, MAX_SEED, check_device, check_int
    from keytween.outputs import check_writable_folder

    out = check_writable_folder(args.out, "--out")
    if ((out / CONFIG_FILE).exists() or (out / METRICS_FILE).exists()) and not args.force:
        raise InputError(f"{out}: holds an evaluator already (use --force to replace it)")
    if args.steps is not None:
        check_int(args.steps, "--steps", 1, 100_000_000)  # 10^8 steps: a year at 3 steps/s
    if args.batch_size is not None:
        check_int(args.batch_size, "--batch-size", 1, MAX_BATCH_SIZE)
    if args.seed is not None:
        check_int(args.seed, "--seed", 0, MAX_SEED)
    check_device(args.device)
    if args.data:
        from keytween.data.sources import parse_source

        for spec in args.data:
            parse_source(spec)  # a bad source is refused before any data is read
    overrides = {"steps": args.steps, "batch_size": args.batch_size, "seed": args.seed}
    specs = args.data or ["builtin"]
    config = EvaluatorConfig(
        data=" + ".join(specs), **{key: value for key, value in overrides.items() if value is not None}
    )
    items = {split: load_sources(specs, split)[0] for split in ("train", "val")}
    result = train_evaluator(items, out, config, device=args.device)
    print(
        f"trained the evaluator for {config.steps} steps in {result.seconds:.0f} s "
        f"(last loss {result.losses[-1]:.3f}); saved in {out}"
    )
    test = load_sources(specs, "test")[0] or items["val"]
    split = "test" if test is not items["val"] else "val"
    try:
        check = retrieval_check(result.evaluator, test, rng=config.seed)
    except InputError as error:  # the evaluator is saved; a split too small to rank in is no failure of it
        print(f"no retrieval check on the {split} split: {error}")
        return 0
    print(check.describe(split))
    return 0
