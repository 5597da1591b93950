"""`keytween demo`: the main job on the example keyframe file shipped with keytween."""

from __future__ import annotations

import argparse

from keytween.settings.options import add_option
from keytween.settings.run import GenerateSettings


def example_path():
    """The example keyframe file inside the package."""
    from importlib import resources

    return resources.files("keytween").joinpath("examples/walk_pick_sit.json")


def register(commands: argparse._SubParsersAction) -> None:
    """Add the demo subcommand."""
    parser = commands.add_parser(
        "demo",
        help="generate from the shipped example keyframes (NPZ, BVH, MP4)",
        description="Run keytween generate on the example keyframe file shipped with "
        "keytween, with the shipped model, and write NPZ, BVH, MP4 and report.json.",
    )
    parser.add_argument(
        "--out",
        default="out/demo",
        help="output folder (default out/demo; an earlier output is replaced, another folder refused)",
    )
    add_option(parser, GenerateSettings, "samples", default=3)
    parser.add_argument("--model", help="model folder (default: the shipped model)")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Generate from the example and say where the files are."""
    from keytween.cli import main

    example = str(example_path())
    print(f"keytween demo: generating from {example}")
    command = ["generate", "--keyframes", example, "--samples", str(args.samples), "--out", args.out, "--force"]
    if args.model:
        command += ["--model", args.model]
    return main(command)
