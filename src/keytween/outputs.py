"""Writing a generation's results: NPZ, BVH, MP4/GIF preview and report.json per sample."""

from __future__ import annotations

import json
import math
import os
import re
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

from keytween.errors import InputError

if TYPE_CHECKING:  # annotations only: checking an output folder needs no torch (the studio checks it before listening)
    from keytween.motion import Keyframes, Motion


def _probe(path: Path, what: str, start: Path | None = None) -> None:
    """Refuse a path whose nearest existing folder (from `start`, default path) cannot take a new file
    (tried: permissions alone do not say, e.g. for root in /proc)."""
    import tempfile

    start = (path if start is None else start).absolute()
    ancestor = next((p for p in (start, *start.parents) if p.exists()), Path("/"))
    if not ancestor.is_dir():
        raise InputError(f"{what} {path}: cannot be written: {ancestor} is a file, not a folder")
    try:
        with tempfile.TemporaryFile(dir=ancestor):
            pass
    except OSError as error:
        raise InputError(f"{what} {path}: cannot be written in {ancestor} ({error.strerror})") from None


def _refuse_empty(path: str | Path, what: str) -> None:
    """An empty name would be the current folder (Path("") is "."): refused, as no one means that. So is a
    name longer than file systems take (255 bytes a name; the temporary name beside it needs 30 more)."""
    if isinstance(path, str) and not path.strip():
        raise InputError(f"{what}: the path is empty")
    for part in Path(path).parts:
        size = len(os.fsencode(part))
        if size > 255 - 30:
            raise InputError(f"{what}: the name {part[:40]!r}... is {size} bytes; the limit is {255 - 30}")


def check_writable_file(path: str | Path, what: str = "output") -> Path:
    """Refuse an output file that cannot be written, before any work."""
    _refuse_empty(path, what)
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{what} {path}: is a folder; give a file name")
    _probe(path, what, path.parent)
    return path


def check_writable_folder(folder: str | Path, what: str = "output") -> Path:
    """Refuse an output folder that is a file or cannot be made or written, before any work."""
    _refuse_empty(folder, what)
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{what} {folder}: exists and is not a folder")
    _probe(folder, what)
    return folder


# What generate, edit and demo write into their folders: only such a folder may be replaced (--force). With
# the temporary files of an interrupted write (files.temp_path; `.sample_0.partial.mp4` of earlier versions).
_WRITTEN = r"sample_[0-9]+(_refinement)?\.(npz|bvh|mp4|gif|png)|keyframes\.json|report\.json"
OUTPUT_FILE = re.compile(
    rf"{_WRITTEN}|\.({_WRITTEN})\.[0-9]+\.[0-9a-f]+\.tmp|\.sample_[0-9]+(_refinement)?\.partial\.(npz|bvh|mp4|gif|png)"
)


def check_folder(folder: str | Path, force: bool, ours: re.Pattern[str] | None = OUTPUT_FILE) -> Path:
    """Refuse an existing non-empty output folder unless force is set, or one that cannot be written
    (checked before any work). Even with force, a folder holding anything but the names `ours` matches
    (a file of another name, a subfolder) is refused: --force replaces an earlier output, never a
    user's folder (`--out .` or `--out ~` would otherwise be emptied). ours=None: force writes into any
    folder (the writer replaces only what it wrote there before)."""
    folder = check_writable_folder(folder)
    if folder.is_dir() and any(folder.iterdir()):
        if not force:
            action = "overwrite it" if ours is not None else "write into it"
            raise InputError(f"{folder}: already exists and is not empty (use --force to {action})")
        if ours is None:
            return folder
        foreign = sorted(
            entry.name
            for entry in folder.iterdir()
            if entry.is_symlink() or not entry.is_file() or not ours.fullmatch(entry.name)
        )
        if foreign:
            raise InputError(
                f"{folder}: holds {foreign[0]!r}, which keytween did not write there; --force replaces "
                "only an earlier output folder (give an empty or new --out)"
            )
    return folder


def prepare_folder(folder: Path) -> Path:
    """An empty output folder (what --force allowed to replace is removed now, after the work succeeded)."""
    if folder.is_dir():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    return folder


