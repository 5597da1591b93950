"""Whether the tests can fail: each mutation of the keyframe guarantee's code must make a fast test fail.

    .venv/bin/python benchmarks/mutation_check.py [--only NAME ...] [--list] [--out mutations.json]

Each mutation (MUTATIONS) breaks one thing the library promises: a refinement mode returns its input
unchanged, a sampler step hook (keytween.step_hooks) does nothing or is left out, the keyframe imputation
or the final exact-keys step is skipped, a stage of the skeleton solve
(keys, smooth, fit, root path, route, reach, facing, plant, swing, pelvis drop, feet eased to keys, miss report) is
left out. One at a time, it is applied as a text edit to a copy of src/ and tests/ in a temporary folder (the
edit's text must occur exactly once, so a mutation that no longer matches the code stops the check
instead of passing silently), the mutated file is compiled, and the tests that cover it run there with
`pytest -x` (OMP_NUM_THREADS=1; slow tests included). A mutation is caught when a test fails (pytest's exit
code 1); an import or collection error counts as not caught. The unmutated tree runs first and must pass.
Prints one line per mutation and, at the end, how many were caught and the seconds taken; exit code 1
when any was missed.
"""

from __future__ import annotations

import argparse
import json
import py_compile
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# The tests each group of mutations runs, most likely to fail first (pytest -x stops at the first failure).
PIPELINE = ["tests/test_pipeline.py", "tests/test_step_hooks.py"]
SOLVE = [
    "tests/test_solve_stages.py",
    "tests/test_solve.py",
    "tests/test_route.py",
    "tests/test_swing.py",
    "tests/test_plant_pivots.py",
]


@dataclass(frozen=True)
class Mutation:
    """One broken promise: replace `old` (occurring once in `path`) by `new`, then run `tests`."""

    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]


def _m(name: str, path: str, old: str, new: str, tests: list[str]) -> Mutation:
    return Mutation(name, f"src/keytween/{path}", old, new, tuple(tests))


