"""`keytween edit`: change a motion to meet new keyframes, lock frame ranges, keep its character."""

from __future__ import annotations

import argparse
import itertools

from keytween.commands.bvh_args import add_bvh_arguments
from keytween.commands.sampling_options import (
    add_sampling_arguments,
    check_keys,
    check_sampling_arguments,
    load_generator,
    load_source_motion,
    progress_bar,
    sampling_config,
    solve_options,
    solve_report,
)
from keytween.sampling import SamplingConfig
from keytween.settings.options import add_option, check_options
from keytween.settings.run import EditSettings, GenerateSettings


def register(commands: argparse._SubParsersAction) -> None:
    """Add the edit subcommand."""
    parser = commands.add_parser(
        "edit",
        help="edit a motion: move keys, lock ranges, change the text; what you do not touch stays as it was",
        description="Change a motion where you ask and keep the rest: the source's own keyframes are kept "
        "(unless dropped), each changed key reaches over --window seconds either side, a new --text applies "
        "over --text-range, locked ranges and every other frame stay exactly as they were. --mode inversion "
        "is the paper's editing instead: the whole clip inverted to noise and sampled back (every frame may "
        "change).",
    )
    parser.add_argument("--motion", required=True, help="the motion to edit (.npz, .bvh or .npy)")
    parser.add_argument("--keyframes", metavar="K.json", help="new keyframes (world space)")
    parser.add_argument(
        "--lock", action="append", default=[], metavar="A:B", help="keep frames [A, B) exactly (repeatable)"
    )
    add_option(parser, GenerateSettings, "text", note="default: the motion's own text")
    parser.add_argument(
        "--text-range",
        metavar="A:B",
        help="frames [A, B) where a new --text applies (default: the whole clip; the others stay as they were)",
    )
    add_option(parser, EditSettings, "mode")
    add_option(parser, EditSettings, "window")
    parser.add_argument(
        "--drop-key",
        action="append",
        default=[],
        metavar="FRAME",
        help="remove the source's keyframe at FRAME (repeatable; 'all': every one); the others are kept",
    )
    add_option(parser, SamplingConfig, "steps", default=None)
    add_option(parser, EditSettings, "fixed_point_iters")
    add_option(parser, SamplingConfig, "falloff", default=None)
    parser.add_argument(
        "--no-correction",
        action="store_true",
        help="plain DDIM inversion: no per-step correction, so the model's reconstruction error "
        "shows (with the correction an edit without new keyframes gives the source back)",
    )
    add_sampling_arguments(parser)
    add_bvh_arguments(parser)
    parser.set_defaults(handler=run)


def parse_lock(text: str, option: str = "--lock") -> tuple[int, int]:
    """'0:40' → (0, 40)."""
    from keytween.errors import InputError

    try:
        start, end = (int(part) for part in text.split(":"))
    except ValueError:
        raise InputError(f"bad {option} '{text[:40]}': use START:END frame numbers, e.g. 0:40") from None
    from keytween.limits import MAX_FRAMES

    if end > MAX_FRAMES:
        raise InputError(f"bad {option} '{text[:40]}': frame {end} is past the limit of {MAX_FRAMES:,} frames")
    if start < 0:
        raise InputError(f"bad {option} '{text}': frame {start} is negative")
    if end <= start:
        raise InputError(
            f"bad {option} '{text}': the range [{start}, {end}) is empty or reversed; END must be greater than START"
        )
    return start, end


def parse_drop(values: list[str]) -> list[int] | str:
    """--drop-key values → frames, or "all"."""
    from keytween.errors import InputError

    if "all" in values:
        return "all"
    frames = []
    for value in values:
        try:
            frames.append(int(value))
        except ValueError:
            raise InputError(f"bad --drop-key '{value}': give a frame number or 'all'") from None
    return frames