def staging_folder(folder: Path) -> Path:
    """A new empty folder beside `folder` to write its contents into (files.temp_path's name: the writer's pid,
    so stale ones of killed writers are found and removed by remove_stale_staging)."""
    from keytween.files import temp_path

    folder.absolute().parent.mkdir(parents=True, exist_ok=True)
    remove_stale_staging(folder)
    staging = temp_path(folder.absolute())
    staging.mkdir()
    return staging


def remove_stale_staging(folder: Path) -> None:
    """Remove the staging folders of `folder` whose writer is no longer running (killed part-way)."""
    from keytween.files import temp_files, temp_writer_pid, writer_running

    for staged in temp_files(folder.absolute()):
        pid = temp_writer_pid(staged)
        if pid == os.getpid() or (pid > 0 and writer_running(pid)):
            continue
        if staged.is_dir() and not staged.is_symlink():
            shutil.rmtree(staged, ignore_errors=True)
        else:
            staged.unlink(missing_ok=True)


def motion_report(motion: Motion, keyframes: Keyframes | None) -> dict:
    """Keyframe error, KPE, KRE (cm, mean and max), skating ratio and the animation measures of one motion
    (metrics.animation_report: bone-length deviation, peak joint speed and acceleration, mean jerk as
    jitter, foot glide (median, 90th percentile, longest slide), floor penetration, frames with both feet off
    the floor)."""
    from keytween.metrics import (
        animation_report,
        keyframe_error,
        kpe,
        kre,
        max_facing_error,
        max_keyframe_error,
        skating_ratio,
    )

    report: dict = {"frames": motion.num_frames, "fps": motion.fps, "seconds_of_motion": round(motion.duration, 3)}
    if keyframes is not None and keyframes.num_constraints:
        report |= {
            "keyframe_error_cm": 100 * float(keyframe_error(motion.joints, keyframes)),
            "keyframe_error_max_cm": 100 * float(max_keyframe_error(motion.joints, keyframes)),
            "kpe_cm": 100 * float(kpe(motion.joints, keyframes)),
            "kre_cm": 100 * float(kre(motion.joints, keyframes)),
            "constrained_entries": keyframes.num_constraints,
        }
    if keyframes is not None and keyframes.facing_mask.any():
        report["facing_error_max_deg"] = math.degrees(float(max_facing_error(motion.joints, keyframes)))
    if motion.num_frames >= 2:
        report["skating_ratio"] = float(skating_ratio(motion.joints, motion.fps))
    report |= animation_report(motion.joints, motion.fps)
    report["skeletal"] = motion.is_skeletal
    return report


def bvh_report(motion: Motion, keyframes: Keyframes | None, text: str | None = None) -> dict:
    """How far the joints of the motion's BVH file (its text as written; made by bvh.format_bvh when not
    given) are from the motion's and from the keyframes: the file is parsed back and posed by FK of its
    own channels, as Blender's importer poses it (within 1e-5 m, tools/blender_bvh.py)."""
    import numpy as np

    from keytween.bvh import bvh_to_motion, format_bvh, parse_bvh
    from keytween.metrics import max_facing_error, max_keyframe_error

    joints = bvh_to_motion(parse_bvh(format_bvh(motion) if text is None else text), preset="keytween").joints
    check = {"bvh_max_deviation_cm": 100 * float(np.linalg.norm(joints - motion.joints, axis=-1).max())}
    if keyframes is not None and keyframes.num_constraints:
        check["bvh_keyframe_error_max_cm"] = 100 * float(max_keyframe_error(joints, keyframes))
    if keyframes is not None and keyframes.facing_mask.any():
        check["bvh_facing_error_max_deg"] = math.degrees(float(max_facing_error(joints, keyframes)))
    return check


