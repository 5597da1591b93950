"""`keytween convert IN OUT`: convert a motion between file types."""

from __future__ import annotations

import argparse
from pathlib import Path

from keytween.commands.bvh_args import add_bvh_arguments, bvh_kwargs
from keytween.errors import InputError

SUFFIXES = (".npz", ".bvh", ".npy")


def register(commands: argparse._SubParsersAction) -> None:
    """Add the convert subcommand."""
    parser = commands.add_parser(
        "convert",
        help="convert a motion between .npz, .bvh, HumanML3D feature .npy and joint .npy",
        description="Convert by file type: keytween .npz, HumanML3D features (T, 263) .npy, joints (T, 22, 3) .npy, "
        "BVH. A .bvh input is retargeted onto keytween's 22-joint skeleton (bone directions and a root path scaled "
        "to its legs, the feet turned so a flat foot stands flat; --keep-skeleton keeps the actor's bones); a .bvh "
        "output is that skeleton "
        "(SMPL joint names, T-pose rest, Y up, facing +Z) in the units --units gives. A folder input converts "
        "every motion file under it into the output folder (same relative paths, suffix --format).",
    )
    parser.add_argument("input", help="source file, or a folder of them")
    parser.add_argument("output", help="target file (a folder when the input is one)")
    parser.add_argument(
        "--format",
        choices=("npz", "bvh", "npy"),
        default="npz",
        help="with a folder input: the type of the files written (default npz)",
    )
    parser.add_argument("--workers", type=int, help="with a folder input: processes (default: the cores, at most 8)")
    parser.add_argument(
        "--layout",
        choices=("humanml3d", "absolute"),
        default="humanml3d",
        help="feature layout of .npy feature files (default: humanml3d)",
    )
    parser.add_argument(
        "--to",
        choices=("features", "joints"),
        help="what a .npy output holds (default: the other kind for .npy to .npy, joints otherwise)",
    )
    parser.add_argument(
        "--fps",
        type=float,
        help="frame rate of .npy inputs (default 20, as HumanML3D); "
        "for .bvh inputs, the rate to resample to (default: the file's)",
    )
    parser.add_argument(
        "--units",
        choices=("m", "cm"),
        help="length unit of a .bvh output: metres (default) "
        "or centimetres; BVH files cannot state it, so tell the importing tool",
    )
    parser.add_argument(
        "--floor",
        action="store_true",
        help="put the floor on y=0: the height the planted feet "
        "stand at (their median), as training data is calibrated",
    )
    parser.add_argument(
        "--keep-skeleton",
        action="store_true",
        help="a .bvh input keeps the actor's own bone lengths and feet (default: retargeted onto keytween's skeleton)",
    )
    parser.add_argument("--force", action="store_true", help="overwrite an existing output file")
    add_bvh_arguments(parser, short_names=True)
    parser.set_defaults(handler=run)


def convert_file(source: Path, target: Path, args: argparse.Namespace) -> str:
    """Convert one file; returns the line that says what was written."""
    from keytween.features import FEATURE_DIM, canonicalize
    from keytween.io import load_motion, load_npy, save_motion
    from keytween.motion import Motion
    from keytween.outputs import check_writable_file

    if target.exists() and not args.force:
        raise InputError(f"{target}: already exists (use --force to overwrite)")
    check_writable_file(target)
    if args.units is not None and target.suffix.lower() != ".bvh":
        raise InputError(f"{target}: --units only applies to .bvh outputs")
    if source.suffix.lower() == ".bvh" and not args.keep_skeleton:
        from keytween.bvh import load_bvh

        motion = load_bvh(source, fps=args.fps, retarget=True, **bvh_kwargs(args))
    else:
        motion = load_motion(source, layout=args.layout, fps=args.fps, **bvh_kwargs(args))
    if args.floor:
        motion = Motion(canonicalize(motion.joints, floor=True, fps=motion.fps), motion.fps, motion.text, None)
    kind = args.to
    if kind is None and target.suffix.lower() == ".npy":
        source_is_npy = source.suffix.lower() == ".npy"
        source_is_features = source_is_npy and load_npy(source).shape[-1:] == (FEATURE_DIM,)
        kind = "features" if source_is_npy and not source_is_features else "joints"
    target.parent.mkdir(parents=True, exist_ok=True)
    save_motion(motion, target, kind=kind or "auto", layout=args.layout, units=args.units or "m")
    units = f", lengths in {args.units or 'm'}" if target.suffix.lower() == ".bvh" else ""
    return f"wrote {target} ({motion.num_frames} frames at {motion.fps:g} fps{units})"


def _convert_many(pairs: list[tuple[Path, Path]], args: argparse.Namespace) -> list[str]:
    lines = []
    for source, target in pairs:
        try:
            lines.append(convert_file(source, target, args))
        except InputError as error:
            lines.append(f"error: {error}")
    return lines


def convert_folder(source: Path, target: Path, args: argparse.Namespace) -> int:
    """Convert every motion file under source into target; one line a file, errors counted."""
    import sys

    from keytween.data.corpus import default_workers
    from keytween.parallel import parallel_map

    if target.exists() and not target.is_dir():
        raise InputError(f"{target}: not a folder (a folder input converts into a folder)")
    if target.resolve() == source.resolve() or source.resolve() in target.resolve().parents:
        raise InputError(f"{target}: write the converted files outside the input folder")
    files = sorted(path for path in source.rglob("*") if path.is_file() and path.suffix.lower() in SUFFIXES)
    if not files:
        raise InputError(f"{source}: no .npz, .bvh or .npy files found")
    pairs = [(path, (target / path.relative_to(source)).with_suffix("." + args.format)) for path in files]
    if not args.force:
        existing = [str(out) for _, out in pairs if out.exists()]
        if existing:
            raise InputError(
                f"{existing[0]}: already exists (use --force to overwrite; {len(existing)} files would be)"
            )
    workers = max(1, min(args.workers or default_workers(), len(pairs)))
    chunks = [pairs[i::workers] for i in range(workers)]
    results = list(parallel_map(_convert_many, [(chunk, args) for chunk in chunks], workers))
    lines = [line for part in results for line in part]
    failed = [line for line in lines if line.startswith("error: ")]
    for line in failed:
        print(line, file=sys.stderr)
    print(f"converted {len(lines) - len(failed)} of {len(lines)} files into {target}")
    return 2 if failed else 0


def run(args: argparse.Namespace) -> int:
    """Convert args.input to args.output (a file, or every file of a folder)."""
    from keytween.limits import check_int

    if args.workers is not None:  # refused even where it does not apply: a bad value is a mistake anyway
        check_int(args.workers, "--workers", 1, 1024)
    source, target = Path(args.input), Path(args.output)
    if source.is_dir():
        return convert_folder(source, target, args)
    print(convert_file(source, target, args))
    return 0
