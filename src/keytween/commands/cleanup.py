"""`keytween cleanup IN OUT`: the skeleton solve for a motion from elsewhere (rigid bones, planted feet,
smoothed, exact to the keyframes you give)."""

from __future__ import annotations

import argparse

from keytween.commands.bvh_args import add_bvh_arguments, bvh_kwargs
from keytween.settings.options import add_option, check_options
from keytween.settings.run import CleanupSettings


def register(commands: argparse._SubParsersAction) -> None:
    """Add the cleanup subcommand."""
    parser = commands.add_parser(
        "cleanup",
        help="clean up a motion: rigid skeleton, planted feet, smoothed, exact to given keyframes",
        description="Run keytween's skeleton solve on a motion (.npz, .bvh, joint or feature .npy) and write it as "
        ".npz or .bvh: one skeleton whose bones keep their lengths, feet held while in contact and never below "
        "the floor, jitter smoothed (by how noisy the motion is), and every keyframe of --keyframes met exactly "
        "where the skeleton can reach it.",
    )
    parser.add_argument("input", help="the motion to clean (.npz, .bvh, .npy)")
    parser.add_argument("output", help="where to write it (.npz or .bvh)")
    parser.add_argument("--keyframes", metavar="K.json", help="keyframes to meet exactly (world space)")
    parser.add_argument(
        "--skeleton",
        metavar="FILE",
        help="pose this character (a .bvh or .npz of it); default: "
        "the motion's own skeleton, or its median bone lengths",
    )
    add_option(parser, CleanupSettings, "smoothing")
    add_option(parser, CleanupSettings, "max_jerk", metavar="M_PER_S3")
    parser.add_argument("--no-contacts", action="store_true", help="do not plant the feet")
    add_option(parser, CleanupSettings, "floor", metavar="METRES")
    parser.add_argument("--units", choices=("m", "cm"), default="m", help="length unit of a .bvh output")
    parser.add_argument("--force", action="store_true", help="overwrite an existing output file")
    add_bvh_arguments(parser, short_names=True)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Clean args.input into args.output."""
    import sys
    from pathlib import Path

    from keytween.errors import InputError
    from keytween.io import load_motion, load_skeleton, save_motion
    from keytween.keyframe_file import load_keyframes_at
    from keytween.metrics import max_keyframe_error
    from keytween.motion import Motion
    from keytween.outputs import check_writable_file
    from keytween.solve import SolveConfig, solve

    check_options(args, CleanupSettings, ("smoothing", "max_jerk", "floor"))
    source, target = Path(args.input), Path(args.output)
    if target.suffix.lower() not in (".npz", ".bvh"):
        raise InputError(f"{target}: write the cleaned motion as .npz or .bvh")
    if target.exists() and not args.force:
        raise InputError(f"{target}: already exists (use --force to overwrite)")
    check_writable_file(target)
    # A captured body keeps its own pelvis height: a plant its leg cannot hold is let go, not reached by
    # lowering the body (SolveConfig.pelvis_drop).
    config = SolveConfig(
        smoothing=args.smoothing,
        max_jerk=args.max_jerk,
        contacts=not args.no_contacts,
        floor=args.floor,
        pelvis_drop=False,
    )
    motion = load_motion(source, **bvh_kwargs(args))
    keyframes = load_keyframes_at(args.keyframes, motion.fps).keyframes if args.keyframes else None
    if keyframes is not None:
        keyframes.check_length(motion.num_frames)
    skeleton = load_skeleton(args.skeleton, **bvh_kwargs(args)) if args.skeleton else motion.skeletal().skeleton
    # The solve reads the joints alone: the file's own rotations (158 MB at the 100,000-frame limit) go now.
    motion = Motion(motion.joints, motion.fps, motion.text, motion.keyframes, contacts=motion.contacts)
    # A motion that says where its feet are planted (keytween's NPZ) keeps those contacts.
    result = solve(motion.joints, motion.fps, skeleton, keyframes, None, config, motion.contacts)
    cleaned = Motion.from_pose(
        result.rotations, result.root, skeleton, motion.fps, motion.text, keyframes or motion.keyframes, result.contacts
    )
    save_motion(cleaned, target, units=args.units)
    for miss in result.misses[0]:
        print(f"warning: {miss.describe()}", file=sys.stderr)
    met = ""
    if keyframes is not None:
        met = f", keyframe error max {100 * float(max_keyframe_error(cleaned.joints, keyframes)):.4f} cm"
    print(
        f"wrote {target} ({cleaned.num_frames} frames at {cleaned.fps:g} fps, {result.contacts.mean():.0%} of "
        f"foot frames planted{met})"
    )
    return 0
