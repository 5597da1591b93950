"""What a user waits for around a generation: a cold `keytween generate`, a warm library call, the MP4 preview,
threads beside a busy process, and the studio's start.

    .venv/bin/python benchmarks/startup.py [--runs 5] [--src SRC] [--baseline OLD_SRC] [--skip busy studio]
        [--out startup.json]

Every figure is the median of --runs runs, in one run of this script, so that the ratios compare like with
like. Sections:

- cold CLI: wall time of `python -m keytween --threads T generate --text ... --length 196 --video none`
  (a new process each run: imports, model load, text encoder, generation, NPZ/BVH/report), for T = 1
  and 2, beside the generation's own time (report.json's seconds_taken).
- busy: the same with one more process spinning on a core (a pure-Python loop) beside it: two threads
  should never be slower than one.
- policies: a warm generation at 1 and 2 threads beside the busy process, with libgomp's default
  waiting and with OMP_WAIT_POLICY=PASSIVE (what the `keytween` command sets).
- warm API: MotionGenerator.generate() of the same request in this process, after a first call.
- MP4: render_motion() of that motion (196 frames), wall time and CPU time (this process's drawing plus
  the encoder's), against the warm generation's wall and CPU time.
- studio: seconds from starting `python -m keytween serve` to its port accepting connections.

--src runs another source tree's keytween (its src folder) in the subprocesses and in this process, e.g. a
checkout of an older commit; --baseline times another tree's cold CLI in turn with this one's (before and
after under the same load). The 1-minute load average is printed at the start and end: figures taken
beside other work are only comparable within a run.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PROMPT = "a person walks forward"
LENGTH = 196


def median(values: list[float]) -> float:
    return float(statistics.median(values))


def child_env(src: Path | None) -> dict[str, str]:
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = str(src) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def cold_cli(runs: int, threads: int, src: Path | None, folder: Path) -> dict:
    """Median wall time of a fresh `keytween generate` process, and of its generation (report.json)."""
    walls, generations = [], []
    for _ in range(runs):
        wall, generation = cold_run(threads, src, folder)
        walls.append(wall)
        generations.append(generation)
    return {"threads": threads, "wall_s": median(walls), "generation_s": median(generations), "runs": walls}


def cold_run(threads: int, src: Path | None, folder: Path) -> tuple[float, float]:
    """(wall seconds, generation seconds) of one fresh `keytween generate` process."""
    command = [sys.executable, "-m", "keytween", "--threads", str(threads), "generate", "--text", PROMPT]
    command += ["--length", str(LENGTH), "--video", "none", "--out", str(folder), "--force", "--quiet"]
    started = time.perf_counter()
    subprocess.run(command, check=True, env=child_env(src), stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - started
    return wall, json.loads((folder / "report.json").read_text())["seconds_taken"]


def compare_cold(runs: int, src: Path | None, baseline: Path, folder: Path) -> dict:
    """The cold CLI (1 thread) of src and of another tree, runs taken in turn so that both see the same load."""
    ours, theirs = [], []
    for _ in range(runs):
        ours.append(cold_run(1, src, folder)[0])
        theirs.append(cold_run(1, baseline, folder)[0])
    return {"wall_s": median(ours), "baseline_wall_s": median(theirs), "runs": ours, "baseline_runs": theirs}


def spinner() -> subprocess.Popen:
    """A process that keeps one core busy until killed."""
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


WARM_TIMING = """
import statistics, sys, time
import torch
torch.set_num_threads(int(sys.argv[1]))
from keytween import MotionGenerator
generator = MotionGenerator()
generator.generate({prompt!r}, length={length})
times = []
for _ in range(int(sys.argv[2])):
    started = time.perf_counter()
    generator.generate({prompt!r}, length={length})
    times.append(time.perf_counter() - started)
print(statistics.median(times))
"""


def wait_policies(runs: int, src: Path | None) -> list[dict]:
    """Median warm generation at 1 and 2 threads beside a busy process, with libgomp's default waiting
    (spinning a while) and with OMP_WAIT_POLICY=PASSIVE, each in a fresh process (libgomp reads it once)."""
    rows = []
    busy = spinner()
    try:
        for policy in ("default", "PASSIVE"):
            env = child_env(src)
            env.pop("OMP_WAIT_POLICY", None)
            if policy != "default":
                env["OMP_WAIT_POLICY"] = policy
            for threads in (1, 2):
                code = WARM_TIMING.format(prompt=PROMPT, length=LENGTH)
                command = [sys.executable, "-c", code, str(threads), str(runs)]
                seconds = float(subprocess.run(command, check=True, env=env, capture_output=True, text=True).stdout)
                rows.append({"policy": policy, "threads": threads, "generation_s": seconds})
                print(
                    f"warm generation beside a busy process, OpenMP waiting {policy}, {threads} thread(s): "
                    f"{seconds:.2f} s"
                )
    finally:
        busy.kill()
        busy.wait()
    return rows


def cpu_seconds() -> tuple[float, float]:
    """CPU seconds of this process and of its finished children (the encoder)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, children.ru_utime + children.ru_stime


