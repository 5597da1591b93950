"""`keytween plot refinement --before A --after B --out fig.png`: figures about motions."""

from __future__ import annotations

import argparse
from pathlib import Path

from keytween.errors import InputError


def register(commands: argparse._SubParsersAction) -> None:
    """Add the plot subcommand and its figures."""
    parser = commands.add_parser(
        "plot",
        help="draw a figure (.png) about motions: refinement",
        description="Draw a figure about motions as a .png.",
    )
    figures = parser.add_subparsers(dest="figure", metavar="FIGURE", required=True)
    refinement = figures.add_parser(
        "refinement",
        help="the root path before and after trajectory refinement, and the per-frame correction",
        description="Left: the root path on the ground seen from above, before and after refinement, with the "
        "keyframes (those stored in the --after file, else in --before) marked. Right: the per-frame correction, "
        "after - before, per dimension.",
    )
    refinement.add_argument("--before", required=True, metavar="MOTION", help="the motion before refinement")
    refinement.add_argument("--after", required=True, metavar="MOTION", help="the motion after refinement")
    refinement.add_argument("--out", required=True, metavar="FIG.png", help="output .png file")
    refinement.add_argument("--input-fps", type=float, help="frame rate of .npy inputs (default 20)")
    refinement.add_argument("--force", action="store_true", help="overwrite an existing output file")
    refinement.set_defaults(handler=run_refinement)


def run_refinement(args: argparse.Namespace) -> int:
    """Plot the refinement of args.before into args.after."""
    from keytween.commands.render import load_inputs
    from keytween.evaluation.refinement_plot import plot_refinement

    target = Path(args.out)
    if target.exists() and not args.force:
        raise InputError(f"{target}: already exists (use --force to overwrite)")
    before, after = load_inputs([args.before, args.after], args.input_fps)
    if before.num_frames != after.num_frames or before.fps != after.fps:
        raise InputError(
            f"--before has {before.num_frames} frames at {before.fps:g} fps and --after "
            f"{after.num_frames} at {after.fps:g} fps; they must match"
        )
    keyframes = after.keyframes if after.keyframes is not None else before.keyframes
    frames = keyframes.frames if keyframes is not None else []
    plot_refinement(before.joints[:, 0], after.joints[:, 0], None, frames, target, fps=after.fps)
    print(f"wrote {target} ({after.num_frames} frames at {after.fps:g} fps, {len(frames)} keyframes)")
    return 0
