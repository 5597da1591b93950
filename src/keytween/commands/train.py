"""`keytween train`: train the denoiser on a data source (resumable, DDP under torchrun)."""

from __future__ import annotations

import argparse
from pathlib import Path

from keytween.commands.bvh_args import add_bvh_arguments
from keytween.errors import InputError
from keytween.units import scale_of


def register(commands: argparse._SubParsersAction) -> None:
    """Add the train subcommand."""
    from keytween.data.sources import SOURCE_HELP
    from keytween.model import MODEL_SIZES

    parser = commands.add_parser(
        "train",
        help="train a model (resumable; DDP under torchrun)",
        description="Train keytween's denoiser. Checkpoints go to RUN_DIR as they are written; --resume continues "
        "exactly where the last checkpoint left off. Under `torchrun --nproc_per_node N -m keytween train ...` "
        "each process trains on its own batches with DDP (gloo on CPU, NCCL on GPU).",
    )
    parser.add_argument(
        "--data",
        action="append",
        metavar="SOURCE",
        help=f"data source: {SOURCE_HELP} (default builtin); repeat it to mix sources, each drawn "
        "with probability weight / sum of weights (default weight 1)",
    )
    parser.add_argument("--out", required=True, metavar="RUN_DIR", help="run folder (checkpoints, logs, TensorBoard)")
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    parser.add_argument("--resume", action="store_true", help="continue the run in RUN_DIR from its last checkpoint")
    parser.add_argument("--steps", type=int, help="total optimizer steps (default 6000)")
    parser.add_argument("--batch-size", type=int, help="clips per step and process (default 32)")
    parser.add_argument("--lr", type=float, help="peak learning rate (default 4e-4)")
    parser.add_argument("--seed", type=int, help="seed of every random choice (default 0)")
    parser.add_argument(
        "--size",
        choices=tuple(MODEL_SIZES),
        default="default",
        help="model size, keytween.model.MODEL_SIZES (default: default)",
    )
    parser.add_argument("--no-local-guidance", action="store_true", help="ablation: no frame-wise keyframe input")
    parser.add_argument("--no-global-guidance", action="store_true", help="ablation: no keyframe Transformer token")
    parser.add_argument(
        "--interpolation",
        action="store_true",
        help="condition on the keys' interpolation and add a learned share of it to the output (with --init-from: "
        "added to the initial model, starting at zero)",
    )
    parser.add_argument(
        "--interpolation-lr-scale",
        type=float,
        help="the interpolation pathway's learning rate as a multiple of --lr (default 1)",
    )
    parser.add_argument("--checkpoint-every", type=int, help="steps between checkpoints (default 250)")
    parser.add_argument("--val-every", type=int, help="steps between validation losses (default 250)")
    parser.add_argument("--time-limit", type=float, metavar="MINUTES", help="stop (with a checkpoint) after this long")
    parser.add_argument("--velocity-weight", type=float, help="weight of the velocity loss term (default 1.0)")
    parser.add_argument("--keep-checkpoints", type=int, help="checkpoints kept in RUN_DIR (default 2)")
    parser.add_argument(
        "--ema-decay",
        type=float,
        help="decay of the exported EMA weights (default 0.999; it warms "
        "up as min(decay, (1 + n) / (10 + n)) after n steps)",
    )
    parser.add_argument("--warmup-steps", type=int, help="learning-rate warm-up steps (default 200)")
    parser.add_argument(
        "--init-from",
        metavar="MODEL",
        help="fine-tune: start from this model's weights, "
        "normalizer, settings (model folder, checkpoint or run; 'shipped': keytween's)",
    )
    parser.add_argument("--no-tensorboard", action="store_true", help="do not write TensorBoard scalars")
    parser.add_argument("--force", action="store_true", help="train into a non-empty RUN_DIR that holds no run")
    add_bvh_arguments(parser)
    parser.set_defaults(handler=run)


def _check_resume_settings(run_dir: Path, overrides: dict, model_config) -> None:
    """Refuse settings that differ from the run's saved ones (only --steps may change on --resume)."""
    from keytween.checkpoint import latest_checkpoint, read_config

    checkpoint = latest_checkpoint(run_dir) if run_dir.is_dir() else None
    if checkpoint is None:
        raise InputError(f"{run_dir}: nothing to resume (no checkpoint yet)")
    saved = read_config(checkpoint)

    def same(key: str, value: object) -> bool:
        stored = saved["train"].get(key)
        if key == "data":
            stored = [stored] if isinstance(stored, str) else stored
            return stored == list(value)
        return stored == value

    differing = [
        f"--{key.replace('_', '-')}" for key, value in overrides.items() if key != "steps" and not same(key, value)
    ]
    from keytween.model import ModelConfig

    if not saved["train"].get("init_from") and ModelConfig.from_dict(saved["model"]) != model_config:
        differing.append("the model size or ablation switches")
    if differing:
        raise InputError(
            f"--resume continues the run with its saved settings; {', '.join(differing)} differ from them "
            "(only --steps may change)"
        )