def write_results(
    folder: Path,
    motions: list[Motion],
    keyframes: Keyframes | None,
    extra: dict,
    video: str | None = "mp4",
    bvh_units: str = "m",
    bvh_joint_positions: bool = False,
    misses: list[list] | None = None,
) -> dict:
    """Write sample_<i>.npz / .bvh / .<video> and report.json into a fresh folder; return the report.
    misses: per sample, the solve's KeyframeMiss list (keyframe joints the skeleton cannot meet).
    Everything is written into a staging folder beside `folder`, report.json last, and renamed into place:
    a failure part-way (a full disk) leaves an earlier output as it was and nothing partial."""
    from keytween.files import atomic_write_text, publish_folder

    target, folder = folder, staging_folder(folder)
    try:
        report = _write_samples(folder, motions, keyframes, extra, video, bvh_units, bvh_joint_positions, misses)
        # report.json last: its presence marks a finished output.
        atomic_write_text(folder / "report.json", json.dumps(finite_json(report), indent=2) + "\n")
        publish_folder(folder, target)
    finally:
        if folder.exists():
            shutil.rmtree(folder, ignore_errors=True)
    return report


def finite_json(value: object) -> object:
    """value with every non-finite float as None (JSON has no inf or NaN; `max_jerk: inf` means no limit)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: finite_json(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [finite_json(item) for item in value]
    return value


def _write_samples(
    folder: Path,
    motions: list[Motion],
    keyframes: Keyframes | None,
    extra: dict,
    video: str | None,
    bvh_units: str,
    bvh_joint_positions: bool,
    misses: list[list] | None,
) -> dict:
    """write_results' files but report.json, into folder; returns the report."""
    from keytween.bvh import save_bvh
    from keytween.keyframe_file import save_keyframes

    samples = []
    for index, motion in enumerate(motions):
        stem = folder / f"sample_{index}"
        motion.save(stem.with_suffix(".npz"))
        save_bvh(motion, stem.with_suffix(".bvh"), units=bvh_units, joint_positions=bvh_joint_positions)
        files = [stem.with_suffix(".npz").name, stem.with_suffix(".bvh").name]
        bvh = bvh_report(motion, keyframes, stem.with_suffix(".bvh").read_text())
        if video:
            from keytween.render import render_motion

            render_motion(motion, stem.with_suffix(f".{video}"))
            files.append(stem.with_suffix(f".{video}").name)
        missed = misses[index] if misses else []
        warnings = [miss.describe() for miss in missed]
        samples.append(
            {"sample": index, "files": files, **motion_report(motion, keyframes), **bvh, "warnings": warnings}
        )
    if keyframes is not None and len(keyframes):
        save_keyframes(folder / "keyframes.json", keyframes, motions[0].num_frames, motions[0].fps, motions[0].text)
    return {**extra, "samples": samples}


def sample_line(sample: dict) -> str:
    """The CLI's line for one written sample: its files, the keyframe error in the BVH as written, and
    the animation measures."""
    parts = [f"sample {sample['sample']}: {', '.join(sample['files'])}"]
    error = sample.get("bvh_keyframe_error_max_cm")
    if error is not None:
        parts.append(f"keyframe error max {error:.4f} cm in the BVH")
    turn = sample.get("bvh_facing_error_max_deg")
    if turn is not None:
        parts.append(f"facing error max {turn:.4f} degrees")
    if "bone_length_deviation_cm" in sample:
        parts.append(f"bones +-{sample['bone_length_deviation_cm']:.2f} cm")
    if "foot_glide_cm_per_s" in sample:
        parts.append(
            f"toes on the floor glide {sample['floor_glide_median_cm_per_s']:.1f} cm/s median, "
            f"{sample['floor_glide_p90_cm_per_s']:.1f} cm/s 90th percentile, "
            f"longest slide {sample['longest_foot_slide_cm']:.1f} cm"
        )
    if "feet_off_floor_pct" in sample:
        parts.append(f"feet off the floor {sample['feet_off_floor_pct']:.1f} % of frames")
    if "jitter_m_per_s3" in sample:
        parts.append(f"jerk {sample['jitter_m_per_s3']:.0f} m/s^3")
    if "peak_joint_speed_m_per_s" in sample:
        parts.append(f"peak speed {sample['peak_joint_speed_m_per_s']:.1f} m/s")
    return ", ".join(parts)


def print_warnings(report: dict) -> None:
    """Each sample's warnings (keyframes its skeleton cannot meet), one line each, on standard error."""
    import sys

    for sample in report["samples"]:
        for warning in sample.get("warnings", []):
            print(f"warning: sample {sample['sample']}: {warning}", file=sys.stderr)