def warm_and_mp4(runs: int, threads: int, folder: Path) -> dict:
    """Median warm generation and MP4 preview of it, wall and CPU."""
    import torch

    from keytween import MotionGenerator, render_motion

    torch.set_num_threads(threads)
    generator = MotionGenerator()
    motion = generator.generate(PROMPT, length=LENGTH).motions[0]
    generations, generation_cpu, mp4s, mp4_draw, mp4_encode = [], [], [], [], []
    for _ in range(runs):
        before, started = cpu_seconds(), time.perf_counter()
        motion = generator.generate(PROMPT, length=LENGTH).motions[0]
        generations.append(time.perf_counter() - started)
        generation_cpu.append(cpu_seconds()[0] - before[0])
    render_motion(motion, folder / "warm-up.mp4")
    for _ in range(runs):
        before, started = cpu_seconds(), time.perf_counter()
        render_motion(motion, folder / "preview.mp4")
        mp4s.append(time.perf_counter() - started)
        after = cpu_seconds()
        mp4_draw.append(after[0] - before[0])
        mp4_encode.append(after[1] - before[1])
    return {
        "threads": threads,
        "generation_s": median(generations),
        "generation_cpu_s": median(generation_cpu),
        "mp4_s": median(mp4s),
        "mp4_drawing_cpu_s": median(mp4_draw),
        "mp4_encoder_cpu_s": median(mp4_encode),
        "mp4_frames": motion.num_frames,
    }


def studio_listens(runs: int, src: Path | None, folder: Path) -> dict:
    """Median seconds from starting `keytween serve` to its port accepting a connection."""
    times = []
    for _ in range(runs):
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        command = [sys.executable, "-m", "keytween", "serve", "--port", str(port), "--results", str(folder)]
        started = time.perf_counter()
        server = subprocess.Popen(command, env=child_env(src), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            while True:
                if server.poll() is not None:
                    raise RuntimeError(f"keytween serve exited with code {server.returncode}")
                try:
                    socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                    break
                except OSError:
                    time.sleep(0.02)
            times.append(time.perf_counter() - started)
        finally:
            server.terminate()
            server.wait(10)
    return {"listen_s": median(times), "runs": times}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5, help="runs per figure (default 5); the median is shown")
    parser.add_argument("--src", type=Path, help="the src folder of the keytween to time (default: the importable one)")
    parser.add_argument(
        "--baseline",
        type=Path,
        help="another src folder (e.g. an older checkout's): its cold CLI timed in turn with ours",
    )
    parser.add_argument("--skip", nargs="*", default=[], choices=("cold", "busy", "policies", "warm", "studio"))
    parser.add_argument("--out", type=Path, help="also write the figures here as JSON")
    args = parser.parse_args()
    sys.stdout.reconfigure(line_buffering=True)  # each figure shows as soon as it is measured
    if args.src is not None:
        sys.path.insert(0, str(args.src.resolve()))
        args.src = args.src.resolve()
    results: dict = {"load_average_start": os.getloadavg()[0], "runs": args.runs, "cores": os.cpu_count()}
    print(f"load average at start {results['load_average_start']:.2f}; medians of {args.runs} runs")
    with tempfile.TemporaryDirectory(prefix="keytween-startup-") as temp:
        folder = Path(temp)
        if "cold" not in args.skip:
            results["cold"] = [cold_cli(args.runs, threads, args.src, folder / "out") for threads in (1, 2)]
            for row in results["cold"]:
                print(
                    f"cold CLI, {row['threads']} thread(s): {row['wall_s']:.2f} s wall "
                    f"({row['generation_s']:.2f} s of it generating)"
                )
        if args.baseline is not None:
            results["compare"] = row = compare_cold(args.runs, args.src, args.baseline.resolve(), folder / "out")
            print(
                f"cold CLI, 1 thread, runs in turn: {row['wall_s']:.2f} s here, {row['baseline_wall_s']:.2f} s "
                f"for {args.baseline} ({row['baseline_wall_s'] / row['wall_s']:.2f}x)"
            )
        if "busy" not in args.skip:
            busy = spinner()
            try:
                results["busy"] = [cold_cli(args.runs, threads, args.src, folder / "out") for threads in (1, 2)]
            finally:
                busy.kill()
                busy.wait()
            one, two = results["busy"]
            for row in results["busy"]:
                print(
                    f"cold CLI beside a busy process, {row['threads']} thread(s): {row['wall_s']:.2f} s wall "
                    f"({row['generation_s']:.2f} s generating)"
                )
            print(
                f"  2 threads / 1 thread beside a busy process: {two['wall_s'] / one['wall_s']:.2f}x wall, "
                f"{two['generation_s'] / one['generation_s']:.2f}x generating"
            )
        if "policies" not in args.skip:
            results["policies"] = wait_policies(args.runs, args.src)
        if "warm" not in args.skip:
            results["warm"] = warm = warm_and_mp4(args.runs, 1, folder)
            mp4_cpu = warm["mp4_drawing_cpu_s"] + warm["mp4_encoder_cpu_s"]
            print(f"warm API generate, 1 thread: {warm['generation_s']:.3f} s ({warm['generation_cpu_s']:.3f} s CPU)")
            print(
                f"MP4 of {warm['mp4_frames']} frames: {warm['mp4_s']:.2f} s wall, {mp4_cpu:.2f} s CPU "
                f"({warm['mp4_drawing_cpu_s']:.2f} drawing + {warm['mp4_encoder_cpu_s']:.2f} encoding)"
            )
            print(
                f"  MP4 / generation: {warm['mp4_s'] / warm['generation_s']:.2f}x wall, "
                f"{mp4_cpu / warm['generation_cpu_s']:.2f}x CPU"
            )
            if "cold" in results:
                cold = results["cold"][0]["wall_s"]
                print(f"  cold CLI / warm API (1 thread): {cold / warm['generation_s']:.1f}x")
        if "studio" not in args.skip:
            results["studio"] = studio_listens(args.runs, args.src, folder / "studio")
            print(f"studio listens after {results['studio']['listen_s']:.2f} s")
    results["load_average_end"] = os.getloadavg()[0]
    print(f"load average at end {results['load_average_end']:.2f}")
    if args.out:
        args.out.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
