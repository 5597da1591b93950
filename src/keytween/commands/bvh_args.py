"""The options every command that reads BVH files takes: --bvh-preset, --bvh-mapping, --bvh-scale."""

from __future__ import annotations

import argparse

from keytween.errors import InputError
from keytween.units import BVH_PRESETS, UNITS, scale_of


def add_bvh_arguments(parser: argparse.ArgumentParser, short_names: bool = False) -> None:
    """Add the BVH input options; short_names also accepts --preset and --mapping (convert, cleanup)."""
    group = parser.add_argument_group("BVH input", "how a .bvh file's joints map onto keytween's 22")
    preset = ["--bvh-preset"] + (["--preset"] if short_names else [])
    mapping = ["--bvh-mapping"] + (["--mapping"] if short_names else [])
    group.add_argument(
        *preset,
        dest="bvh_preset",
        choices=BVH_PRESETS,
        help="joint names of the .bvh input (default: detected from the names)",
    )
    group.add_argument(
        *mapping,
        dest="bvh_mapping",
        metavar="MAP.json",
        help='JSON mapping of our joints to the file\'s, e.g. {"pelvis": "Hips", "spine2": '
        '["Spine", "Chest"], ...}; overrides the preset\'s entries',
    )
    group.add_argument(
        "--bvh-scale",
        dest="bvh_scale",
        metavar="UNIT",
        type=_scale_text,
        help=f"length unit of the .bvh input: {', '.join(UNITS)}, or metres per file unit "
        "(default: the preset's, else guessed from the leg length)",
    )


def _scale_text(units: str) -> str:
    """A --bvh-scale value, checked as it is parsed (so that commands which read no BVH refuse it too)."""
    try:
        scale_of(units, "")
    except InputError as error:
        raise argparse.ArgumentTypeError(str(error).removeprefix(": ")) from None
    return units


def bvh_kwargs(args: argparse.Namespace) -> dict:
    """load_bvh's preset, mapping and scale from parsed arguments."""
    return {"preset": args.bvh_preset, "mapping": args.bvh_mapping, "scale": scale_of(args.bvh_scale)}
