"""`keytween convert IN OUT`: convert a motion between file types."""

from __future__ import annotations

import argparse
from pathlib import Path

from keytween.errors import InputError

# The names keytween.bvh.PRESETS knows, repeated here so that `keytween --help` need not import torch.
BVH_PRESETS = ("cmu", "lafan1", "mixamo", "keytween", "bandai")


def register(commands: argparse._SubParsersAction) -> None:
    """Add the convert subcommand."""
    parser = commands.add_parser(
        "convert", help="convert a motion between .npz, .bvh, HumanML3D feature .npy and joint .npy",
        description="Convert by file type: keytween .npz, HumanML3D features (T, 263) .npy, joints (T, 22, 3) .npy, "
        "BVH. A .bvh input is retargeted onto keytween's 22-joint skeleton; a .bvh output is that skeleton "
        "(SMPL joint names, T-pose rest, Y up, facing +Z) in the units --units gives.",
    )  # fmt: skip
    parser.add_argument("input", help="source file")
    parser.add_argument("output", help="target file")
    parser.add_argument("--layout", choices=("humanml3d", "absolute"), default="humanml3d",
                        help="feature layout of .npy feature files (default: humanml3d)")  # fmt: skip
    parser.add_argument("--to", choices=("features", "joints"), help="what a .npy output holds "
                        "(default: the other kind for .npy to .npy, joints otherwise)")  # fmt: skip
    parser.add_argument("--fps", type=float, help="frame rate of .npy inputs (default 20, as HumanML3D); "
                        "for .bvh inputs, the rate to resample to (default: the file's)")  # fmt: skip
    parser.add_argument("--preset", choices=BVH_PRESETS, help="joint names of a .bvh input "
                        "(default: detected from the names)")  # fmt: skip
    parser.add_argument("--mapping", metavar="MAP.json", help='JSON mapping of our joints to a .bvh input\'s, '
                        'e.g. {"pelvis": "Hips", ...}; overrides --preset entries')  # fmt: skip
    parser.add_argument("--units", choices=("m", "cm"), help="length unit of a .bvh output: metres (default) "
                        "or centimetres; BVH files cannot state it, so tell the importing tool")  # fmt: skip
    parser.add_argument("--floor", action="store_true", help="put the lowest joint on y=0, as HumanML3D does")
    parser.add_argument("--force", action="store_true", help="overwrite an existing output file")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Convert args.input to args.output."""
    from keytween.features import FEATURE_DIM, canonicalize
    from keytween.io import load_motion, load_npy, save_motion
    from keytween.motion import Motion

    source, target = Path(args.input), Path(args.output)
    if target.exists() and not args.force:
        raise InputError(f"{target}: already exists (use --force to overwrite)")
    if args.units is not None and target.suffix.lower() != ".bvh":
        raise InputError(f"{target}: --units only applies to .bvh outputs")
    motion = load_motion(source, layout=args.layout, fps=args.fps, preset=args.preset, mapping=args.mapping)
    if args.floor:
        motion = Motion(canonicalize(motion.joints, floor=True), motion.fps, motion.text, None)
    kind = args.to
    if kind is None and target.suffix.lower() == ".npy":
        source_is_npy = source.suffix.lower() == ".npy"
        source_is_features = source_is_npy and load_npy(source).shape[-1:] == (FEATURE_DIM,)
        kind = "features" if source_is_npy and not source_is_features else "joints"
    save_motion(motion, target, kind=kind or "auto", layout=args.layout, units=args.units or "m")
    units = f", lengths in {args.units or 'm'}" if target.suffix.lower() == ".bvh" else ""
    print(f"wrote {target} ({motion.num_frames} frames at {motion.fps:g} fps{units})")
    return 0
