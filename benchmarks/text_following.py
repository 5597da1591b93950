"""Text following judged by what the body does: every prompt of keytween.evaluation.text_following's
battery, a few samples each, without keys and with pelvis keys at both ends.

Each sample passes or fails its prompt's physical check. The keyed run keys the pelvis at the first and
last frame where the same prompt's unkeyed sample put it (keys that agree with the text), so any drop
is the keys overriding the text. Printed: pass rates by family, by wording (like the corpus's templates
or not), left/right swaps (a sided prompt failed on its side but passed on the other), end snaps (the
heading turning 20 degrees more over the last three frames than over the three before), the drift of
prompts to stand still, and the keyed pass rate against the unkeyed one.

    .venv/bin/python benchmarks/text_following.py --samples 3 --out out/text_following.json
    .venv/bin/python benchmarks/text_following.py --model runs/mine --families walk,turn --samples 1
"""

from __future__ import annotations

import argparse
import json
import time
from collections import defaultdict
from pathlib import Path

import numpy as np


def _rate(flags: list[bool]) -> str:
    return f"{100 * np.mean(flags):5.1f} % of {len(flags)}" if flags else "    -"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    # One piece: the run over the battery and its summary share the records.
    parser.add_argument("--model", default=None, help="model folder (default: the shipped model)")
    parser.add_argument("--samples", type=int, default=3, help="samples per prompt (default 3)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--families", help="comma-separated families to run (default: all)")
    parser.add_argument("--no-keys", action="store_true", help="skip the run with pelvis keys at both ends")
    parser.add_argument("--out", help="write every sample's verdict as JSON here")
    args = parser.parse_args()

    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    from keytween.evaluation.text_following import PROMPTS, SNAP_DEGREES, Body, check_prompts, judge, mirrored
    from keytween.motion import Keyframes
    from keytween.pipeline import MotionGenerator

    check_prompts()
    prompts = PROMPTS
    if args.families:
        wanted = set(args.families.split(","))
        prompts = tuple(p for p in PROMPTS if p.family in wanted)
    generator = MotionGenerator(args.model)
    fps = generator.fps
    records = []
    started = time.perf_counter()
    for number, prompt in enumerate(prompts):
        length = int(round(prompt.seconds * fps))
        seed = args.seed * 1_000_003 + number
        free = generator.generate(prompt.text, None, length=length, num_samples=args.samples, seed=seed).motions
        runs = [("none", free)]
        if not args.no_keys:
            keyed = []
            for sample, motion in enumerate(free):
                ends = [0, length - 1]
                mask = np.zeros((2, 22), bool)
                mask[:, 0] = True  # the pelvis alone
                keys = Keyframes(np.array(ends), np.asarray(motion.joints)[ends], mask)
                keyed += generator.generate(prompt.text, keys, length=length, seed=seed + 7919 * (sample + 1)).motions
            runs.append(("ends", keyed))
        for keys, motions in runs:
            for sample, motion in enumerate(motions):
                joints = np.asarray(motion.joints)
                verdict = judge(joints, fps, prompt.check, **prompt.params)
                other = mirrored(prompt.params)
                swapped = bool(other) and not verdict.passed and judge(joints, fps, prompt.check, **other).passed
                body = Body(joints, fps)
                records.append({
                    "text": prompt.text, "family": prompt.family, "template": prompt.template, "keys": keys,
                    "sample": sample, "passed": verdict.passed, "figure": verdict.figure, "swapped": swapped,
                    "sided": other is not None, "end_snap_deg": body.end_snap,
                    "drift_m": max(body.wander(j) for j in (0, 10, 11)),
                })  # fmt: skip
        done = [r for r in records if r["text"] == prompt.text and r["keys"] == "none"]
        print(f"{number + 1:3d}/{len(prompts)} {sum(r['passed'] for r in done)}/{len(done)}  {prompt.text}"
              f"  [{done[0]['figure']}]", flush=True)  # fmt: skip
    seconds = time.perf_counter() - started

    free = [r for r in records if r["keys"] == "none"]
    keyed = [r for r in records if r["keys"] == "ends"]
    print(f"\n{len(prompts)} prompts, {args.samples} samples each, {seconds:.0f} s")
    print(f"all samples, no keys:        {_rate([r['passed'] for r in free])}")
    if keyed:
        print(f"all samples, keys at ends:   {_rate([r['passed'] for r in keyed])}")
        ratio = np.mean([r["passed"] for r in keyed]) / max(1e-9, np.mean([r["passed"] for r in free]))
        print(f"keyed / unkeyed pass rate:   {ratio:.2f}")
    for label, template in (("worded like a template", True), ("worded unlike any", False)):
        print(f"{label + ':':28s} {_rate([r['passed'] for r in free if r['template'] is template])}")
    sided = [r for r in free if r["sided"]]
    print(f"left/right swaps:            {_rate([r['swapped'] for r in sided])} sided samples")
    snaps = [r["end_snap_deg"] > SNAP_DEGREES for r in records]
    print(f"end snaps (> {SNAP_DEGREES:g} deg):        {_rate(snaps)} samples")
    still = [r["drift_m"] for r in free if r["family"] == "idle"]
    if still:
        print(f"'stand still' drift:         median {100 * np.median(still):.0f} cm, max {100 * np.max(still):.0f} cm")
    by_family = defaultdict(list)
    for r in free:
        by_family[r["family"]].append(r["passed"])
    print("\nby family (no keys):")
    for family, flags in sorted(by_family.items(), key=lambda item: np.mean(item[1])):
        keyed_flags = [r["passed"] for r in keyed if r["family"] == family]
        print(f"  {family:16s} {_rate(flags)}   keyed {_rate(keyed_flags)}")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        summary = {"model": args.model or "default", "samples": args.samples, "seconds": seconds, "records": records}
        Path(args.out).write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
        print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
