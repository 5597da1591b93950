"""Everything a user waits for, in one run: a cold `keytween generate`, a warm library call, the MP4 preview
against the generation, the studio's start, the studio answering 1, 4 and 8 clients at once (network
calls shared and not), and the network at batch 1, 4 and 32 against this CPU's measured convolution peak.

    .venv/bin/python benchmarks/instant.py [--runs 5] [--threads 1] [--clients 1 4 8] [--batch-rows 16 2]
        [--skip cold mp4 studio clients network] [--out instant.json]

Every figure is a median of --runs runs taken in this one run, so ratios compare like with like on a
machine that other work shares (the 1-minute load average is printed at the start and the end).

- cold CLI: wall time of a fresh `python -m keytween --threads T generate --text ... --length 196 --video
  none` and the generation's own seconds (report.json).
- warm API / MP4: MotionGenerator.generate() of that request in this process after a first call (and the
  seconds of it spent in network calls and in the skeleton solve), and
  render_motion() of its motion (196 frames) with the default camera and with a fixed one, drawn and
  encoded in two halves at once and by one process (keytween.render.forked; alternated run by run, and
  which of the two the default takes at this load): wall time, and CPU time (this process's drawing, its
  forked copy's and the encoders'). Each run generates, then makes its MP4s, so that a run's figures share
  the load; the wall ratio is the median of each run's MP4 over that run's generation.
- studio listens: seconds from starting `python -m keytween serve` to its port accepting a connection,
  and to its model being ready (/api/info answered).
- clients: a studio (its own process) with the model loaded; N clients post a generation each at once
  (196 frames, default steps, different seeds) and wait for it; the slowest client's seconds over one
  client's, with the network calls shared (the studio's default) and not shared (batch rows 2).
- network: one network call (both guidance branches: 2 rows a motion) at batch 1, 4 and 32, float32 and
  bfloat16 autocast, its FLOPs (torch's FlopCounterMode) and GFLOP/s against the convolution peak: the
  best of a few large Conv1d layers' GFLOP/s at this thread count.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from startup import LENGTH, PROMPT, cold_cli, cpu_seconds, median  # noqa: E402

SERVER = """
import sys, uvicorn
from keytween.commands.sampling_options import load_generator
from keytween.studio.app import StudioLimits, create_app
from keytween.studio.lazy import LazyApp
import argparse, torch
torch.set_num_threads(int(sys.argv[3]))
args = argparse.Namespace(model=None, device="cpu")
limits = StudioLimits(max_queue=64, batch_rows=int(sys.argv[2]))
app = LazyApp(lambda: create_app(lambda: load_generator(args), sys.argv[4], limits), lambda a: a.state.studio.warm())
uvicorn.run(app, host="127.0.0.1", port=int(sys.argv[1]), log_level="warning")
"""


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def request(url: str, body: dict | None = None, timeout: float = 300.0) -> dict:
    data = None if body is None else json.dumps(body).encode()
    headers = {"content-type": "application/json"} if data else {}
    with urllib.request.urlopen(urllib.request.Request(url, data=data, headers=headers), timeout=timeout) as answer:
        return json.loads(answer.read())


def wait_listening(port: int, process: subprocess.Popen) -> None:
    while True:
        if process.poll() is not None:
            raise RuntimeError(f"the studio exited with code {process.returncode}")
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.02)


def studio_start(runs: int, folder: Path) -> dict:
    """Median seconds from `keytween serve` to listening, and to /api/info answering (the model loaded)."""
    listens, readies = [], []
    for _ in range(runs):
        port = free_port()
        command = [sys.executable, "-m", "keytween", "serve", "--port", str(port), "--results", str(folder)]
        started = time.perf_counter()
        server = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            wait_listening(port, server)
            listens.append(time.perf_counter() - started)
            request(f"http://127.0.0.1:{port}/api/info")
            readies.append(time.perf_counter() - started)
        finally:
            server.terminate()
            server.wait(10)
    return {"listen_s": median(listens), "ready_s": median(readies), "listen_runs": listens}


def clients(counts: list[int], runs: int, batch_rows: int, threads: int, folder: Path) -> list[dict]:
    """Per client count: the median over runs of the slowest client's seconds (post to result), in one studio."""
    port = free_port()
    server = subprocess.Popen(
        [sys.executable, "-c", SERVER, str(port), str(batch_rows), str(threads), str(folder)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        wait_listening(port, server)
        request(base + "/api/info")  # the model loaded and warmed
        one_job(base, 0)  # a first generation, as a user's first would have been answered already
        rows = []
        for count in counts:
            slowest = []
            for run in range(runs):
                times: list[float] = [0.0] * count
                go = threading.Barrier(count)

                def client(i: int, run: int = run, times: list[float] = times, go: threading.Barrier = go) -> None:
                    go.wait()
                    times[i] = one_job(base, 1000 * run + i)

                workers = [threading.Thread(target=client, args=(i,)) for i in range(count)]
                for worker in workers:
                    worker.start()
                for worker in workers:
                    worker.join()
                slowest.append(max(times))
            rows.append({"clients": count, "batch_rows": batch_rows, "slowest_s": median(slowest), "runs": slowest})
    finally:
        server.terminate()
        server.wait(10)
    return rows


def one_job(base: str, seed: int) -> float:
    started = time.perf_counter()
    job = request(base + "/api/generate", {"text": PROMPT, "length": LENGTH, "seed": seed, "steps": 25})
    while job["state"] not in ("done", "failed"):
        job = request(f"{base}/api/jobs/{job['id']}?wait=10")
    if job["state"] != "done":
        raise RuntimeError(f"a studio job failed: {job['error']}")
    return time.perf_counter() - started


MP4_MODES = {"two halves": True, "one process": False}  # keytween.render.forked: two halves drawn at once, or not


def warm_and_mp4(runs: int, folder: Path) -> dict:
    """Median warm generation and MP4 preview of it (default and fixed camera), wall and CPU seconds."""
    from keytween import MotionGenerator, render_motion

    generator = MotionGenerator()
    generator.generate(PROMPT, length=LENGTH)
    network_seconds = [0.0]
    plain_network = generator._network

    def timed_network(*args: object) -> object:
        started = time.perf_counter()
        output = plain_network(*args)
        network_seconds[0] += time.perf_counter() - started
        return output

    generator._network = timed_network
    from keytween.render import forked

    motion = generator.generate(PROMPT, length=LENGTH).motions[0]
    for camera in ("auto", "fixed"):
        render_motion(motion, folder / "warm-up.mp4", camera=camera)
    generations, generation_cpu, networks, solves = [], [], [], []
    videos: dict = {camera: {mode: {"walls": [], "cpus": []} for mode in MP4_MODES} for camera in ("auto", "fixed")}
    for _ in range(runs):  # a generation, then its MP4 each way: every figure of a run under the same load
        network_seconds[0] = 0.0
        before, started = cpu_seconds(), time.perf_counter()
        result = generator.generate(PROMPT, length=LENGTH)
        generations.append(time.perf_counter() - started)
        generation_cpu.append(cpu_seconds()[0] - before[0])
        networks.append(network_seconds[0])
        solves.append(result.info.solve_seconds)
        motion = result.motions[0]
        for camera, modes in videos.items():
            for mode, halves in MP4_MODES.items():
                forked.HALVES = halves
                before, started = cpu_seconds(), time.perf_counter()
                render_motion(motion, folder / "preview.mp4", camera=camera)
                modes[mode]["walls"].append(time.perf_counter() - started)
                after = cpu_seconds()
                modes[mode]["cpus"].append(after[0] - before[0] + after[1] - before[1])
                modes[mode]["bytes"] = (folder / "preview.mp4").stat().st_size
        forked.HALVES = None
    row = {"generation_s": median(generations), "generation_cpu_s": median(generation_cpu),
           "network_s": median(networks), "solve_s": median(solves),
           "mp4_default": "two halves" if forked.use_halves(len(motion.joints)) else "one process"}  # fmt: skip
    for camera, modes in videos.items():
        for figures in modes.values():
            figures["mp4_s"], figures["mp4_cpu_s"] = median(figures["walls"]), median(figures["cpus"])
            # Each run's MP4 over that run's generation: the ratio under the load both saw.
            figures["ratio_runs"] = [w / g for w, g in zip(figures["walls"], generations, strict=True)]
            figures["ratio"] = median(figures["ratio_runs"])
        row[camera] = modes
    return row


def conv_peak(threads: int) -> float:
    """GFLOP/s of the fastest of a few large float32 Conv1d layers (a shape of the network's, at batch 64)."""
    import torch

    torch.set_num_threads(threads)
    best = 0.0
    with torch.inference_mode():
        for channels, frames in ((192, 102), (384, 102), (256, 256)):
            conv = torch.nn.Conv1d(channels, channels, 5, padding=2)
            x = torch.randn(64, channels, frames)
            for _ in range(3):
                conv(x)
            times = []
            for _ in range(7):
                started = time.perf_counter()
                conv(x)
                times.append(time.perf_counter() - started)
            flops = 2 * 64 * channels * channels * 5 * frames
            best = max(best, flops / statistics.median(times) / 1e9)
    return best


def network(threads: int, runs: int) -> list[dict]:
    """One network call (2 rows a motion: both guidance branches) at batch 1, 4 and 32, float32 and bfloat16."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from keytween import MotionGenerator
    from keytween.motion import Keyframes
    from keytween.refinement import Constraints, Placement

    torch.set_num_threads(threads)
    generator = MotionGenerator()
    frames = generator.network_frames(LENGTH)
    constraints = Constraints(Keyframes.empty(), LENGTH, Placement(), "cpu")
    rows = []
    for batch in (1, 4, 32):
        run = generator._conditions([PROMPT] * batch, constraints, frames, LENGTH)
        estimate = generator.normalizer.denormalize(torch.zeros(batch, frames, 263))
        encoding = generator._encode(run, estimate)
        sample = torch.randn(2 * batch, frames, 263)
        timesteps = torch.full((2 * batch,), 500)
        # Counted through torch's own conv1d (the counter does not see keytween.prepack's oneDNN calls, which
        # inference takes and a call with gradients enabled does not).
        counter = FlopCounterMode(display=False)
        with torch.enable_grad(), counter:
            generator.model.denoise(sample, timesteps, encoding)
        flops = counter.get_total_flops()
        with torch.inference_mode():
            for precision in ("float32", "bfloat16"):
                generator.precision = precision
                for _ in range(3):
                    generator._network(sample, timesteps, encoding)
                times = []
                for _ in range(max(runs, 5)):
                    started = time.perf_counter()
                    generator._network(sample, timesteps, encoding)
                    times.append(time.perf_counter() - started)
                seconds = statistics.median(times)
                rows.append({"batch": batch, "precision": precision, "call_ms": 1000 * seconds, "gflop": flops / 1e9,
                             "gflops_per_s": flops / seconds / 1e9})  # fmt: skip
        generator.precision = "float32"
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5, help="runs per figure (default 5); the median is shown")
    parser.add_argument("--threads", type=int, default=1, help="torch threads of every part (default 1)")
    parser.add_argument("--clients", type=int, nargs="+", default=[1, 4, 8], help="client counts (default 1 4 8)")
    parser.add_argument("--batch-rows", type=int, nargs="+", default=[16, 2],
                        help="the studio's rows a shared network call (default 16, and 2: not shared)")  # fmt: skip
    parser.add_argument("--skip", nargs="*", default=[], choices=("cold", "mp4", "studio", "clients", "network"))
    parser.add_argument("--out", type=Path, help="also write the figures here as JSON")
    args = parser.parse_args()
    sys.stdout.reconfigure(line_buffering=True)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as the keytween command sets it, before torch loads
    results: dict = {"load_average_start": os.getloadavg()[0], "runs": args.runs, "threads": args.threads}
    print(f"load average at start {results['load_average_start']:.2f}, {args.threads} thread(s), {args.runs} runs")
    with tempfile.TemporaryDirectory() as temp:
        folder = Path(temp)
        if "cold" not in args.skip:
            results["cold"] = cold = cold_cli(args.runs, args.threads, None, folder / "out")
            print(
                f"cold CLI generate --video none: {cold['wall_s']:.2f} s wall ({cold['generation_s']:.2f} s generating)"
            )
        if "mp4" not in args.skip:
            import torch

            torch.set_num_threads(args.threads)
            results["warm"] = warm = warm_and_mp4(args.runs, folder)
            print(
                f"warm API generate: {warm['generation_s']:.3f} s ({warm['generation_cpu_s']:.3f} s CPU; network "
                f"calls {warm['network_s']:.3f} s, skeleton solve {warm['solve_s']:.3f} s)"
            )
            print(f"MP4s are drawn in {warm['mp4_default']} at this load (keytween.render.forked.use_halves)")
            for camera in ("auto", "fixed"):
                for mode, mp4 in warm[camera].items():
                    print(
                        f"MP4 of {LENGTH} frames, {camera} camera, {mode}: {mp4['mp4_s']:.2f} s wall "
                        f"({mp4['ratio']:.2f}x the generation, median of each run's), {mp4['mp4_cpu_s']:.2f} s CPU "
                        f"({mp4['mp4_cpu_s'] / warm['generation_cpu_s']:.2f}x), {mp4['bytes'] / 1e6:.2f} MB"
                    )
            if "cold" in results:
                print(f"  cold CLI / warm API: {results['cold']['wall_s'] / warm['generation_s']:.1f}x")
        if "studio" not in args.skip:
            results["studio"] = studio = studio_start(args.runs, folder / "studio")
            print(
                f"studio listens after {studio['listen_s']:.2f} s, its model is ready after {studio['ready_s']:.2f} s"
            )
        if "clients" not in args.skip:
            results["clients"] = []
            for batch_rows in args.batch_rows:
                rows = clients(args.clients, max(1, args.runs // 2), batch_rows, args.threads, folder / "clients")
                results["clients"] += rows
                one = rows[0]["slowest_s"]
                shared = f"shared ({batch_rows} rows a call)" if batch_rows > 2 else "not shared"
                for row in rows:
                    print(
                        f"studio, {row['clients']} client(s) at once, network calls {shared}: slowest answered "
                        f"after {row['slowest_s']:.2f} s ({row['slowest_s'] / one:.2f}x one client's)"
                    )
        if "network" not in args.skip:
            results["conv_peak_gflops"] = peak = conv_peak(args.threads)
            results["network"] = network(args.threads, args.runs)
            print(f"convolution peak (large Conv1d, float32): {peak:.1f} GFLOP/s")
            for row in results["network"]:
                print(
                    f"network at batch {row['batch']} ({2 * row['batch']} rows), {row['precision']}: "
                    f"{row['call_ms']:.1f} ms a call, {row['gflop']:.2f} GFLOP, {row['gflops_per_s']:.1f} GFLOP/s "
                    f"({100 * row['gflops_per_s'] / peak:.0f} % of the peak)"
                )
    results["load_average_end"] = os.getloadavg()[0]
    print(f"load average at end {results['load_average_end']:.2f}")
    if args.out:
        args.out.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
