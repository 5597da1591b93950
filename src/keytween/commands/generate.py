"""`keytween generate`: text (+ keyframes) → motions as NPZ, BVH, MP4 and report.json."""

from __future__ import annotations

import argparse

from keytween.commands.bvh_args import add_bvh_arguments
from keytween.commands.sampling_options import (
    add_sampling_arguments,
    check_keys,
    check_sampling_arguments,
    load_generator,
    load_source_motion,
    model_fps,
    progress_bar,
    sampling_config,
    solve_options,
    solve_report,
)
from keytween.sampling import PRESETS, SamplingConfig
from keytween.settings.options import add_option
from keytween.settings.run import GenerateSettings


def register(commands: argparse._SubParsersAction) -> None:
    """Add the generate subcommand."""
    parser = commands.add_parser(
        "generate",
        help="generate motions from text and keyframes (NPZ, BVH, MP4, report.json)",
        description="Generate motions that follow the text and pass exactly through every keyframe.",
    )
    add_option(parser, GenerateSettings, "text")
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--keyframes", metavar="K.json", help="keyframe file (world space, see the JSON schema)")
    source.add_argument("--keyframes-from", metavar="MOTION", help="take keyframes from a .npz/.bvh/.npy motion")
    parser.add_argument("--frames", help="with --keyframes-from: frames to take, e.g. 0,30,60,119 or 0:120:30")
    parser.add_argument("--joints", help="with --keyframes-from: joints to pin, e.g. pelvis,left_wrist (default all)")
    add_option(parser, GenerateSettings, "length")
    add_option(parser, GenerateSettings, "samples")
    add_option(parser, GenerateSettings, "seed")
    add_option(parser, GenerateSettings, "interpolation_floor")
    parser.add_argument(
        "--preset",
        choices=tuple(PRESETS),
        default="default",
        help=f"sampling settings: default ({PRESETS['default'].steps} DDIM steps) or fast ({PRESETS['fast'].steps} "
        "steps from pure noise, trailing spacing; keyframes still met exactly)",
    )
    add_option(
        parser,
        SamplingConfig,
        "steps",
        default=None,
        note=f"default: the preset's, {PRESETS['default'].steps} or {PRESETS['fast'].steps}",
    )
    parser.add_argument(
        "--plot-refinement",
        action="store_true",
        help="also write sample_<i>_refinement.png: the root path before and after the last "
        "trajectory refinement and the per-frame correction weights",
    )
    add_sampling_arguments(parser)
    add_bvh_arguments(parser)
    parser.set_defaults(handler=run)


def plot_refinements(folder, info, keyframes, fps: float) -> None:
    """sample_<i>_refinement.png for each sample, from the last trajectory refinement of the run."""
    from keytween.errors import InputError
    from keytween.evaluation.refinement_plot import plot_refinement

    trajectory = info.trajectory
    if trajectory is None:
        raise InputError("--plot-refinement needs root keyframes and --refinement uniform or velocity-ratio")
    frames = keyframes.frames[keyframes.joint_mask[:, 0]]
    for i in range(len(trajectory.before)):
        plot_refinement(
            trajectory.before[i],
            trajectory.after[i],
            trajectory.weights[i],
            frames,
            folder / f"sample_{i}_refinement.png",
            fps=fps,
            title=f"sample {i}: {info.sampling.refinement.name} trajectory refinement",
        )


def _stated_keyframes(args: argparse.Namespace):
    """(keyframes or None, length, text) from --keyframes (a keyframe file) or --keyframes-from, and
    --length and --text, which win over the file's."""
    from keytween.errors import InputError
    from keytween.keyframe_file import keyframes_from_motion, load_keyframes_at, parse_frame_list

    keyframes, length, text = None, args.length, args.text
    if args.keyframes:
        stated = load_keyframes_at(args.keyframes, model_fps(args))
        keyframes, length, text = stated.keyframes, length or stated.length, text or stated.text
    elif args.keyframes_from:
        if not args.frames:
            raise InputError("--keyframes-from needs --frames (e.g. --frames 0,30,60)")
        source = load_source_motion(args.keyframes_from, args, "--frames count")
        joints = None if not args.joints else [name.strip() for name in args.joints.split(",") if name.strip()]
        if joints == []:
            raise InputError(f"--joints {args.joints[:40]!r} names no joint; give names such as pelvis,left_wrist")
        keyframes = keyframes_from_motion(source, parse_frame_list(args.frames), joints)
        length = length or source.num_frames
    elif args.frames or args.joints:
        raise InputError("--frames and --joints go with --keyframes-from")
    return keyframes, length, text


def run(args: argparse.Namespace) -> int:
    """Generate as asked and write the results."""
    from keytween.errors import InputError
    from keytween.limits import MAX_FRAMES, MAX_VIDEO_FRAMES, check_int, check_text
    from keytween.outputs import check_folder, print_warnings, sample_line, write_results
    from keytween.solve import choose_skeleton

    folder = check_folder(args.out, args.force)
    check_sampling_arguments(args)
    sampling = sampling_config(args)
    if args.length is not None:
        check_int(args.length, "--length", 2, MAX_FRAMES)
    if args.text is not None:
        check_text(args.text, "--text")
    keyframes, length, text = _stated_keyframes(args)
    if not text:
        raise InputError("give --text (or a keyframe file with a 'text')")
    skeleton, solve_config = solve_options(args)
    key_warnings = check_keys(args, keyframes, choose_skeleton(keyframes, skeleton), model_fps(args), length, text)
    generator = load_generator(args)
    # Past the model's own maximum the generator says so; within it, a length no preview may show is refused
    # before the sampling, not after it.
    if length is not None and args.video != "none" and MAX_VIDEO_FRAMES < length <= generator.max_frames:
        raise InputError(
            f"--length {length:,} is longer than a preview video may be ({MAX_VIDEO_FRAMES:,} frames); "
            "pass --video none"
        )
    update, bar = progress_bar(args.quiet, "denoising")
    try:
        result = generator.generate(
            text,
            keyframes,
            length=length,
            num_samples=args.samples,
            seed=args.seed,
            sampling=sampling,
            progress=update,
            skeleton=skeleton,
            skeleton_solve=solve_config,
            interpolation_floor=args.interpolation_floor,
        )
    finally:
        if bar is not None:
            bar.close()
    motions, info = result.motions, result.info
    extra = {
        "command": "generate",
        "text": text,
        "model": str(generator.loaded.path),
        "seed": args.seed,
        "preset": args.preset,
        "steps": info.sampling.steps,
        "timestep_spacing": info.sampling.timestep_spacing,
        "precision": args.precision,
        "guidance_scale": info.sampling.guidance_scale,
        "refinement": info.sampling.refinement.name,
        "seconds_taken": round(info.seconds, 3),
        **solve_report(info, motions[0].skeleton),
        "keyframe_warnings": [warning.to_dict() for warning in key_warnings],
    }
    report = write_results(
        folder,
        motions,
        keyframes,
        extra,
        None if args.video == "none" else args.video,
        args.bvh_units,
        args.bvh_joint_positions,
        info.misses,
    )
    if args.plot_refinement:
        plot_refinements(folder, info, keyframes, generator.fps)
    for sample in report["samples"]:
        print(sample_line(sample))
    for number, check in enumerate(info.floor):
        if check.chosen == "interpolation":
            print(f"interpolation floor: {check.describe(number)}")
    print_warnings(report)
    print(f"wrote {folder} in {info.seconds:.2f} s of generation")
    return 0
