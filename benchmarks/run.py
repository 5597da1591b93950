"""keytween's speed benchmark on the CPU: sampling latency and throughput, training, memory, FLOPs, quality.

    python benchmarks/run.py [--quick] [--out results.json] [--threads N] [--evaluator DIR]

Prints one table per figure and writes every number to JSON. Timings are medians of several runs on
a warm MotionGenerator (model and text encoder loaded, the caption encoded once before timing). Run it on
a quiet machine: any other process on the cores disturbs every figure (the run warns when the load
average says so). docs/performance.md says what each figure means and what the targets are.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from workloads import (  # noqa: E402
    available_cores,
    corpus_clips,
    count_flops,
    example_workload,
    make_trainer,
    matmul_peak,
    time_runs,
    write_json,
)

from keytween.cli import choose_threads  # noqa: E402
from keytween.metrics import max_keyframe_error, skating_ratio  # noqa: E402
from keytween.pipeline import MotionGenerator  # noqa: E402
from keytween.sampling import PRESETS, SamplingConfig  # noqa: E402

LENGTH = 196  # frames (9.8 s at 20 fps): HumanML3D's longest clip
STEPS = 50
GUIDANCE = 2.5
BATCH = 32
REFINEMENTS = ("velocity-ratio", "gradient", "imputation")


def settings(quick: bool) -> dict:
    """How many runs and which sweeps each mode makes."""
    if quick:
        return dict(
            repeats=3,
            batch_repeats=1,
            sweep_steps=(10, 25, 50, 100),
            sweep_repeats=2,
            lengths=(60, 120, 196, 300),
            train_steps=4,
            matmul_size=2048,
            quality_clips=8,
            quality_steps=(10, 50),
            thread_scaling=False,
        )
    return dict(
        repeats=10,
        batch_repeats=3,
        sweep_steps=(10, 25, 50, 100, 1000),
        sweep_repeats=5,
        lengths=(60, 120, 196, 300),
        train_steps=20,
        matmul_size=4096,
        quality_clips=128,
        quality_steps=(10, 25, 50, 100),
        thread_scaling=True,
    )


def table(title: str, header: list[str], rows: list[list]) -> None:
    """Print a plain-text table."""
    cells = [[str(c) for c in header]] + [[f"{c:.4g}" if isinstance(c, float) else str(c) for c in r] for r in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(header))]
    print(f"\n{title}")
    for k, row in enumerate(cells):
        print("  " + "  ".join(cell.rjust(width) for cell, width in zip(row, widths, strict=True)))
        if k == 0:
            print("  " + "  ".join("-" * width for width in widths))
    sys.stdout.flush()


# ---------------------------------------------------------------------------------------------- machine
def machine(threads: int) -> dict:
    """What the figures were measured on."""
    model = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    info = {
        "cpu": model,
        "cores_machine": os.cpu_count(),
        "cores_available": available_cores(),
        "torch_threads": threads,
        "torch_interop_threads": torch.get_num_interop_threads(),
        "torch": torch.__version__,
        "python": platform.python_version(),
        "load_average_1min_at_start": load,
    }
    table(
        "Machine",
        ["cpu", "cores", "cores this process may use", "torch threads", "torch", "load avg (1 min)"],
        [[model, os.cpu_count(), info["cores_available"], threads, torch.__version__, load]],
    )
    if load is not None and load > 0.5:
        print(f"  NOTE: load average {load:.2f} at start: another process is using the CPU; timings are disturbed")
    return info


# ---------------------------------------------------------------------------------------------- sampling
def sample(
    generator: MotionGenerator,
    length: int = LENGTH,
    steps: int = STEPS,
    batch: int = 1,
    refinement: str = "velocity-ratio",
):
    """One generate() call of the example workload stretched to `length` frames."""
    text, keyframes = example_workload(length)
    sampling = SamplingConfig(steps=steps, guidance_scale=GUIDANCE, refinement=refinement)
    return generator.generate(text, keyframes, length=length, num_samples=batch, sampling=sampling)


def latency(generator: MotionGenerator, s: dict) -> dict:
    """One 196-frame motion with keyframes, 50 steps, CFG; per refinement mode."""
    results = {}
    for mode in REFINEMENTS:
        results[mode] = time_runs(lambda mode=mode: sample(generator, refinement=mode), s["repeats"]).to_dict()
    base = results["velocity-ratio"]["median_s"]
    table(
        f"Latency: 1 motion, {LENGTH} frames, walk_pick_sit keyframes, {STEPS} DDIM steps, CFG {GUIDANCE} "
        f"(target: velocity-ratio <= 1.0 s)",
        ["refinement", "median s", "min s", "max s", "runs", "x velocity-ratio"],
        [[m, r["median_s"], r["min_s"], r["max_s"], r["runs"], r["median_s"] / base] for m, r in results.items()],
    )
    return results


def throughput(generator: MotionGenerator, s: dict) -> dict:
    """Batch 32 of the same workload: motions per second."""
    timing = time_runs(lambda: sample(generator, batch=BATCH), s["batch_repeats"])
    result = {**timing.to_dict(), "batch": BATCH, "motions_per_s": round(BATCH / timing.median_s, 3)}
    table(
        f"Throughput: batch {BATCH}, {LENGTH} frames, {STEPS} steps",
        ["median s", "runs", "motions/s"],
        [[timing.median_s, timing.runs, result["motions_per_s"]]],
    )
    return result


def precision(generator: MotionGenerator, s: dict, latency_s: float, batch_s: float) -> dict:
    """The latency and batch figures again with the network under bfloat16 autocast (MotionGenerator's opt-in)."""
    fast = MotionGenerator(generator.loaded, precision="bfloat16")
    sample(fast, steps=2)
    one = time_runs(lambda: sample(fast), s["repeats"])
    batch = time_runs(lambda: sample(fast, batch=BATCH), s["batch_repeats"])
    result = {"bfloat16": {"latency": one.to_dict(), "batch": batch.to_dict()}}
    table(
        f"Precision (opt-in MotionGenerator(precision='bfloat16')): {LENGTH} frames, {STEPS} steps",
        ["precision", "1 motion median s", f"batch {BATCH} median s", "motions/s"],
        [
            ["float32", latency_s, batch_s, BATCH / batch_s],
            ["bfloat16 autocast", one.median_s, batch.median_s, BATCH / batch.median_s],
        ],
    )
    return result


def against_steps(generator: MotionGenerator, s: dict) -> list[dict]:
    """Latency of one motion against the number of DDIM steps (1000 steps runs once)."""
    rows = []
    for steps in s["sweep_steps"]:
        repeats = 1 if steps >= 1000 else s["sweep_repeats"]
        timing = time_runs(
            lambda steps=steps: sample(generator, steps=steps), repeats, warmup=0 if steps >= 1000 else 1
        )
        rows.append({"steps": steps, **timing.to_dict(), "ms_per_step": round(1000 * timing.median_s / steps, 2)})
    table(
        f"Latency against steps ({LENGTH} frames, batch 1)",
        ["steps", "median s", "runs", "ms/step"],
        [[r["steps"], r["median_s"], r["runs"], r["ms_per_step"]] for r in rows],
    )
    return rows


def against_length(generator: MotionGenerator, s: dict) -> list[dict]:
    """Latency of one motion against its length in frames."""
    rows = []
    for length in s["lengths"]:
        timing = time_runs(lambda length=length: sample(generator, length=length), s["sweep_repeats"])
        rows.append({"frames": length, **timing.to_dict()})
    table(
        f"Latency against length ({STEPS} steps, batch 1)",
        ["frames", "seconds of motion", "median s", "runs"],
        [[r["frames"], r["frames"] / generator.fps, r["median_s"], r["runs"]] for r in rows],
    )
    return rows


def flops(generator: MotionGenerator, peak: dict, latency_s: float, batch_s: float) -> dict:
    """FLOPs of one sampling run and the fraction of the measured matmul peak that batch 1 and batch 32 reach.
    Per run = fixed + steps x per step, read from 1- and 2-step runs (every step does the same products)."""
    result = {}
    for batch, seconds in ((1, latency_s), (BATCH, batch_s)):
        one, two = (count_flops(lambda k=k, b=batch: sample(generator, steps=k, batch=b)) for k in (1, 2))
        per_run = one + (STEPS - 1) * (two - one)
        achieved = per_run / seconds / 1e9
        result[f"batch_{batch}"] = {
            "gflop_per_step": round((two - one) / 1e9, 3),
            "gflop_per_run": round(per_run / 1e9, 2),
            "median_s": seconds,
            "achieved_gflops": round(achieved, 1),
            "fraction_of_peak": round(achieved / peak["gflops"], 3),
        }
    table(
        f"FLOPs of sampling ({LENGTH} frames, {STEPS} steps, CFG doubles the network batch) against the "
        f"measured matmul peak {peak['gflops']} GFLOP/s (target: batch {BATCH} >= 50 %)",
        ["batch", "GFLOP/step", "GFLOP/run", "median s", "GFLOP/s", "% of peak"],
        [
            [
                k.split("_")[1],
                r["gflop_per_step"],
                r["gflop_per_run"],
                r["median_s"],
                r["achieved_gflops"],
                100 * r["fraction_of_peak"],
            ]
            for k, r in result.items()
        ],
    )
    return result


def thread_scaling(generator: MotionGenerator, s: dict, threads: int) -> list[dict]:
    """The latency figure at 1, 2, ... threads up to the thread count in use."""
    rows = []
    counts = sorted({1, *(n for n in (2, 4, 8, 16) if n < threads), threads})
    for count in counts:
        torch.set_num_threads(count)
        timing = time_runs(lambda: sample(generator), s["sweep_repeats"])
        rows.append({"threads": count, **timing.to_dict()})
    torch.set_num_threads(threads)
    table(
        "Latency against torch threads (1 motion, 196 frames, 50 steps)",
        ["threads", "median s", "runs"],
        [[r["threads"], r["median_s"], r["runs"]] for r in rows],
    )
    return rows


# ---------------------------------------------------------------------------------------------- training
def training(s: dict) -> dict:
    """Step time of the shipped architecture at batch 32 on built-in clips, after two warm-up steps."""
    warmup = 2
    with tempfile.TemporaryDirectory() as folder:
        previous = os.environ.get("KEYTWEEN_CACHE")
        os.environ["KEYTWEEN_CACHE"] = folder  # a private caption cache: never read or grow the user's
        try:
            items = corpus_clips("train", 2 * BATCH)
            trainer = make_trainer(f"{folder}/run", items, BATCH, warmup + s["train_steps"])
            trainer.run()
            records = [json.loads(line) for line in (Path(folder) / "run" / "metrics.jsonl").read_text().splitlines()]
        finally:
            if previous is None:
                os.environ.pop("KEYTWEEN_CACHE")
            else:
                os.environ["KEYTWEEN_CACHE"] = previous
    seconds = [r["seconds"] for r in records if "loss" in r]
    steps = np.diff(seconds)[warmup - 1 :]  # seconds[i] is logged at the end of step i
    median = float(np.median(steps))
    result = {
        "batch": BATCH,
        "steps_timed": len(steps),
        "step_median_s": round(median, 4),
        "step_min_s": round(float(steps.min()), 4),
        "samples_per_s": round(BATCH / median, 2),
    }
    table(
        f"Training: batch {BATCH}, clips up to {LENGTH} frames, AdamW + EMA, after {warmup} warm-up steps",
        ["median s/step", "min s/step", "steps timed", "samples/s"],
        [[median, result["step_min_s"], len(steps), result["samples_per_s"]]],
    )
    return result


# ---------------------------------------------------------------------------------------------- memory
def memory(threads: int) -> dict:
    """Peak resident memory of a fresh process per workload (sampling at 50 steps, training a few steps)."""
    probe = str(Path(__file__).resolve().parent / "probe.py")
    cases = {
        "idle (model + text encoder loaded)": ["idle"],
        "sampling, batch 1": ["sampling", "--batch", "1"],
        f"sampling, batch {BATCH}": ["sampling", "--batch", str(BATCH)],
        f"training, batch {BATCH}": ["training", "--batch", str(BATCH), "--steps", "3"],
    }
    result = {}
    for name, arguments in cases.items():
        done = subprocess.run(
            [sys.executable, probe, *arguments, "--threads", str(threads)], capture_output=True, text=True, check=False
        )
        lines = done.stdout.strip().splitlines()
        result[name] = json.loads(lines[-1])["peak_rss_mb"] if done.returncode == 0 and lines else None
        if result[name] is None:
            print(f"  NOTE: the memory probe '{name}' failed:\n{done.stderr[-2000:]}")
    table(
        "Peak memory (peak RSS, VmHWM, of a fresh process per row)",
        ["workload", "peak RSS MB"],
        [[name, mb] for name, mb in result.items()],
    )
    return result


# ---------------------------------------------------------------------------------------------- quality
def load_evaluator(path: str | None):
    """(evaluator, fid) when keytween has a learned motion evaluator that loads, else (None, why not)."""
    try:
        from keytween.evaluator import Evaluator
        from keytween.metrics_embedding import fid

        return Evaluator.load(path), fid
    except Exception as error:  # noqa: BLE001 - any failure only drops the FID column, with the reason printed
        return None, f"{type(error).__name__}: {error}"


def quality(generator: MotionGenerator, s: dict, evaluator_path: str | None) -> dict:
    """Keyframe error, foot skating and FID against steps on built-in test clips, in-betweening keyframes
    (first, last and 5 random frames, full body) taken from each clip, one motion per clip and setting."""
    from keytween.data.corpus import item_joints
    from keytween.keyframes import inbetween_keyframes

    clips = corpus_clips("test", s["quality_clips"])
    reals = [item_joints(item) for item in clips]
    cases = [(f"{steps} steps", {"steps": steps}) for steps in s["quality_steps"]]
    fast = PRESETS["fast"]
    cases.append(("fast preset", {"steps": fast.steps, "timestep_spacing": fast.timestep_spacing}))
    evaluator, fid = load_evaluator(evaluator_path)
    if evaluator is None:
        print(f"\n  NOTE: no FID column: keytween.evaluator is not usable here ({fid})")
    else:
        real_embeddings = evaluator.encode_motions(reals, generator.fps)
    rows = []
    for name, options in cases:
        started = time.perf_counter()
        motions, errors = [], []
        for i, (item, real) in enumerate(zip(clips, reals, strict=True)):
            keyframes = inbetween_keyframes(real, np.random.default_rng(i), k=5)
            sampling = SamplingConfig(guidance_scale=GUIDANCE, **options)
            motion = generator.generate(
                item.captions[0].text, keyframes, length=len(real), seed=i, sampling=sampling
            ).motions[0]
            motions.append(motion.joints)
            errors.append(max_keyframe_error(motion.joints, keyframes))
        row = {
            "setting": name,
            **options,
            "clips": len(clips),
            "max_keyframe_error_cm": 100 * float(np.max(errors)),
            "skating_ratio": float(np.mean(skating_ratio(motions, generator.fps))),
            "seconds": round(time.perf_counter() - started, 2),
        }
        if evaluator is not None:
            row["fid"] = float(fid(real_embeddings, evaluator.encode_motions(motions, generator.fps)))
        rows.append(row)
    real_skating = float(np.mean(skating_ratio(reals, generator.fps)))
    reference = next((r.get("fid") for r in rows if r.get("steps") == STEPS), None)
    header = ["setting", "max keyframe error cm", "skating ratio", "FID", "FID / 50 steps", "seconds"]
    table(
        f"Quality against steps ({len(clips)} built-in test clips, in-betweening keyframes; real clips' "
        f"skating ratio {real_skating:.3f}; target: fast preset FID <= 1.5 x 50 steps, keyframe error 0)",
        header,
        [
            [
                r["setting"],
                f"{r['max_keyframe_error_cm']:.3f}",
                r["skating_ratio"],
                r.get("fid", "n/a"),
                r["fid"] / reference if reference and "fid" in r else "n/a",
                r["seconds"],
            ]
            for r in rows
        ],
    )
    return {"rows": rows, "real_skating_ratio": real_skating, "fid_note": None if evaluator else fid}


# ---------------------------------------------------------------------------------------------- main
def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer runs and clips, no 1000-step run (a smoke run)")
    parser.add_argument("--out", default="benchmark-results.json", help="JSON file for every figure")
    parser.add_argument(
        "--threads", type=int, help="torch threads (default: keytween's choice, the cores not busy with other work)"
    )
    parser.add_argument(
        "--skip", nargs="*", default=[], choices=("training", "memory", "quality"), help="leave sections out"
    )
    parser.add_argument("--evaluator", help="evaluator folder for the FID column (default: the shipped one)")
    args = parser.parse_args()
    s = settings(args.quick)
    threads = choose_threads(args.threads) or torch.get_num_threads()
    torch.set_num_threads(threads)
    started = time.perf_counter()
    results: dict = {"mode": "quick" if args.quick else "full", "settings": s, "machine": machine(threads)}
    peak = matmul_peak(s["matmul_size"], 10)
    results["matmul_peak"] = peak
    table(
        "Measured float32 matmul peak (torch.matmul, median of 10)", ["n", "GFLOP/s"], [[peak["size"], peak["gflops"]]]
    )

    generator = MotionGenerator()
    sample(generator, steps=2)  # loads the text encoder and encodes the caption
    results["latency"] = latency(generator, s)
    results["throughput"] = throughput(generator, s)
    results["precision"] = precision(
        generator, s, results["latency"]["velocity-ratio"]["median_s"], results["throughput"]["median_s"]
    )
    results["against_steps"] = against_steps(generator, s)
    results["against_length"] = against_length(generator, s)
    results["flops"] = flops(
        generator, peak, results["latency"]["velocity-ratio"]["median_s"], results["throughput"]["median_s"]
    )
    if s["thread_scaling"]:
        results["thread_scaling"] = thread_scaling(generator, s, threads)
    if "training" not in args.skip:
        results["training"] = training(s)
    if "memory" not in args.skip:
        results["memory"] = memory(threads)
    if "quality" not in args.skip:
        results["quality"] = quality(generator, s, args.evaluator)
    results["machine"]["load_average_1min_at_end"] = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    results["benchmark_seconds"] = round(time.perf_counter() - started, 1)
    write_json(args.out, results)
    print(f"\nwrote {args.out} ({results['benchmark_seconds']:.0f} s)")


if __name__ == "__main__":
    main()
