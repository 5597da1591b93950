"""`keytween import-joints IN_DIR OUT_DIR`: make a HumanML3D-format folder from joint arrays and captions."""

from __future__ import annotations

import argparse


def register(commands: argparse._SubParsersAction) -> None:
    """Add the import-joints subcommand."""
    parser = commands.add_parser(
        "import-joints",
        help="make a HumanML3D-format folder from (frames, 22, 3) joint .npy files and captions",
        description="Canonicalise and encode IN_DIR/NAME.npy joint arrays (frames, 22, 3), with captions from "
        "IN_DIR/texts/NAME.txt or a JSON file, into OUT_DIR as a HumanML3D folder (new_joints/, new_joint_vecs/, "
        "texts/, train/val/test.txt by an 80/10/10 name hash, Mean.npy/Std.npy of the train split). Caption tokens "
        "are lowercase words tagged OTHER (no part-of-speech tagger).",
    )
    parser.add_argument("input", metavar="IN_DIR", help="folder of NAME.npy joint arrays (frames, 22, 3), metres, Y up")
    parser.add_argument("output", metavar="OUT_DIR", help="HumanML3D folder to create")
    parser.add_argument(
        "--fps",
        type=float,
        default=20.0,
        help="frame rate of the joint arrays (default 20, as "
        "HumanML3D); kept as it is, so load the folder with the same fps",
    )
    parser.add_argument(
        "--captions",
        metavar="FILE.json",
        help="JSON object mapping clip names to a caption or a "
        "list of captions (default: IN_DIR/texts/NAME.txt, one caption a line)",
    )
    parser.add_argument("--force", action="store_true", help="replace an existing OUT_DIR")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Import args.input into args.output."""
    from keytween.data.humanml3d import import_joints_folder

    splits = import_joints_folder(args.input, args.output, fps=args.fps, captions_file=args.captions, force=args.force)
    counts = ", ".join(f"{len(names)} {split}" for split, names in splits.items())
    print(f"wrote {args.output}: {sum(len(n) for n in splits.values())} clips ({counts}) at {args.fps:g} fps")
    return 0