def run(args: argparse.Namespace) -> int:
    """Edit as asked and write the results."""
    # One piece: the edit's plan, its report and its outputs are one sequence of checks and writes.
    import numpy as np

    from keytween.errors import InputError
    from keytween.keyframe_file import load_keyframes_at
    from keytween.limits import check_text
    from keytween.metrics import keyframe_error
    from keytween.motion import Keyframes
    from keytween.outputs import check_folder, print_warnings, sample_line, write_results
    from keytween.skeleton import Skeleton

    folder = check_folder(args.out, args.force)
    check_sampling_arguments(args)
    check_options(args, EditSettings, ("fixed_point_iters", "window"))
    check_options(args, SamplingConfig, ("falloff",))
    sampling = sampling_config(args)
    locked = [parse_lock(text) for text in args.lock]
    for (start, end), (later_start, later_end) in itertools.pairwise(sorted(locked)):
        if later_start < end:
            raise InputError(
                f"--lock {start}:{end} and --lock {later_start}:{later_end} overlap; give their union as one "
                f"range ({start}:{max(end, later_end)})"
            )
    text_range = parse_lock(args.text_range, "--text-range") if args.text_range else None
    if text_range is not None and args.text is None:
        raise InputError("--text-range says where a new --text applies; give --text too")
    if args.text is not None:
        check_text(args.text, "--text")
    drop_keys = parse_drop(args.drop_key)
    motion = load_source_motion(args.motion, args, "--lock and keyframe frames count")
    skeleton, solve_config = solve_options(args, editing=True)
    keyframes = load_keyframes_at(args.keyframes, motion.fps).keyframes if args.keyframes else None
    character = skeleton or motion.skeleton or Skeleton.from_joints(motion.joints)
    key_warnings = check_keys(args, keyframes, character, motion.fps, motion.num_frames, policy=False)
    generator = load_generator(args)
    update, bar = progress_bar(args.quiet, "editing")
    try:
        result = generator.edit(
            motion,
            keyframes,
            text=args.text,
            locked=locked,
            sampling=sampling,
            fixed_point_iters=args.fixed_point_iters,
            progress=update,
            correction=not args.no_correction,
            skeleton=skeleton,
            skeleton_solve=solve_config,
            mode=args.mode,
            window=args.window,
            text_range=text_range,
            drop_keys=drop_keys,
        )
    finally:
        if bar is not None:
            bar.close()
    edited, info = result.motion, result.info
    source = Keyframes.from_joints(motion.joints, list(range(motion.num_frames)))
    change = np.linalg.norm(np.asarray(edited.joints, np.float64) - motion.joints, axis=-1).max(axis=-1)
    still = info.edit.weight == 0
    extra = {
        "command": "edit",
        "source": str(args.motion),
        "mode": args.mode,
        "window_s": args.window,
        **info.edit.summary(),
        "steps": info.sampling.steps,
        "fixed_point_iters": args.fixed_point_iters,
        "guidance_scale": info.sampling.guidance_scale,
        "refinement": info.sampling.refinement.name,
        "correction": not args.no_correction,
        "falloff_s": info.sampling.falloff,
        "model": str(generator.loaded.path),
        "seconds_taken": round(info.seconds, 3),
        "mean_joint_change_from_source_cm": 100 * float(keyframe_error(edited.joints, source)),
        "max_joint_change_outside_windows_cm": 100 * float(change[still].max()) if still.any() else None,
        **solve_report(info, edited.skeleton),
        "keyframe_warnings": [warning.to_dict() for warning in key_warnings],
    }
    report = write_results(
        folder,
        [edited],
        edited.keyframes,
        extra,
        None if args.video == "none" else args.video,
        args.bvh_units,
        args.bvh_joint_positions,
        info.misses,
    )
    print(f"the edit {info.edit.describe()}")
    print(sample_line(report["samples"][0]))
    print_warnings(report)
    print(
        f"wrote {folder}: mean joint change from the source {extra['mean_joint_change_from_source_cm']:.2f} cm "
        f"({info.seconds:.2f} s)"
    )
    return 0