MUTATIONS: list[Mutation] = [
    # ---- refinement modes (keytween.refinement), each returning its input unchanged
    _m("gradient guidance returns its input", "refinement.py",
       "    positions, joint_mask = constraints.world_targets()\n    if not joint_mask.any():",
       "    positions, joint_mask = constraints.world_targets()\n    if True:", PIPELINE),
    _m("trajectory refinement returns its input", "refinement.py",
       "    keys = constraints.root_frames\n    if not keys:", "    keys = constraints.root_frames\n    if True:",
       PIPELINE),
    _m("velocity-ratio weighting is uniform", "corrections.py",
       '        if mode == "velocity-ratio":\n            magnitude', "        if False:\n            magnitude",
       PIPELINE),
    _m("correct_path returns the path unchanged", "corrections.py",
       "    weights = torch.zeros(batch, frames, 3, dtype=torch.float64, device=path.device)\n",
       "    weights = torch.zeros(batch, frames, 3, dtype=torch.float64, device=path.device)\n"
       "    return path.double().clone(), weights\n", PIPELINE + SOLVE),
    _m("keyframe imputation returns the estimate", "refinement.py",
       "        return mask * self.targets(estimate) + (1 - mask) * estimate", "        return estimate", PIPELINE),
    _m("imputation ignores pinned facings", "refinement.py",
       "        yaw = torch.where(self.facing_mask, yaw_target, est[..., ROOT_YAW])",
       "        yaw = est[..., ROOT_YAW]", PIPELINE),
    _m("spread_corrections returns the estimate", "refinement.py",
       "    if radius <= 0 or constraints.empty:\n        return estimate",
       "    if True:\n        return estimate", PIPELINE),
    _m("falloff weights ignore the neighbouring keys", "corrections.py",
       "    others = keyed[:, None] & keyed[None, :] & (distance > 0)",
       "    others = keyed[:, None] & keyed[None, :] & (distance < 0)", PIPELINE),
    # ---- the sampling loop's step hooks (keytween.step_hooks): a hook that does nothing, or is left out
    _m("sampling skips the exact-keys final step", "step_hooks.py",
       "    def on_end(self, result: torch.Tensor) -> torch.Tensor:\n        return self.constraints.impute(result)",
       "    def on_end(self, result: torch.Tensor) -> torch.Tensor:\n        return result", PIPELINE),
    _m("sampling skips imputation at each step", "step_hooks.py",
       "    def on_step(self, estimate: torch.Tensor, step: Step) -> torch.Tensor:\n"
       "        return self.constraints.impute(estimate)",
       "    def on_step(self, estimate: torch.Tensor, step: Step) -> torch.Tensor:\n        return estimate", PIPELINE),
    _m("sampling leaves out trajectory refinement", "step_hooks.py",
       "        hooks.append(TrajectoryHook(constraints, mode.trajectory))", "        pass", PIPELINE),
    _m("trajectory refinement runs in no step", "step_hooks.py",
       "        if not step.late:\n            return estimate", "        if True:\n            return estimate",
       PIPELINE),
    _m("sampling leaves out gradient guidance", "step_hooks.py",
       "        hooks.append(GradientGuidanceHook(constraints))", "        pass", PIPELINE),
    _m("sampling leaves out the falloff's spread", "step_hooks.py",
       "            hooks.append(SpreadHook(constraints, falloff_frames))", "            pass", PIPELINE),
    _m("the sampling loop skips its hooks", "pipeline/__init__.py",
       "            for hook in hooks:\n                predicted = hook.on_step(predicted, step)",
       "            for hook in ():\n                predicted = hook.on_step(predicted, step)", PIPELINE),
    _m("the skeleton ignores full-pose keyframes", "solve/__init__.py",
       "    if keyframes is not None and len(keyframes):\n        full", "    if False:\n        full",
       SOLVE + PIPELINE),
    # ---- the skeleton solve's stages (keytween.solve), each left out
    _m("solve: no smoothing", "solve/smoothing.py",
       "smoothed = steady_directions(smooth_joints(state.joints, state.pinned, state.fps, config), state.offsets, "
       "config)", "smoothed = steady_directions(state.joints, state.offsets, config)", SOLVE),
    _m("solve: no steady bone directions", "solve/smoothing.py",
       "smoothed = steady_directions(smooth_joints(state.joints, state.pinned, state.fps, config), state.offsets, "
       "config)", "smoothed = smooth_joints(state.joints, state.pinned, state.fps, config)", SOLVE),
    _m("solve: root path not corrected to root keys", "solve/route.py",
       "    root, _ = correct_path(state.root, keys, targets)\n", "    root = state.root\n", SOLVE),
    _m("solve: no route between close root keys", "solve/route.py",
       "    root = follow_route(root, keys, targets, state.fps, config.route_gap, config.pace_sigma)\n", "", SOLVE),
    _m("solve: root path not smoothed through its keys", "solve/route.py",
       "    return replace(state, root=smooth_through(root, keys, targets, config.smoothing))",
       "    return replace(state, root=root)", SOLVE),
    _m("solve: keyframes not reached", "solve/reach.py",
       "    return replace(state, rotations=rotations, root=root)\n", "    return state\n", SOLVE),
    _m("solve: no turn towards facing keys", "solve/reach.py",
       "    if facing_keyed.any():\n        rotations = _turn_towards_facing",
       "    if False:\n        rotations = _turn_towards_facing", SOLVE),
    _m("solve: body not led to far keys", "solve/reach.py",
       "    root = _lead_root(root, keyed.tolist(), key_root, config.lead_smoothing)\n", "", SOLVE),
    _m("solve: key poses not spread around their keys", "solve/reach.py",
       "    rotations, root = _spread_pose_change(rotations, root, keyed, key_rot, key_root, radius)\n",
       "    rotations[:, keyed], root[:, keyed] = key_rot, key_root\n", SOLVE),
    _m("solve: feet not planted (legs left alone)", "solve/plant.py",
       "    return replace(state, rotations=rotations, root=root, contacts=contacts)\n",
       "    return replace(state, contacts=torch.zeros_like(contacts))\n", SOLVE),
    _m("solve: no contacts detected", "solve/plant.py",
       "    contacts = detect_contacts(found, fps, skeleton, probability, config)",
       "    contacts = np.zeros((len(found), 4), dtype=bool)", SOLVE),
    _m("solve: swings not re-timed", "solve/plant.py",
       "        ankle_target, toe_target = swing_targets(\n"
       "            ankle_target, toe_target, planted, free, fps, config.floor, ceiling, steps\n        )\n",
       "", SOLVE),
    _m("solve: swinging feet not cleared of the floor", "solve/plant.py",
       "        ankle_target, toe_target = clear_floor(ankle_target, toe_target, planted, free, fps, config.floor, "
       "steps)\n",
       "", SOLVE),
    _m("solve: no pelvis drop", "solve/plant.py", "            if config.pelvis_drop\n",
       "            if False\n", SOLVE),
    _m("solve: feet not eased to their keys", "solve/plant.py",
       "    ankle_target, toe_target = _ease_to_keys(ankle_target, toe_target, targets, pinned, leg, free, "
       "config.falloff * fps)\n", "", SOLVE),
    _m("solve: keys stage moves no key", "solve/plausible.py",
       "    plan = plausible_keys(state.keyframes, state.skeleton, state.fps, state.jump, config)\n",
       "    plan = KeyPlan(state.keyframes)\n", SOLVE),
    _m("solve: a key lifted onto the floor keeps no bone", "solve/plausible.py",
       "            if not _keep_bone(positions, mask, row, joint, geometry):\n"
       "                _in_reach_at_height(positions, mask, row, joint, geometry)\n", "", SOLVE),
    _m("solve: missed keyframes not reported", "solve/check.py",
       "    bad = state.pinned & (distance > config.key_tolerance)", "    bad = state.pinned & (distance > 1e9)",
       SOLVE),
]  # fmt: skip


