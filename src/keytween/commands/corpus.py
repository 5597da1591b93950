"""`keytween corpus build|info|export`: the built-in procedural text-motion corpus."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from keytween.errors import InputError
from keytween.files import atomic_write_text


def register(commands: argparse._SubParsersAction) -> None:
    """Add the corpus subcommand."""
    from keytween.data.corpus import DEFAULT_CLIPS

    parser = commands.add_parser(
        "corpus",
        help="build, inspect or export the built-in procedural text-motion corpus",
        description="The built-in corpus: procedurally generated clips with captions, cached under the user's cache "
        "folder ($KEYTWEEN_CACHE, else $XDG_CACHE_HOME/keytween or ~/.cache/keytween).",
    )
    actions = parser.add_subparsers(dest="corpus_command", metavar="ACTION", required=True)

    def common(sub: argparse.ArgumentParser) -> None:
        sub.add_argument("--clips", type=int, default=DEFAULT_CLIPS, help=f"number of clips (default {DEFAULT_CLIPS})")
        sub.add_argument("--seed", type=int, default=0, help="generator seed (default 0)")

    build = actions.add_parser("build", help="generate the corpus and cache it")
    common(build)
    build.add_argument("--force", action="store_true", help="rebuild even if a valid cache exists")
    build.add_argument("--workers", type=int, help="worker processes (default: the machine's cores, at most 8)")
    build.set_defaults(handler=run_build)

    info = actions.add_parser("info", help="show what the cached corpus holds")
    common(info)
    info.set_defaults(handler=run_info)

    export = actions.add_parser("export", help="write a few clips as keytween .npz files for viewing")
    common(export)
    export.add_argument("--out", required=True, help="folder to write into (created if missing)")
    export.add_argument("--count", type=int, default=10, help="number of clips to write (default 10)")
    export.add_argument("--split", choices=("train", "val", "test"), help="take the clips from this split only")
    export.add_argument(
        "--force", action="store_true", help="write into a folder that is not empty (same-named clips are replaced)"
    )
    export.set_defaults(handler=run_export)

    captions = actions.add_parser(
        "captions",
        help="write the captions sidecar of a labelled BVH dataset (e.g. Bandai-Namco)",
        description="Write captions.json for a dataset whose clips carry labels instead of text: several "
        "phrasings per clip from its labels, for `keytween train --data bvh:FOLDER` (docs/data.md).",
    )
    captions.add_argument("folder", help="the dataset's folder of .bvh files")
    captions.add_argument(
        "--labels",
        choices=("bandai",),
        default="bandai",
        help="how clips are labelled: bandai = Bandai-Namco Research Motion datasets (content and "
        "style, from each clip's JSON and cfg/, else its file name)",
    )
    captions.add_argument("--per-clip", type=int, default=4, help="sentences per clip (default 4)")
    captions.add_argument("--out", help="sidecar to write (default FOLDER/captions.json)")
    captions.add_argument("--force", action="store_true", help="overwrite an existing sidecar")
    captions.set_defaults(handler=run_captions)


def _report(items: list, path: Path, meta: dict | None, seconds: float | None, verb: str) -> None:
    from keytween.data.corpus import corpus_summary

    summary = corpus_summary(items)
    low, high = summary["seconds"]
    print(
        f"{verb} {summary['clips']} clips ({summary['hours']:.2f} h, {low:.1f}-{high:.1f} s each, "
        f"{summary['captions']} captions)"
    )
    if seconds is not None:
        print(f"time: {seconds:.1f} s")
    if meta is not None and "build_seconds" in meta:
        print(f"build time: {meta['build_seconds']:.1f} s")
    print("splits: " + ", ".join(f"{name} {count}" for name, count in summary["splits"].items()))
    print("actions per family:")
    for family, count in summary["families"].items():
        print(f"  {family:<14} {count}")
    print(f"cache: {path}")


def _check_clips(args: argparse.Namespace) -> None:
    """--clips and --seed (and --workers, --count where given) within keytween.limits."""
    from keytween.limits import MAX_CORPUS_CLIPS, MAX_SEED, check_int

    check_int(args.clips, "--clips", 1, MAX_CORPUS_CLIPS)
    check_int(args.seed, "--seed", 0, MAX_SEED)
    if getattr(args, "workers", None) is not None:
        check_int(args.workers, "--workers", 1, 1024)
    if getattr(args, "count", None) is not None:
        check_int(args.count, "--count", 1)


def run_build(args: argparse.Namespace) -> int:
    """Build (or reuse) the cached corpus and report its contents."""
    from keytween.data.corpus import cache_path, load_builtin, load_cached

    _check_clips(args)
    started = time.perf_counter()
    reused = None if args.force else load_cached(args.clips, args.seed)
    if reused is not None:
        _report(
            reused[0], cache_path(args.clips, args.seed), reused[1], time.perf_counter() - started, "already cached:"
        )
        return 0
    items = load_builtin(num_clips=args.clips, seed=args.seed, rebuild=True, workers=args.workers, progress=True)
    _report(items, cache_path(args.clips, args.seed), None, time.perf_counter() - started, "built")
    return 0


def _cached(args: argparse.Namespace) -> tuple[list, dict]:
    from keytween.data.corpus import cache_path, load_cached

    cached = load_cached(args.clips, args.seed)
    if cached is None:
        raise InputError(
            f"no cached corpus at {cache_path(args.clips, args.seed)}; run "
            f"'keytween corpus build --clips {args.clips} --seed {args.seed}' first"
        )
    return cached


def run_info(args: argparse.Namespace) -> int:
    """Report the contents of the cached corpus."""
    from keytween.data.corpus import cache_path

    _check_clips(args)
    items, meta = _cached(args)
    _report(items, cache_path(args.clips, args.seed), meta, None, f"corpus version {meta['version']}:")
    return 0


def run_export(args: argparse.Namespace) -> int:
    """Write clips of the corpus as keytween .npz files (joints, fps, first caption) and their captions.

    Clips are deterministic in (seed, index), so without a cache the requested ones are generated alone.
    """
    from keytween.data.corpus import (
        clip_item,
        clip_name,
        clip_rng,
        generate_clip,
        item_joints,
        load_cached,
        split_names,
    )
    from keytween.motion import Motion
    from keytween.outputs import check_folder

    _check_clips(args)
    splits = split_names(args.clips, args.seed)
    indices = [i for i in range(args.clips) if args.split is None or splits[i] == args.split][: args.count]
    cached = load_cached(args.clips, args.seed)
    out = check_folder(args.out, args.force, ours=None)
    out.mkdir(parents=True, exist_ok=True)
    for index in indices:
        if cached is not None:
            item = cached[0][index]
        else:
            item = clip_item(generate_clip(clip_rng(args.seed, index)), clip_name(args.seed, index), splits[index])
        path = Motion(item_joints(item), item.fps, item.captions[0].text).save(out / f"{item.name}.npz")
        atomic_write_text(out / f"{item.name}.txt", "\n".join(c.text for c in item.captions) + "\n")
        actions = ", ".join(f"{a.label} {a.start}-{a.end}" for a in item.actions)
        print(f"wrote {path} ({item.split}, {item.num_frames} frames at {item.fps:g} fps; {actions})")
    print(f"exported {len(indices)} clips to {out}")
    return 0


def run_captions(args: argparse.Namespace) -> int:
    """Write the captions sidecar of a labelled dataset."""
    import json
    from collections import Counter

    from keytween.data.label_captions import bandai_captions

    folder = Path(args.folder)
    out = Path(args.out) if args.out else folder / "captions.json"
    if out.exists() and not args.force:
        raise InputError(f"{out}: already exists (use --force to overwrite)")
    sidecar = bandai_captions(folder, args.per_clip)
    try:
        atomic_write_text(out, json.dumps(sidecar, indent=1, ensure_ascii=False) + "\n")
    except OSError as error:
        raise InputError(f"{out}: cannot write the sidecar ({error.strerror or error})") from None
    sentences = Counter(text for texts in sidecar.values() for text in texts)
    print(f"wrote {out}: {len(sidecar)} clips, {sum(sentences.values())} captions ({len(sentences)} distinct)")
    first = next(iter(sidecar))
    print(f"e.g. {first}: " + " | ".join(sidecar[first]))
    return 0
