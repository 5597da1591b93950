"""Issue #16's hostile cases, measured: each CLI case as a user's shell runs it, under `ulimit -v 4000000`,
with its exit code, seconds and first line of stderr; then the studio's memory on a zip-bomb upload.

    PYTHONPATH=src python tools/hostile_cases.py [--skip-studio]

Prints a Markdown table (docs/hardening.md holds one run's output). The files are made in a temporary
folder: a real BVH of 10^6 frames (383 MB) among them, so the run needs about 400 MB of disk.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import shlex
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
import zipfile
from pathlib import Path

import numpy as np

from keytween.bvh import format_bvh
from keytween.data.corpus import clip_rng, generate_clip, item_joints
from keytween.motion import Motion

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from malformed import edit_member as _edit_member  # noqa: E402  (the suite's makers of the same files)
from malformed import npz as _npz  # noqa: E402

ULIMIT_KB = 4_000_000  # `ulimit -v`, in KiB as bash takes it
TIME_LIMIT_S = 300  # per case; a case that runs longer is reported as such


def zip_bomb(motion: Motion) -> bytes:
    """A valid keytween .npz plus a member of 1 GiB of zeros, deflated to about 1 MB."""
    out = io.BytesIO()
    with (
        zipfile.ZipFile(io.BytesIO(_npz(joints=motion.joints, fps=np.array(motion.fps)))) as source,
        zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as target,
    ):
        for name in source.namelist():
            target.writestr(name, source.read(name))
        header = b"\x93NUMPY\x01\x00v\x00" + b"{'descr': '|u1', 'fortran_order': False, 'shape': (1073741824,), }"
        with target.open("padding.npy", "w", force_zip64=True) as member:
            member.write(header.ljust(128 - 1, b" ") + b"\n")
            chunk = bytes(64 * 1024 * 1024)
            for _ in range(16):
                member.write(chunk)
    return out.getvalue()


def make_files(folder: Path) -> Motion:
    """Every input the cases read; returns the good motion."""
    joints = item_joints_for_clip()
    good = Motion(joints, 20.0, "a person walks")
    good.save(folder / "good.npz")
    (folder / "good.bvh").write_text(format_bvh(good.skeletal()))
    # Two decimals a channel: 10^6 frames of the 69 channels, near the size of the issue's 345 MB file.
    frame_line = " ".join(f"{float(value):.2f}" for value in format_bvh(good.skeletal()).splitlines()[-1].split())
    with open(folder / "million.bvh", "w") as handle:  # a real 10^6-frame BVH, as the issue's probe made
        head = format_bvh(good.skeletal()).split("MOTION")[0]
        handle.write(head + "MOTION\nFrames: 1000000\nFrame Time: 0.05\n")
        block = (frame_line + "\n") * 10_000
        for _ in range(100):
            handle.write(block)
    (folder / "bomb.npz").write_bytes(zip_bomb(good))
    (folder / "huge_shape.npz").write_bytes(
        _edit_member(
            _npz(joints=good.joints, fps=np.array(20.0)),
            "joints.npy",
            f"({len(joints)}, 22, 3)".encode(),
            b"(10000000000, 22, 3)",
        )
    )
    (folder / "fps_text.npz").write_bytes(_npz(joints=good.joints, fps=np.array("20")))
    (folder / "fps_array.npz").write_bytes(_npz(joints=good.joints, fps=np.array([20.0, 30.0])))
    (folder / "joints_text.npz").write_bytes(_npz(joints=np.full(good.joints.shape, "a"), fps=np.array(20.0)))
    (folder / "complex.npz").write_bytes(_npz(joints=good.joints * (1 + 1j), fps=np.array(20.0)))
    (folder / "fps_1e12.npz").write_bytes(_npz(joints=good.joints, fps=np.array(1e12)))
    far_key = {"keyframes": [{"frame": 10**30, "joints": {"pelvis": [0, 1, 0]}}]}
    (folder / "frame_1e30.json").write_text(json.dumps(far_key))
    (folder / "nested.json").write_text("[" * 100_000)
    body = "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n" for i in range(5000))
    (folder / "deep.bvh").write_text(
        "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n"
        + body
        + "}\n" * 5001
        + "MOTION\nFrames: 1\nFrame Time: 0.05\n0 0 0\n"
    )
    (folder / "afile").write_text("a file, not a folder")
    (folder / "notarun").mkdir()
    (folder / "notarun" / "run_config.json").write_text("{}")
    (folder / "notarun" / "metrics.jsonl").write_text("")
    return good


def item_joints_for_clip() -> np.ndarray:
    """A 60-frame clip of the built-in corpus (deterministic in its seed and index)."""
    from keytween.data.corpus import clip_item

    item = clip_item(generate_clip(clip_rng(0, 0)), "c0", "test")
    return item_joints(item)[:60]


GEN = "generate --text 'a person walks' --video none --quiet"
CASES = [  # (what the issue reported, command line after `keytween`, environment)
    ("convert --fps 1e9 (23 GB in 57 s)", "convert good.bvh out.npz --fps 1e9", {}),
    ("render --fps 1e9 (3 GB in 11 s)", "render good.npz --out out.mp4 --fps 1e9", {}),
    ("a BVH of 10^6 frames (issue's: 345 MB, 71 s, 6.4 GB)", "convert million.bvh out.npz", {}),
    ("edit --fixed-point-iters 1e9 (until killed)",
     "edit --motion good.npz --out outdir --fixed-point-iters 1000000000", {}),
    ("train --batch-size 1e8 (until killed)", "train --out outdir --batch-size 100000000 --steps 1", {}),
    ("1 MB .npz with a 1 GiB member: convert (1.34 GB, exit 0)", "convert bomb.npz out.bvh", {}),
    ("1 MB .npz with a 1 GiB member: edit (1.34 GB, exit 0)", "edit --motion bomb.npz --out outdir", {}),
    (".npz header shape (10^10, 22, 3) (traceback)", "convert huge_shape.npz out.bvh", {}),
    ("--threads 100000 (segfault): clamped, a note, work done", "--threads 100000 convert good.npz out.bvh", {}),
    ("KEYTWEEN_THREADS=100000 (segfault): clamped", "convert good.npz out2.bvh", {"KEYTWEEN_THREADS": "100000"}),
    ("--out /proc/x (traceback)", f"{GEN} --length 40 --out /proc/x", {}),
    ("--out under a file (traceback)", f"{GEN} --length 40 --out afile/x", {}),
    ("train --out FILE (traceback)", "train --out afile --steps 1", {}),
    ("serve --results /proc/x (traceback)", "serve --results /proc/x", {}),
    ("keyframe frame 10^30 (traceback)", f"{GEN} --keyframes frame_1e30.json --out outdir", {}),
    ("--seed 2**70 (traceback)", f"{GEN} --length 40 --seed {2**70} --out outdir", {}),
    ("100,000 nested [ (traceback)", f"{GEN} --keyframes nested.json --out outdir", {}),
    ("a BVH 5,000 joints deep (traceback)", "convert deep.bvh out.npz", {}),
    ("--device tpu (traceback)", f"{GEN} --length 40 --device tpu --out outdir", {}),
    ("--device cuda on a CPU build (traceback)", f"{GEN} --length 40 --device cuda --out outdir", {}),
    ("fps as a string in an .npz (traceback)", "convert fps_text.npz out.bvh", {}),
    ("fps as an array in an .npz (traceback)", "convert fps_array.npz out.bvh", {}),
    ("joints as strings in an .npz (traceback)", "convert joints_text.npz out.bvh", {}),
    ("render --size 100000x100000 (traceback)", "render good.npz --out out.mp4 --size 100000x100000", {}),
    ("train --lr nan (fails after 164 s, 6 GB)", "train --out outdir --lr nan --steps 1", {}),
    ("complex-valued joints (accepted)", "convert complex.npz out.bvh", {}),
    ("fps 1e12 in an .npz (accepted)", "convert fps_1e12.npz out.bvh", {}),
    ("edit --fixed-point-iters 0 (accepted)", "edit --motion good.npz --out outdir --fixed-point-iters 0", {}),
    ("train --time-limit -1 (accepted)", "train --out outdir --time-limit -1 --steps 1", {}),
    ("generate --length -1 (loads the model, 7 s)", f"{GEN} --length -1 --out outdir", {}),
    ("edit --lock 10:5 (wrong message)", "edit --motion good.npz --out outdir --lock 10:5", {}),
    ("train --out a non-empty folder that is no run (files replaced)", "train --out notarun --steps 1", {}),
]  # fmt: skip


def run_case(folder: Path, command: str, env: dict[str, str]) -> tuple[int | str, float, str, bool]:
    """(exit code, seconds, stderr's first line, whether it wrote anything) of one command line."""
    before = _contents(folder)
    line = f"ulimit -v {ULIMIT_KB}; exec {shlex.quote(sys.executable)} -m keytween {command}"
    environment = {**os.environ, "OMP_NUM_THREADS": "1", "KEYTWEEN_THREADS": "1", **env}
    if "--threads" in command:
        environment.pop("KEYTWEEN_THREADS")
    start = time.monotonic()
    try:
        answer = subprocess.run(
            ["bash", "-c", line], cwd=folder, env=environment, capture_output=True, text=True, timeout=TIME_LIMIT_S
        )
        code: int | str = answer.returncode
        stderr = answer.stderr
    except subprocess.TimeoutExpired:
        code, stderr = f"> {TIME_LIMIT_S} s", ""
    seconds = time.monotonic() - start
    after = _contents(folder)
    for name in sorted(set(after) - set(before), reverse=True):  # the folder as it was, for the next case
        path = folder / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
    lines = [line for line in stderr.splitlines() if line.strip()]
    return code, seconds, (lines[-1] if lines else ""), after != before


def _contents(folder: Path) -> list[str]:
    return sorted(str(path.relative_to(folder)) for path in folder.rglob("*"))


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _memory_kb(pid: int) -> dict[str, int]:
    fields = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            fields[key] = int(value.split()[0])
    return fields


def _upload(url: str, name: str, content: bytes) -> tuple[int, str]:
    boundary = "keytween-boundary"
    body = (
        (
            f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="{name}"\r\n'
            "Content-Type: application/octet-stream\r\n\r\n"
        ).encode()
        + content
        + f"\r\n--{boundary}--\r\n".encode()
    )
    request = urllib.request.Request(
        f"{url}/api/upload", data=body, headers={"content-type": f"multipart/form-data; boundary={boundary}"}
    )
    try:
        with urllib.request.urlopen(request, timeout=300) as answer:
            return answer.status, answer.read().decode()[:200]
    except urllib.error.HTTPError as error:
        return error.code, error.read().decode()[:200]


def studio_bomb(folder: Path) -> list[str]:
    """The studio's memory before and after the zip-bomb upload (after a good upload has loaded the model)."""
    port = _free_port()
    environment = {**os.environ, "OMP_NUM_THREADS": "1", "KEYTWEEN_THREADS": "1"}
    server = subprocess.Popen(
        [sys.executable, "-m", "keytween", "serve", "--port", str(port), "--results", str(folder / "studio")],
        env=environment,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(300):
            try:
                urllib.request.urlopen(f"{url}/api/jobs/{'0' * 32}", timeout=2)
            except urllib.error.HTTPError:
                break
            except OSError:
                time.sleep(0.2)
        good_status, _ = _upload(url, "good.npz", (folder / "good.npz").read_bytes())
        warm = _memory_kb(server.pid)
        bomb = (folder / "bomb.npz").read_bytes()
        start = time.monotonic()
        status, detail = _upload(url, "bomb.npz", bomb)
        seconds = time.monotonic() - start
        after = _memory_kb(server.pid)
    finally:
        server.kill()
        server.wait(10)
    growth_mb = (after["VmHWM"] - warm["VmHWM"]) / 1024
    return [
        f"- good upload first (loads the model): HTTP {good_status}; server RSS {warm['VmRSS'] / 1024:.0f} MB, "
        f"peak {warm['VmHWM'] / 1024:.0f} MB",
        f"- zip-bomb upload ({len(bomb) / 1e6:.2f} MB, a 1 GiB member): HTTP {status} in {seconds:.2f} s: {detail}",
        f"- server RSS after {after['VmRSS'] / 1024:.0f} MB, peak {after['VmHWM'] / 1024:.0f} MB: the peak grew "
        f"{growth_mb:.1f} MB",
    ]


def main() -> int:
    """Run the cases and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-studio", action="store_true", help="leave out the studio's zip-bomb measurement")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        make_files(folder)
        print(
            f"Under `ulimit -v {ULIMIT_KB}`, each command a fresh `python -m keytween` (its start, about 3 s "
            "here, included).\n"
        )
        print("| issue #16 case (as reported) | command line | exit | seconds | wrote | stderr (last line) |")
        print("|---|---|---|---|---|---|")
        for what, command, env in CASES:
            code, seconds, last, wrote = run_case(folder, command, env)
            shown = "".join(f"{key}={value} " for key, value in env.items()) + f"keytween {command}"
            last = last.replace("|", "\\|")[:150]
            print(f"| {what} | `{shown}` | {code} | {seconds:.1f} | {'yes' if wrote else 'no'} | {last} |", flush=True)
        if not args.skip_studio:
            print("\nThe studio (`keytween serve`, the shipped model, no memory limit):\n")
            for line in studio_bomb(folder):
                print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