def _copy_tree(target: Path) -> None:
    for name in ("src", "tests"):
        shutil.copytree(ROOT / name, target / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy(ROOT / "pyproject.toml", target / "pyproject.toml")


def _pytest(tree: Path, tests: tuple[str, ...] | list[str]) -> tuple[int, str, float]:
    """pytest's exit code, its last lines and the seconds it took, run in `tree` on its own sources."""
    environment = {"PYTHONPATH": str(tree / "src"), "OMP_NUM_THREADS": "1", "KEYTWEEN_THREADS": "1"}
    command = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests]
    started = time.perf_counter()
    import os

    answer = subprocess.run(command, cwd=tree, env={**os.environ, **environment}, capture_output=True, text=True)
    lines = [line for line in (answer.stdout + answer.stderr).splitlines() if line.strip()]
    return answer.returncode, "\n".join(lines[-3:]), time.perf_counter() - started


def apply(mutation: Mutation, tree: Path) -> None:
    """The mutation written into tree's copy of its file (which must hold its text exactly once)."""
    path = tree / mutation.path
    text = path.read_text()
    count = text.count(mutation.old)
    if count != 1:
        raise SystemExit(f"mutation '{mutation.name}': its text occurs {count} times in {mutation.path}, not once")
    path.write_text(text.replace(mutation.old, mutation.new))
    py_compile.compile(str(path), doraise=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", nargs="+", help="run only the mutations whose names contain one of these")
    parser.add_argument("--list", action="store_true", help="list the mutations and exit")
    parser.add_argument("--out", type=Path, help="write the results as JSON here")
    args = parser.parse_args(argv)
    chosen = [m for m in MUTATIONS if not args.only or any(word in m.name for word in args.only)]
    if args.list:
        for mutation in chosen:
            print(f"{mutation.name}  ({mutation.path}; {' '.join(mutation.tests)})")
        return 0
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="keytween-mutation-") as folder:
        clean = Path(folder) / "clean"
        _copy_tree(clean)
        for mutation in chosen:  # every mutation's text must match before anything runs
            apply(mutation, Path(shutil.copytree(clean / "src", Path(folder) / "probe" / "src")).parent)
            shutil.rmtree(Path(folder) / "probe")
        tests = sorted({test for mutation in chosen for test in mutation.tests})
        code, tail, seconds = _pytest(clean, tests)
        print(f"unmutated: exit {code} in {seconds:.0f} s", flush=True)
        if code != 0:
            print(tail)
            raise SystemExit("the unmutated tests fail: fix them first")
        results = []
        for mutation in chosen:
            tree = Path(folder) / "mutated"
            shutil.copytree(clean, tree)
            apply(mutation, tree)
            code, tail, seconds = _pytest(tree, mutation.tests)
            shutil.rmtree(tree)
            caught = code == 1
            failed = next((line for line in tail.splitlines() if line.startswith("FAILED")), tail.splitlines()[-1])
            results.append({"mutation": mutation.name, "caught": caught, "exit": code, "seconds": round(seconds, 1),
                            "by": failed if caught else None})  # fmt: skip
            print(f"{'caught' if caught else 'MISSED'}  {mutation.name}  ({seconds:.0f} s)  {failed}", flush=True)
    caught = sum(result["caught"] for result in results)
    total = time.perf_counter() - started
    print(f"{caught} of {len(results)} mutations caught in {total:.0f} s")
    if args.out:
        args.out.write_text(json.dumps({"caught": caught, "mutations": results, "seconds": round(total, 1)}, indent=1))
    return 0 if caught == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())
