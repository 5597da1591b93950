"""The optional parts of keytween and the pip extras that install them.

`pip install keytween` is the library and the command line: generation, editing, the skeleton solve,
NPZ/BVH files, the corpus and evaluation's numbers. Each of these needs an extra on top
(`pip install 'keytween[studio]'`, or several: `'keytween[studio,video]'`; `[all]` is every one):

- studio: `keytween serve` (FastAPI, uvicorn, multipart uploads, offline API docs)
- video: MP4/GIF previews (`--video mp4`, the default of generate and edit; `keytween render`)
- plots: figures (`--plot-refinement`, `keytween plot`, the plots of `keytween eval`)
- training: TensorBoard scalars while training (`keytween train` without `--no-tensorboard`)
- clip: the CLIP text encoder (`clip:PATH` models; the default MiniLM needs none)

A command line that needs a missing extra is refused before any work with one line naming it
(command_needs, called by keytween.cli); the library checks at the entry of each optional part (require).
"""

from __future__ import annotations

import argparse
import importlib.util

from keytween.errors import InputError

# The modules each extra installs (import names), as pyproject.toml's optional-dependencies list them.
EXTRAS: dict[str, tuple[str, ...]] = {
    "studio": ("fastapi", "fastapi_offline", "uvicorn", "python_multipart"),  # python-multipart >= 0.0.13
    "video": ("matplotlib", "PIL", "imageio_ffmpeg"),
    "plots": ("matplotlib",),
    "training": ("tensorboard",),
    "clip": ("transformers",),
}


def missing_modules(extra: str) -> list[str]:
    """The modules of an extra that cannot be imported here (not installed)."""
    absent = []
    for module in EXTRAS[extra]:
        try:
            found = importlib.util.find_spec(module) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            absent.append(module)
    return absent


def require(extra: str, purpose: str) -> None:
    """Raise InputError (one line naming the extra) when `purpose` cannot run for want of `extra`."""
    absent = missing_modules(extra)
    if absent:
        raise InputError(
            f"{purpose} needs keytween's '{extra}' extra ({', '.join(absent)} not installed): "
            f"pip install 'keytween[{extra}]'"
        )


def command_needs(args: argparse.Namespace) -> list[tuple[str, str]]:
    """The (extra, purpose) pairs a parsed command line needs."""
    command = getattr(args, "command", None)
    needs = []
    if command == "serve":
        needs += [("studio", "keytween serve"), ("video", "keytween serve's MP4 previews")]
    if command == "render":
        needs.append(("video", "keytween render"))
    if command in ("generate", "edit", "demo"):
        video = getattr(args, "video", "mp4")
        if video not in (None, "none"):
            needs.append(("video", f"--video {video} (or --video none)"))
        if getattr(args, "plot_refinement", False):
            needs.append(("plots", "--plot-refinement"))
    if command in ("plot", "eval"):
        needs.append(("plots", f"keytween {command}"))
    if command == "train" and not getattr(args, "no_tensorboard", True):
        needs.append(("training", "TensorBoard scalars (or --no-tensorboard)"))
    return needs


def check_command(args: argparse.Namespace) -> None:
    """Refuse a command line whose extras are missing (InputError naming the first one)."""
    for extra, purpose in command_needs(args):
        require(extra, purpose)
