"""What `keytween generate` and `keytween edit` share: the sampling, output and solve options, their
checks, the model and its frame rate, a source motion at that rate, the key check and the progress bar."""

from __future__ import annotations

import argparse
import sys

from keytween.commands.bvh_args import bvh_kwargs
from keytween.sampling import SamplingConfig
from keytween.settings.options import add_option, check_options
from keytween.settings.run import GenerateSettings


def add_sampling_arguments(parser: argparse.ArgumentParser) -> None:
    """Options shared by generate and edit."""
    from keytween.defaults import PRECISIONS

    parser.add_argument(
        "--model",
        help="model folder or training run, or a shipped model: default, procedural (the one trained on the "
        "procedural corpus alone), vocabulary (follows more everyday prompts, meets keys less closely between "
        "them; docs/model-card.md)",
    )
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    parser.add_argument(
        "--precision",
        choices=PRECISIONS,
        default="float32",
        help="the network's arithmetic: bfloat16 autocast is faster for many samples on CPUs with AMX and "
        "moves joints by a few cm (keyframes are still met exactly); default float32",
    )
    add_option(parser, SamplingConfig, "guidance_scale", default=None)
    add_option(parser, SamplingConfig, "refinement")
    parser.add_argument("--out", required=True, help="output folder (refused if it exists and is not empty)")
    parser.add_argument(
        "--force", action="store_true", help="replace an earlier output folder (one holding only what keytween writes)"
    )
    parser.add_argument("--video", choices=("mp4", "gif", "none"), default="mp4", help="preview format (default mp4)")
    parser.add_argument("--bvh-units", choices=("m", "cm"), default="m", help="length unit of the BVH files")
    parser.add_argument(
        "--bvh-joint-positions",
        action="store_true",
        help="give every BVH joint position channels, so the file reproduces the motion's joints "
        "exactly (by default the BVH is a rigid skeleton; report.json says how far it is)",
    )
    parser.add_argument(
        "--skeleton",
        metavar="FILE",
        help="the character to animate: a .bvh or .npz of it (its bone lengths; default: measured from full-pose "
        "keyframes, else keytween's body; edit: the source motion's)",
    )
    parser.add_argument(
        "--raw",
        action="store_true",
        help="write the network's decoded joints without the skeleton solve (bones stretch, feet slide; "
        "keyframes are still met as joint points in the NPZ, not in the BVH)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument(
        "--strict",
        action="store_true",
        help="refuse implausible keys (out of reach, above a standing body's reach, under the floor, faster "
        "than a human moves; keytween.plausibility) instead of warning about them",
    )


def check_keys(
    args: argparse.Namespace, keyframes, skeleton, fps: float, length: int | None, text=None, policy=None
) -> list:
    """The plausibility check of the keys (keytween.plausibility.check_keyframes, with the key the solve
    misses: keytween.solve.plausible.check_keys), before any sampling:
    each warning on stderr (the first five), or with --strict the first as an error. text: generation's
    prompt (a jump keeps keys above a standing body's reach); policy: the solve misses implausible keys
    (generation), each warning says which."""
    from keytween.errors import InputError
    from keytween.solve.plausible import check_keys as check_keyframes

    warnings = check_keyframes(keyframes, skeleton, fps, length, text, policy)
    if warnings and args.strict:
        more = f" (and {len(warnings) - 1} more)" if len(warnings) > 1 else ""
        raise InputError(f"implausible keys (--strict): {warnings[0].describe()}{more}")
    for warning in warnings[:5]:
        print(f"warning: {warning.describe()}", file=sys.stderr)
    if len(warnings) > 5:
        print(f"warning: {len(warnings) - 5} more keys like these (report.json lists them all)", file=sys.stderr)
    return warnings


def solve_options(args: argparse.Namespace, editing: bool = False):
    """(skeleton or None, SolveConfig or None for --raw) from the shared options: generation's settings
    (the route on), or an edit's (the source's own path kept)."""
    from keytween.io import load_skeleton
    from keytween.solve import SolveConfig

    skeleton = load_skeleton(args.skeleton, **bvh_kwargs(args)) if args.skeleton else None
    return skeleton, None if args.raw else SolveConfig() if editing else SolveConfig.for_generation()


def solve_report(info, skeleton) -> dict:
    """What report.json says about the skeleton solve of a run."""
    from dataclasses import asdict

    if info.solve is None:
        return {"skeleton_solve": None}
    shape = {"leg_length_m": round(skeleton.leg_length(), 4), "height_m": round(skeleton.height(), 4)}
    return {
        "skeleton_solve": asdict(info.solve),
        "solve_seconds": round(info.solve_seconds, 3),
        "skeleton": shape,
        "interpolation_floor": info.floor_report(),
    }


def sampling_config(args: argparse.Namespace) -> SamplingConfig:
    """The SamplingConfig the shared options ask for: --preset's (generate), with --steps, --guidance-scale,
    --refinement and --falloff (edit) where given."""
    changes = {
        "steps": args.steps,
        "guidance_scale": args.guidance_scale,
        "refinement": args.refinement,
        "falloff": getattr(args, "falloff", None),
    }
    return SamplingConfig.preset(
        getattr(args, "preset", "default"), **{key: value for key, value in changes.items() if value is not None}
    )


def model_fps(args: argparse.Namespace) -> float:
    """The frame rate of --model (or the shipped model), read from its config without loading it."""
    from keytween.checkpoint import checked_settings, read_config, resolve
    from keytween.pipeline import default_model_path

    if args.model is None and not (default_model_path() / "config.json").is_file():
        return 20.0  # load_generator says there is no model
    folder = resolve(default_model_path() if args.model is None else args.model)
    return checked_settings(folder, read_config(folder))[2]


def load_source_motion(path: str, args: argparse.Namespace, frames_note: str):
    """A motion file given to generate or edit, at the model's frame rate (resampled by time, and said so
    on stderr, when the file states another rate)."""
    import sys

    from keytween.io import load_motion_at

    fps = model_fps(args)
    motion, native = load_motion_at(path, fps, **bvh_kwargs(args))
    if native is not None:
        print(
            f"note: {path} is {native:g} fps; resampled by time to the model's {fps:g} fps "
            f"({motion.num_frames} frames; {frames_note} at {fps:g} fps)",
            file=sys.stderr,
        )
    return motion


def check_sampling_arguments(args: argparse.Namespace) -> None:
    """The options generate and edit share, checked against their settings' bounds before anything loads."""
    from keytween.limits import check_device

    check_device(args.device)
    check_options(args, GenerateSettings, ("text", "length", "samples", "seed"))
    check_options(args, SamplingConfig, ("steps", "guidance_scale"))


def load_generator(args: argparse.Namespace):
    """The MotionGenerator for --model (or the shipped model), with a clear message when there is none."""
    from keytween.errors import InputError
    from keytween.pipeline import MotionGenerator, default_model_path

    if args.model is None and not (default_model_path() / "config.json").is_file():
        raise InputError(
            "no model given and no shipped model is installed with this keytween; "
            "train one (keytween train --out RUN) and pass --model RUN"
        )
    return MotionGenerator(args.model, device=args.device, precision=getattr(args, "precision", "float32"))


def progress_bar(quiet: bool, description: str):
    """A tqdm-backed progress callback (or None)."""
    if quiet:
        return None, None
    from tqdm import tqdm

    bar = tqdm(desc=description, unit="step", leave=False)

    def update(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    return update, bar