def run(args: argparse.Namespace) -> int:
    """Train as asked and print where the run is."""
    from keytween.model import ModelConfig
    from keytween.training import TrainConfig, Trainer

    init_from = args.init_from
    if init_from == "shipped":
        from keytween.pipeline import default_model_path

        init_from = str(default_model_path())
    overrides = _overrides(args, init_from)
    _check_arguments(args, overrides, init_from)
    config = TrainConfig(**overrides)
    model_config = ModelConfig.of_size(
        args.size,
        local_guidance=not args.no_local_guidance,
        global_guidance=not args.no_global_guidance,
        interpolation=args.interpolation,
    )
    if args.resume:
        _check_resume_settings(Path(args.out), overrides, model_config)
    trainer = Trainer(
        args.out,
        config,
        model_config,
        device=args.device,
        resume=args.resume,
        tensorboard=not args.no_tensorboard,
        force=args.force,
    )
    if trainer.distributed.main:
        for split, sources in trainer.data_summary.items():
            for name, figures in sources.items():
                print(
                    f"{split}: {name}: {figures['clips']} clips, {figures['hours']:.2f} h, "
                    f"{figures['captions']} captions",
                    flush=True,
                )
    result = trainer.run(time_limit=None if args.time_limit is None else args.time_limit * 60)
    if trainer.distributed.main:
        last = f"{result.losses[-1]:.4f}" if result.losses else "n/a"
        val = "n/a" if result.val_loss is None else f"{result.val_loss:.4f}"
        print(
            f"trained steps {result.start_step}..{result.end_step} in {result.seconds:.0f} s "
            f"(last loss {last}, validation loss {val}); checkpoints in {result.run_dir}"
        )
    return 0


def _overrides(args: argparse.Namespace, init_from: str | None) -> dict:
    """The TrainConfig fields the command line sets (the others keep TrainConfig's defaults)."""
    given = {
        "data": None if args.data is None else tuple(args.data),
        "steps": args.steps,
        "ema_decay": args.ema_decay,
        "warmup_steps": args.warmup_steps,
        "init_from": init_from,
        "bvh_preset": args.bvh_preset,
        "bvh_mapping": args.bvh_mapping,
        "bvh_scale": scale_of(args.bvh_scale),
        "batch_size": args.batch_size,
        "learning_rate": args.lr,
        "seed": args.seed,
        "checkpoint_every": args.checkpoint_every,
        "val_every": args.val_every,
        "velocity_weight": args.velocity_weight,
        "keep_checkpoints": args.keep_checkpoints,
        "interpolation_lr_scale": args.interpolation_lr_scale,
    }
    return {key: value for key, value in given.items() if value is not None}


def _check_arguments(args: argparse.Namespace, overrides: dict, init_from: str | None) -> None:
    """Refuse bad settings (InputError, one line) before any data is read or any file written."""
    import math

    from keytween.limits import MAX_BATCH_SIZE, MAX_SEED, check_device, check_float, check_int
    from keytween.outputs import check_writable_folder

    check_writable_folder(args.out, "--out")
    check_device(args.device)
    for key in ("steps", "batch_size", "checkpoint_every", "val_every", "keep_checkpoints"):
        if key in overrides:
            high = {"batch_size": MAX_BATCH_SIZE, "steps": 100_000_000}.get(key)  # 10^8 steps: a year at 3 steps/s
            check_int(overrides[key], f"--{key.replace('_', '-')}", 1, high)
    if "seed" in overrides:
        check_int(overrides["seed"], "--seed", 0, MAX_SEED)
    if args.time_limit is not None:
        check_float(args.time_limit, "--time-limit", 0, None, low_open=True)
    for key, option in (
        ("learning_rate", "--lr"),
        ("velocity_weight", "--velocity-weight"),
        ("interpolation_lr_scale", "--interpolation-lr-scale"),
    ):
        if key in overrides and not (math.isfinite(overrides[key]) and overrides[key] >= 0):
            raise InputError(f"{option} must be a finite number of at least 0, got {overrides[key]}")
    for key, option, bound in (("learning_rate", "--lr", 1.0), ("velocity_weight", "--velocity-weight", 1e4)):
        if overrides.get(key, 0.0) > bound:  # AdamW overflows float32 at --lr 1e308; such weights make NaN
            raise InputError(f"{option} must be at most {bound:g}, got {overrides[key]:g}")
    if overrides.get("interpolation_lr_scale", 1.0) > 1e4:
        raise InputError(f"--interpolation-lr-scale must be at most 10000, got {overrides['interpolation_lr_scale']}")
    if overrides.get("learning_rate") == 0:
        raise InputError("--lr must be above 0")
    if "warmup_steps" in overrides and overrides["warmup_steps"] < 0:
        raise InputError("--warmup-steps must be at least 0")
    if "ema_decay" in overrides and not 0.0 <= overrides["ema_decay"] < 1.0:
        raise InputError(f"--ema-decay must be in [0, 1), got {overrides['ema_decay']}")
    if init_from is not None and (args.size != "default" or args.no_local_guidance or args.no_global_guidance):
        raise InputError("--init-from takes the model's settings from MODEL; drop --size and the ablation switches")
    if args.data:
        from keytween.data.sources import parse_source

        for spec in args.data:
            parse_source(spec)  # a bad source is refused before any data is read
