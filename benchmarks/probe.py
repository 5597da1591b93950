"""Peak memory of one workload, measured in a fresh process (run by run.py, one process per figure).

    python benchmarks/probe.py {idle,sampling,training} [--batch N] [--steps N] [--threads N]

Prints one JSON line: the process's peak resident set size, which counts what torch allocates outside
Python's allocator (tracemalloc does not see it). On Linux it is VmHWM from /proc/self/status: unlike
getrusage's ru_maxrss, which Linux carries across fork and exec (a probe started by a big benchmark
process would report the parent's peak), it starts afresh with the new program.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from workloads import corpus_clips, example_workload, make_trainer  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("idle", "sampling", "training"))
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--frames", type=int, default=196)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.what in ("idle", "sampling"):
        from keytween.pipeline import MotionGenerator

        generator = MotionGenerator()
        text, keyframes = example_workload(args.frames)
        generator.text.encode([text])  # the text encoder is loaded by both: "idle" is the model at rest
        if args.what == "sampling":
            from keytween.sampling import SamplingConfig

            generator.generate(
                text, keyframes, length=args.frames, num_samples=args.batch, sampling=SamplingConfig(steps=args.steps)
            )
    else:
        with tempfile.TemporaryDirectory() as folder:
            os.environ["KEYTWEEN_CACHE"] = folder
            items = corpus_clips("train", max(2 * args.batch, 8))
            make_trainer(f"{folder}/run", items, args.batch, args.steps).run()
    print(json.dumps({"what": args.what, "batch": args.batch, "peak_rss_mb": round(peak_rss_kib() / 1024, 1)}))


def peak_rss_kib() -> int:
    """Peak resident set size of this program (KiB)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux, bytes on macOS


if __name__ == "__main__":
    main()
