"""The `keytween` command: a thin layer over the library. Each subcommand parses, calls, reports."""

from __future__ import annotations

import argparse
import errno
import importlib
import logging
import os
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn

import keytween
from keytween.errors import InputError

# Subcommand modules under keytween.commands, in the order `keytween --help` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "demo",
    "generate",
    "edit",
    "cleanup",
    "eval",
    "train",
    "train_evaluator",
    "export_model",
    "corpus",
    "convert",
    "import_joints",
    "render",
    "plot",
    "serve",
)

Handler = Callable[[argparse.Namespace], int]
THREADS_VARIABLE = "KEYTWEEN_THREADS"
# Global options that take a value: the word after them is not the subcommand (command_named).
VALUED_OPTIONS = frozenset({"--threads"})


def choose_threads(requested: int | None = None) -> int | None:
    """Torch threads for this process: `requested`, else $KEYTWEEN_THREADS, else None (leave torch's choice)
    where $OMP_NUM_THREADS is set, else the cores this process may run on less those that other processes
    keep busy (the 1-minute load average), shared among torchrun's local ranks.

    Why not all cores: torch's OpenMP threads spin while they wait for each other, so one more thread
    than there are free cores makes every operation wait for a descheduled thread (measured: 42-120 s
    instead of 2 s for a 20-step generation with 2 threads on 2 cores busy with a training run)."""
    stated = os.environ.get(THREADS_VARIABLE)
    if requested is None and stated:
        try:
            requested = int(stated)
        except ValueError:
            raise InputError(f"${THREADS_VARIABLE} must be a whole number, got {stated[:40]!r}") from None
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    if requested is not None:
        if requested < 1:
            raise InputError(f"the number of threads must be at least 1, got {requested}")
        if requested > 4 * cores:
            # OpenMP cannot start tens of thousands of threads (it segfaults); more than a few per core only waits.
            logging.getLogger(__name__).warning(
                "%d threads asked for on %d cores; using %d", requested, cores, 4 * cores
            )
            return 4 * cores
        return requested
    if os.environ.get("OMP_NUM_THREADS"):
        return None
    busy = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    ranks = max(1, int(os.environ.get("LOCAL_WORLD_SIZE", "1")))
    return max(1, (cores - round(busy)) // ranks)


# Options whose empty value means something ("no text"); any other empty value is refused: it is most often
# an unset shell variable (`--keyframes "$KEYS"`), and taking it as "not given" would quietly drop what was meant.
MAY_BE_EMPTY = frozenset({"text", "title"})


class Parser(argparse.ArgumentParser):
    """argparse's parser, with a bad argument told in one line (the usage is one --help away) and empty
    values refused."""

    def error(self, message: str) -> NoReturn:
        """Say what is wrong on stderr and exit with code 2."""
        self.exit(2, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")

    def _get_value(self, action: argparse.Action, arg_string: str) -> object:
        # argparse's hook for each value read (its type conversion); an ArgumentError becomes error() above.
        # The subcommand's action gets the words of its command line here too: those are checked by its parser.
        subcommand = action.nargs in (argparse.PARSER, argparse.REMAINDER)
        if not arg_string.strip() and action.dest not in MAY_BE_EMPTY and not subcommand:
            raise argparse.ArgumentError(action, "the value is empty")
        return super()._get_value(action, arg_string)


class VersionAction(argparse.Action):
    """--version: print keytween's version (read from the package metadata only when asked) and exit."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS, **kwargs) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help="show the version and exit")

    def __call__(self, parser: argparse.ArgumentParser, namespace, values, option_string=None) -> NoReturn:
        print(f"keytween {keytween.__version__}")
        parser.exit(0)


def one_line(message: str) -> str:
    """message with line breaks shown as \\n: an error is one line, whatever a value it quotes holds."""
    return message.replace("\r", "\\r").replace("\n", "\\n")


def command_named(argv: Sequence[str]) -> str | None:
    """The subcommand a command line names (its first word that is not a global option), or None."""
    words = iter(argv)
    for word in words:
        if word in VALUED_OPTIONS:
            next(words, None)
        elif not word.startswith("-"):
            return word
    return None


def set_openmp_waiting() -> None:
    """Let OpenMP threads sleep while they wait ($OMP_WAIT_POLICY=PASSIVE unless set), before torch loads:
    libgomp reads it once, when torch is imported. Spinning threads (its default) make a second thread
    slower than one whenever another process keeps a core busy."""
    if "torch" not in sys.modules:
        os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser with every subcommand; with `command` (a subcommand's name) only that one's
    module is imported, the others are listed by name, so a run imports no other command's dependencies."""
    parser = Parser(
        prog="keytween",
        description="Text- and keyframe-guided human motion generation that meets every keyframe exactly.",
    )
    parser.add_argument("--version", action=VersionAction)
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    parser.add_argument(
        "--threads",
        type=int,
        help=f"CPU threads for torch (default ${THREADS_VARIABLE}, else the cores not busy with other processes)",
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    names = [name.replace("_", "-") for name in COMMAND_MODULES]
    known = command in names
    for module, name in zip(COMMAND_MODULES, names, strict=True):
        if not known or name == command:
            importlib.import_module(f"keytween.commands.{module}").register(commands)
        else:
            commands.add_parser(name)
    return parser


def close_progress_bars() -> None:
    """Close the progress bars an error left open, so that its message starts a line of its own."""
    if "tqdm" in sys.modules:
        from tqdm import tqdm

        for bar in list(getattr(tqdm, "_instances", ())):
            bar.close()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: run a subcommand; bad input gives one line on stderr and exit code 2."""
    argv = sys.argv[1:] if argv is None else list(argv)
    set_openmp_waiting()
    parser = build_parser(command_named(argv))
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(message)s")
    handler: Handler | None = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 0
    try:
        from keytween.extras import check_command

        check_command(args)  # a missing pip extra (studio, video, plots, training) is one line, before any work
        threads = choose_threads(args.threads)
        if threads is not None:
            import torch

            torch.set_num_threads(threads)
        return handler(args)
    except InputError as error:
        close_progress_bars()
        print(f"keytween {args.command}: error: {one_line(str(error))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"keytween {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as error:  # the machine's, not the input's: a full disk, a folder gone, a device error
        close_progress_bars()
        where = f"{error.filename}: " if error.filename else ""
        reason = error.strerror or str(error)
        if error.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
            reason = f"{reason} (the disk is full or a file size limit is reached)"
        print(f"keytween {args.command}: error: {where}{one_line(reason)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
