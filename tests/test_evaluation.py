"""keytween eval: protocols, method rows, metrics over repeats, the report files and the CLI rules."""

import csv
import json
from dataclasses import replace

import numpy as np
import pytest

from conftest import walking_clip
from keytween.cli import main
from keytween.data import Caption, MotionItem
from keytween.errors import InputError
from keytween.evaluation import METHODS, EvalConfig, linear_interpolation, parse_protocols, run_evaluation, summarize
from keytween.evaluation.protocols import Setting, draw_keyframes, settings_for
from keytween.features import canonicalize, joints_to_features
from keytween.metrics import max_keyframe_error
from keytween.motion import Keyframes
from keytween.skeleton import NUM_JOINTS

# Slow as a whole: its fixtures train, build a corpus or start a server (make test-fast leaves it out).
pytestmark = pytest.mark.slow

CAPTIONS = ("a person walks forward", "someone walks along a curve", "a man turns left while walking",
            "a person strolls slowly")  # fmt: skip
EXACT = {method.key for method in METHODS if method.exact}


def _test_items():
    clips = [canonicalize(walking_clip(frames=49, seed=100 + i, turn=(i % 5) * 0.6 - 1.2)) for i in range(8)]
    return [
        MotionItem(f"t{i}", joints_to_features(clip, "absolute"), (Caption(CAPTIONS[i % 4]),), 20.0, split="test")
        for i, clip in enumerate(clips)
    ]


@pytest.fixture(scope="module")
def test_items():
    """Eight short test clips (49 frames: 48 feature rows, over the protocols' 40-frame minimum)."""
    return _test_items()


def _load_in_worker(model, evaluator_path):
    """What an eval worker process loads (module level, so that it pickles): the test clips, the tiny model
    in every role, the tiny evaluator."""
    from keytween.evaluator import Evaluator
    from keytween.pipeline import MotionGenerator

    generator = MotionGenerator(model)
    return _test_items(), {"main": generator, "locg": generator, "glog": generator}, Evaluator.load(evaluator_path)


@pytest.fixture(scope="module")
def tiny_evaluator(tmp_path_factory, tiny_model, test_items):
    """An evaluator trained for two steps: the checks here do not need a good one."""
    from keytween.evaluator import EvaluatorConfig, train_evaluator

    config = EvaluatorConfig(
        width=16,
        latent_dim=16,
        heads=2,
        ff_dim=32,
        motion_layers=1,
        text_layers=1,
        steps=2,
        batch_size=4,
        warmup_steps=0,
    )
    out = tmp_path_factory.mktemp("evaluator") / "evaluator"
    train_evaluator({"train": test_items}, out, config, progress=False)
    return out


@pytest.fixture(scope="module")
def generator(tiny_model):
    from keytween.pipeline import MotionGenerator

    return MotionGenerator(tiny_model)


@pytest.fixture(scope="module")
def evaluator(tiny_evaluator):
    from keytween.evaluator import Evaluator

    return Evaluator.load(tiny_evaluator)


@pytest.fixture(scope="module")
def results(test_items, generator, evaluator):
    """Every row (the tiny model stands in for the ablation models too) on in-betweening and editing."""
    config = EvalConfig(protocols=("inbetween", "edit"), samples=4, repeats=2, steps=2, fixed_point_iters=1)
    return run_evaluation(config, test_items, {"main": generator, "locg": generator, "glog": generator}, evaluator)


# ------------------------------------------------------------------------------------ the library
def test_linear_interpolation_meets_keyframes_and_holds_the_ends():
    joints = walking_clip(frames=40, seed=3)
    mask = np.zeros((3, NUM_JOINTS), bool)
    mask[:, 0] = True
    mask[1:, 20] = True  # the left wrist only at the last two keyframes
    keyframes = Keyframes(np.array([5, 20, 30]), joints[[5, 20, 30]], mask)
    out = linear_interpolation(keyframes, 40)
    assert out.shape == (40, NUM_JOINTS, 3)
    assert max_keyframe_error(out, keyframes) < 1e-12
    np.testing.assert_allclose(out[12, 0], (joints[5, 0] * 8 + joints[20, 0] * 7) / 15)
    np.testing.assert_allclose(out[:5, 0], np.repeat(joints[5:6, 0], 5, axis=0))  # held before the first
    np.testing.assert_allclose(out[31:, 20], np.repeat(joints[30:31, 20], 9, axis=0))  # held after the last
    np.testing.assert_allclose(out[:20, 20], np.repeat(joints[20:21, 20], 20, axis=0))
    # A joint pinned nowhere rides on the pelvis at its rest offset (no facing stated: facing +Z).
    offset = out[:, 15] - out[:, 0]
    np.testing.assert_allclose(offset, np.repeat(offset[:1], 40, axis=0), atol=1e-12)
    assert offset[0, 1] > 0.4  # the head is above the pelvis
    full = Keyframes.from_joints(joints, [0, 39])
    assert max_keyframe_error(linear_interpolation(full, 40), full) < 1e-12
    standing = linear_interpolation(Keyframes.empty(), 10)
    assert abs(standing[:, [10, 11], 1].min()) < 1e-9  # the rest pose stands on the ground


def test_protocol_keyframes(test_items):
    joints = walking_clip(frames=60, seed=1)
    rng = np.random.default_rng(0)
    inbetween = draw_keyframes(Setting("inbetween"), joints, rng)
    assert len(inbetween) == 7 and inbetween.frames[0] == 0 and inbetween.frames[-1] == 59
    assert inbetween.joint_mask.all()
    for k in (0, 5, 20):
        sparse = draw_keyframes(Setting("sparsity", level=k), joints, rng)
        assert len(sparse) == k + 2 and {0, 59} <= set(sparse.frames.tolist())
    partial = draw_keyframes(Setting("partial"), joints, rng)
    assert len(partial) == 5 and partial.joint_mask[:, 0].all() and not partial.joint_mask.all()
    pose = draw_keyframes(Setting("edit", kind="pose"), joints, rng)
    trajectory = draw_keyframes(Setting("edit", kind="trajectory"), joints, rng)
    for edit in (pose, trajectory):
        assert len(edit) == 1 and 15 <= edit.frames[0] < 45 and edit.joint_mask[0, 0]
    moved = np.linalg.norm(trajectory.positions[0, 0] - joints[trajectory.frames[0], 0])
    assert 0.3 <= moved <= 0.6 and trajectory.positions[0, 0, 1] == joints[trajectory.frames[0], 0, 1]
    assert [s.name for s in settings_for(("edit", "sparsity"))] == ["K=0", "K=5", "K=10", "K=20", "pose", "trajectory"]


def test_exact_rows_meet_keyframes_and_real_is_the_reference(results):
    for table in results.tables:
        labels = [row.method.key for row in table.rows]
        expected = (
            [m.key for m in METHODS if m.key != "full_inversion"]
            if not table.setting.is_edit
            else ["real", "imputation", "gradient", "locg_glog", "full_uniform", "full_raw", "full", "full_inversion"]
        )
        assert labels == expected
        for row in table.rows:
            # A pose edit moves an end effector 15-30 cm with the pelvis kept: on the source's rigid skeleton
            # that can be out of reach, which the solved row then misses (by design: as close as the bones allow).
            solved_edit = table.setting.is_edit and row.method.solve
            if row.method.exact and not (table.setting.is_edit and row.method.key == "real") and not solved_edit:
                # The guarantee is < 1e-4 m, i.e. 1e-2 cm, in every repeat.
                assert max(row.values["keyframe_error_cm"]) < 1e-2, (table.setting, row.method.key)
        real = table.rows[0]
        if table.setting.is_edit:
            assert real.label == "Source (unedited)" and min(real.values["keyframe_error_cm"]) > 5
            assert real.summary("source_similarity").mean == pytest.approx(1.0, abs=1e-9)
        else:
            assert real.summary("keyframe_error_cm").mean == 0 and real.summary("kre_cm").mean == 0
            assert real.summary("ss_similarity").mean == pytest.approx(1.0, abs=1e-9)
    trar = next(row for row in results.tables[0].rows if row.method.key == "trar")
    assert max(trar.values["kre_cm"]) < 1e-2  # trajectory refinement alone pins the root


@pytest.mark.parametrize("kind", ["pose", "trajectory"])
def test_edit_rows_change_the_window_alone_and_inversion_is_a_row_of_its_own(generator, kind):
    """The edit tables' model rows edit locally: outside the moved key's window the motion is the source
    (the solved row on the source's fitted skeleton, the network rows the clip itself); the paper's
    inversion editing (its own row) may change every frame. Every row meets the moved key."""
    from keytween.evaluation.making import make
    from keytween.evaluation.methods import method
    from keytween.evaluation.protocols import Clip, Task
    from keytween.motion import Motion
    from keytween.pipeline.edit_plan import plan_edit

    joints = canonicalize(walking_clip(frames=49, seed=7, turn=0.6)).astype(np.float64)
    setting = Setting("edit", kind=kind)
    keys = draw_keyframes(setting, joints, np.random.default_rng(3))
    task = Task(Clip("c", joints, "a person walks", 20.0), keys, 0)
    config = EvalConfig(protocols=("edit",), samples=4, repeats=1, steps=2, fixed_point_iters=1)
    plan = plan_edit(Motion(joints, 20.0, "a person walks"), keys)
    still = plan.weight == 0
    assert still.any() and not still.all()
    fitted = Motion(joints, 20.0).skeletal().joints
    for key, base in (("full", fitted), ("full_raw", joints), ("imputation", joints)):
        edited, info = make(method(key), task, setting, {"main": generator}, config)
        assert info.edit.windows == plan.windows
        assert np.abs(edited[still] - base[still]).max() < 1e-5, key
        if not method(key).solve:  # the solved row may miss a pose edit out of the bones' reach
            assert max_keyframe_error(edited, keys) < 1e-4, key
    edited, info = make(method("full_inversion"), task, setting, {"main": generator}, config)
    assert np.abs(edited[still] - joints[still]).max() > 1e-3  # the whole clip redrawn


def test_summaries_over_repeats(results):
    row = results.tables[0].rows[-1]
    assert set(row.values) == set(results.tables[0].metrics)
    for key in results.tables[0].metrics:
        summary = row.summary(key)
        assert len(summary.values) == 2 and summary.mean == pytest.approx(np.mean(summary.values))
        # Two repeats: t(0.975, 1) = 12.706 times s / sqrt(2), where s / sqrt(2) = |a - b| / 2.
        assert summary.ci95 == pytest.approx(12.7062 * abs(summary.values[0] - summary.values[1]) / 2, rel=1e-4)
    # t(0.975, 2) * s / sqrt(3) for 1, 2, 3: 4.303 * 1 / 1.732.
    assert summarize([1.0, 2.0, 3.0]).ci95 == pytest.approx(2.4841, abs=1e-3)
    assert summarize([0.5]).ci95 is None
    assert len(results.clips) == 2 and all(len(names) == 4 for names in results.clips)


def test_rows_without_their_model_are_left_out_and_runs_repeat(test_items, generator, evaluator):
    config = EvalConfig(protocols=("partial",), samples=4, repeats=1, steps=2, methods=("real", "locg", "full"))
    first = run_evaluation(config, test_items, {"main": generator}, evaluator)
    assert [row.method.key for row in first.tables[0].rows] == ["real", "full"]
    assert any("LocG: left out" in note for note in first.notes)
    again = run_evaluation(config, test_items, {"main": generator}, evaluator)
    assert [row.values for row in again.tables[0].rows] == [row.values for row in first.tables[0].rows]
    with pytest.raises(InputError, match="no method row"):  # the linear baseline has no editing counterpart
        run_evaluation(EvalConfig(protocols=("edit",), samples=4, methods=("linear",)), test_items, {}, evaluator)


def test_worker_processes_give_the_same_tables(results, test_items, generator, evaluator, tiny_model, tiny_evaluator):
    import functools

    config = results.config
    load = functools.partial(_load_in_worker, tiny_model, tiny_evaluator)
    calls = []
    generators = {"main": generator, "locg": generator, "glog": generator}
    parallel = run_evaluation(
        config, test_items, generators, evaluator, lambda done, total: calls.append((done, total)), workers=2, load=load
    )
    total = config.repeats * config.samples * sum(len(table.rows) for table in results.tables)
    assert calls[0] == (0, total) and calls[-1] == (total, total)  # the total at once, then one call per unit
    assert len(calls) == 1 + config.repeats * len(results.tables) and calls == sorted(calls)
    assert parallel.clips == results.clips and parallel.notes == results.notes
    assert (parallel.workers, results.workers) == (2, 1)
    for ours, theirs in zip(parallel.tables, results.tables, strict=True):
        assert ours.setting == theirs.setting
        assert [row.method.key for row in ours.rows] == [row.method.key for row in theirs.rows]
        for row, reference in zip(ours.rows, theirs.rows, strict=True):
            assert row.values.keys() == reference.values.keys()
            for key, values in row.values.items():
                # Bone deviations of skeletal rows are float32 rounding (~1e-5 cm), which thread counts change.
                atol = 1e-4 if key == "bone_deviation_cm" else 1e-6
                np.testing.assert_allclose(values, reference.values[key], rtol=1e-4, atol=atol, err_msg=key)
    assert parallel.examples.clip_name == results.examples.clip_name
    assert parallel.examples.setting == results.examples.setting
    assert parallel.examples.joints.keys() == results.examples.joints.keys()
    with pytest.raises(InputError, match="--workers"):
        run_evaluation(config, test_items, {"main": generator}, evaluator, workers=0)


def test_a_run_stopped_part_way_resumes_from_its_kept_units(
    tmp_path, results, test_items, generator, evaluator, monkeypatch
):
    """Units are kept as they end; a run of the same settings reads them instead of making them again and
    gives the same tables; units of other settings are made anew."""
    import keytween.evaluation.runner as runner

    config = results.config
    generators = {"main": generator, "locg": generator, "glog": generator}
    units = tmp_path / "units"
    first = run_evaluation(config, test_items, generators, evaluator, units_folder=units)
    kept = sorted(path.name for path in units.iterdir())
    assert len([name for name in kept if name.endswith(".json")]) == config.repeats * len(first.tables)
    assert any(name.endswith(".npz") for name in kept)  # the figures' examples of the first unit
    (units / "r1-p1.json").unlink()  # as if the run had stopped before its last unit
    made = []
    original = runner.make
    monkeypatch.setattr(runner, "make", lambda row, task, *rest: made.append(row.key) or original(row, task, *rest))
    again = run_evaluation(config, test_items, generators, evaluator, units_folder=units)
    assert made and len(made) == config.samples * len(first.tables[1].rows)  # only the missing unit is made
    for ours, theirs in zip(again.tables, first.tables, strict=True):
        for row, reference in zip(ours.rows, theirs.rows, strict=True):
            for key, values in row.values.items():
                np.testing.assert_allclose(values, reference.values[key], rtol=1e-6, atol=1e-9, err_msg=key)
    assert again.examples.clip_name == first.examples.clip_name
    assert again.examples.joints.keys() == first.examples.joints.keys()
    made.clear()
    other = replace(config, seed=config.seed + 1)
    run_evaluation(other, test_items, generators, evaluator, units_folder=units)
    assert len(made) == config.repeats * config.samples * sum(len(t.rows) for t in first.tables)  # none reused


def test_config_and_protocol_validation():
    assert parse_protocols("all") == ("inbetween", "partial", "sparsity", "edit")
    assert parse_protocols("edit,inbetween") == ("inbetween", "edit")
    for bad in ("bogus", "inbetween,nope", ""):
        with pytest.raises(InputError, match="protocol"):
            parse_protocols(bad)
    for samples in (2, 40, 33):
        with pytest.raises(InputError, match="--samples"):
            EvalConfig(samples=samples)
    assert EvalConfig(samples=64).samples == 64 and EvalConfig(samples=31).samples == 31
    with pytest.raises(InputError, match="repeats"):
        EvalConfig(repeats=0)


# -------------------------------------------------------------------------------------------- CLI
@pytest.fixture
def cli_data(monkeypatch, test_items):
    """The CLI's --data builtin answered by the test clips."""
    from keytween.data import sources

    monkeypatch.setattr(sources, "load_source", lambda spec, split: test_items)


def _eval(out, tiny_model, tiny_evaluator, *extra):
    # One process: cli_data's stand-in for the test split lives in this process only.
    return main(
        [
            "eval",
            "--samples",
            "4",
            "--steps",
            "2",
            "--model",
            str(tiny_model),
            "--evaluator",
            str(tiny_evaluator),
            "--workers",
            "1",
            "--out",
            str(out),
            *extra,
        ]
    )


def _csv(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def test_cli_writes_tables_csv_config_and_plots(tmp_path, tiny_model, tiny_evaluator, cli_data, capsys):
    out = tmp_path / "out"
    code = _eval(
        out,
        tiny_model,
        tiny_evaluator,
        "--protocol",
        "sparsity",
        "--repeats",
        "1",
        "--methods",
        "real,linear,imputation,full",
    )
    assert code == 0, capsys.readouterr().err
    rows = _csv(out / "results.csv")
    assert [(r["setting"], r["method"]) for r in rows[:4]] == [
        ("K=0", "real"),
        ("K=0", "linear"),
        ("K=0", "imputation"),
        ("K=0", "full"),
    ]
    assert len(rows) == 16 and {r["protocol"] for r in rows} == {"sparsity"}
    for row in rows:
        assert float(row["keyframe_error_cm"]) < 1e-2 and row["keyframe_error_cm_ci95"] == "n/a"
        assert row["source_similarity"] == "" and 0 <= float(row["r_precision_top3"]) <= 1
    markdown = (out / "results.md").read_text()
    assert markdown.count("| Real (reference) |") == 4 and "### K=20" in markdown and "± n/a" in markdown
    assert "R-Prec@1 ↑ (batch 4)" in markdown and "LocG" not in markdown.split("## Keyframe sparsity")[1]
    config = json.loads((out / "config.json").read_text())
    assert config["config"]["samples"] == 4 and config["config"]["sparsity_levels"] == [0, 5, 10, 20]
    assert config["command"].startswith("keytween eval --protocol sparsity --samples 4 --repeats 1 --steps 2")
    assert config["wall_seconds"] > 0 and len(config["clips_per_repeat"][0]) == 4
    plots = {p.name for p in (out / "plots").iterdir()}
    assert {
        "bars_sparsity_K0.png",
        "bars_sparsity_K20.png",
        "sparsity.png",
        "refinement.png",
        "foot_contact.png",
    } <= plots
    for name in plots:
        assert (out / "plots" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert set(config["files"]) == {
        "results.md",
        "results.csv",
        "results.json",
        "config.json",
        *(f"plots/{name}" for name in plots),
    }
    results = json.loads((out / "results.json").read_text())
    sanity = results["evaluator_sanity"]  # the real clips against own and shuffled captions, every run
    assert sanity["clips"] == 8 and len(sanity["own_captions"]) == len(sanity["shuffled_captions"]) == 3
    assert sanity["chance"] == pytest.approx([1 / 8, 2 / 8, 3 / 8])
    assert "Evaluator sanity:" in markdown and "shuffled captions" in capsys.readouterr().out
    assert results["tables"][0]["rows"][0]["values"]["ss_similarity"]["per_repeat"] == [pytest.approx(1.0)]

    # A non-empty folder is refused without --force, and nothing in it changes.
    before = (out / "results.csv").read_bytes()
    assert _eval(out, tiny_model, tiny_evaluator, "--protocol", "partial", "--repeats", "1") == 2
    assert "--force" in capsys.readouterr().err and (out / "results.csv").read_bytes() == before
    # --force replaces the earlier run's files and keeps the user's own.
    (out / "my_notes.txt").write_text("mine")
    small = ("--protocol", "partial", "--repeats", "1", "--methods", "real,full", "--quiet")
    assert _eval(out, tiny_model, tiny_evaluator, *small, "--force") == 0
    assert (out / "my_notes.txt").read_text() == "mine"
    assert not (out / "plots" / "sparsity.png").exists() and (out / "plots" / "bars_partial.png").exists()
    assert {r["protocol"] for r in _csv(out / "results.csv")} == {"partial"}
    assert "foot-contact figure" in (out / "results.md").read_text()  # needs the Imputation only row
    # The same seed gives the same numbers.
    assert _eval(tmp_path / "again", tiny_model, tiny_evaluator, *small) == 0
    assert (tmp_path / "again" / "results.csv").read_bytes() == (out / "results.csv").read_bytes()


@pytest.mark.parametrize(
    "extra, message",
    [
        (("--protocol", "bogus"), "unknown protocol 'bogus'"),
        (("--samples", "40"), "multiple of 32"),
        (("--samples", "1"), "--samples must be"),
        (("--methods", "full,nope"), "unknown method 'nope'"),
        (("--workers", "0"), "--workers must be at least 1"),
        (("--workers", "many"), "--workers must be a whole number or auto"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, capsys, extra, message):
    code = main(["eval", "--out", str(tmp_path / "out"), "--samples", "4", *extra])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()


def test_cli_refuses_an_ablation_row_model_that_is_not_the_ablation(tmp_path, tiny_model, capsys):
    # The tiny model has both guidance pathways, so it is neither LocG nor GloG.
    for flag, needed in (("--locg-model", "--no-global-guidance"), ("--glog-model", "--no-local-guidance")):
        code = main(
            [
                "eval",
                "--out",
                str(tmp_path / "out"),
                "--samples",
                "4",
                "--model",
                str(tiny_model),
                flag,
                str(tiny_model),
            ]
        )
        err = capsys.readouterr().err
        assert code == 2 and needed in err and str(tiny_model) in err and err.count("\n") == 1
        assert not (tmp_path / "out").exists()


def test_workers_auto_is_one_per_thread_within_memory(monkeypatch):
    import torch

    from keytween.commands import eval as eval_command

    assert eval_command.choose_workers("3", "cpu") == 3 and eval_command.choose_workers("auto", "cuda") == 1
    monkeypatch.setattr(torch, "get_num_threads", lambda: 8)
    monkeypatch.setattr(eval_command, "_available_memory", lambda: 64 * 2**30)
    assert eval_command.choose_workers("auto", "cpu") == 8
    monkeypatch.setattr(eval_command, "_available_memory", lambda: 6 * 2**30)  # room for two
    assert eval_command.choose_workers("auto", "cpu") == 2
    monkeypatch.setattr(eval_command, "_available_memory", lambda: 2**30)
    assert eval_command.choose_workers("auto", "cpu") == 1


def _die_in_worker():
    import os

    os._exit(3)


def test_a_worker_that_dies_is_a_clear_error(test_items, generator, evaluator):
    config = EvalConfig(protocols=("partial",), samples=4, repeats=2, steps=2, methods=("real", "full"))
    with pytest.raises(InputError, match="eval worker process died.*fewer --workers"):
        run_evaluation(config, test_items, {"main": generator}, evaluator, workers=2, load=_die_in_worker)


# ------------------------------------------------------------------ field variants, floors, multimodality
def test_field_variants_floor_and_multimodality_columns(test_items, generator, evaluator):
    import math

    config = EvalConfig(
        protocols=("inbetween", "sparsity"),
        samples=4,
        repeats=1,
        steps=2,
        mm_texts=1,
        mm_samples=11,
        sparsity_levels=(0,),
        methods=("real", "linear", "full"),
    )
    done = []
    results = run_evaluation(config, test_items, {"main": generator}, evaluator, lambda d, t: done.append((d, t)))
    inbetween, sparsity = results.tables
    assert "multimodality" in inbetween.metrics and "multimodality" not in sparsity.metrics
    # 4 samples a row, and 11 more for the one caption of each row but Real (in-betweening only).
    assert done[-1] == (2 * 3 * 4 + 2 * 11, 2 * 3 * 4 + 2 * 11)
    real, linear, full = inbetween.rows
    assert math.isnan(real.values["multimodality"][0]) and linear.values["multimodality"] == [0.0]
    assert full.values["multimodality"][0] > 0
    for table in results.tables:
        for row in table.rows:
            # The floor is the Real row's FID: the repeat's real clips against the whole split.
            assert row.values["fid_floor"] == pytest.approx(table.rows[0].values["fid"])
            assert row.values["kre_xz_cm"][0] <= row.values["kre_cm"][0] + 1e-9
            assert 0 <= row.values["skating_gmd"][0] <= 1
    # The Real row's field measures are those of the drawn test clips themselves.
    from keytween.evaluation.protocols import eligible_clips
    from keytween.metrics_field import GMD_PADDED_FRAMES, TRANSPOSE_JITTER_UNIT, jitter_root_fixed, skating_ratio_gmd

    clips = {clip.name: clip.joints for clip in eligible_clips(test_items)}
    drawn = [clips[name] for name in results.clips[0]]
    assert len(drawn) == 4
    gmd = np.mean(skating_ratio_gmd(drawn, max(GMD_PADDED_FRAMES, *map(len, drawn))))
    assert real.values["skating_gmd"][0] == pytest.approx(gmd, abs=1e-9)
    root_fixed = np.mean(jitter_root_fixed(drawn, 20.0)) / TRANSPOSE_JITTER_UNIT
    assert real.values["jitter_root_fixed"][0] == pytest.approx(root_fixed, rel=1e-9) and root_fixed > 0
    assert real.values["keyframe_error_all_joints_cm"] == [0.0]
    # Linear interpolation meets full-body keys exactly, so CondMDI's all-joint error is 0 too.
    assert linear.values["keyframe_error_all_joints_cm"][0] < 1e-9
    assert any("MModality: 1 caption per repeat" in note for note in results.notes)
    with pytest.raises(InputError, match="--mm-samples"):
        EvalConfig(samples=4, mm_texts=1, mm_samples=10)
    with pytest.raises(InputError, match="--mm-texts"):
        EvalConfig(samples=4, mm_texts=5)
    assert EvalConfig(samples=40, whole_split=True).samples == 40  # the whole split: any size


def test_tables_mark_what_is_comparable_with_the_paper(tmp_path, results):
    from keytween.evaluation import write_report
    from keytween.evaluation.scoring import METRIC_BY_KEY, METRICS

    write_report(results, tmp_path / "out", {"data": "builtin"})
    markdown = (tmp_path / "out" / "results.md").read_text()
    tables = [block for block in markdown.split("\n\n") if block.startswith("| Method")]
    assert len(tables) == len(results.tables)
    for block, table in zip(tables, results.tables, strict=True):
        header, _, paper_row = block.splitlines()[:3]
        marks = [mark.strip() for mark in paper_row.strip("|").split("|")]
        assert marks == ["*vs the paper*", *(f"*{METRIC_BY_KEY[key].paper}*" for key in table.metrics)]
        assert len(marks) == header.count("|") - 1  # one mark per column
    assert "FID floor (real vs real) ↓ (4 clips)" in markdown
    assert all(metric.paper for metric in METRICS)
    record = json.loads((tmp_path / "out" / "results.json").read_text())
    assert record["paper_comparison"]["skating_gmd"].startswith("= GMD")


def test_update_document_replaces_only_its_section(tmp_path):
    from keytween.evaluation.report import DOC_BEGIN, DOC_END, update_document

    run = tmp_path / "assets" / "eval"
    run.mkdir(parents=True)
    (run / "results.md").write_text(
        "# keytween evaluation\n\n## In-betweening\n\n![bars](plots/bars.png)\n[web](https://example.org)\n"
    )
    page = tmp_path / "docs" / "results.md"
    page.parent.mkdir()
    page.write_text(f"# Results\n\nprose before\n\n{DOC_BEGIN}\nold tables\n{DOC_END}\n\nprose after\n")
    update_document(page, run / "results.md")
    text = page.read_text()
    assert text.startswith("# Results\n\nprose before\n\n") and text.endswith(f"{DOC_END}\n\nprose after\n")
    assert "old tables" not in text and "## keytween evaluation" in text and "### In-betweening" in text
    assert "![bars](../assets/eval/plots/bars.png)" in text and "(https://example.org)" in text
    update_document(page, run / "results.md")
    assert page.read_text() == text  # a second run gives the same page
    page.write_text("no markers\n")
    with pytest.raises(InputError, match="needs one"):
        update_document(page, run / "results.md")


def test_cli_sizes_quick_all_and_doc(tmp_path, tiny_model, tiny_evaluator, cli_data, capsys):
    import argparse

    from keytween.commands import eval as eval_command
    from keytween.commands.eval import FIELD_MM_TEXTS, QUICK, resolve_sizes
    from keytween.evaluation import scoring

    # The command writes the field's sizes down too (so that --help does not import the evaluation).
    assert (eval_command.FIELD_MM_TEXTS, eval_command.FIELD_MM_SAMPLES) == (
        scoring.FIELD_MM_TEXTS,
        scoring.FIELD_MM_SAMPLES,
    )

    field = argparse.Namespace(samples=None, quick=False, mm_texts=None)
    resolve_sizes(field)
    assert (field.samples, field.mm_texts, field.mm_texts_chosen) == ("all", FIELD_MM_TEXTS, False)
    quick = argparse.Namespace(samples=None, quick=True, mm_texts=None)
    resolve_sizes(quick)
    assert (quick.samples, quick.mm_texts) == (str(QUICK["samples"]), QUICK["mm_texts"])
    given = argparse.Namespace(samples="64", quick=True, mm_texts=0)
    resolve_sizes(given)
    assert (given.samples, given.mm_texts) == ("64", 0)

    page = tmp_path / "page.md"
    page.write_text("no markers\n")
    out = tmp_path / "out"
    assert _eval(out, tiny_model, tiny_evaluator, "--protocol", "partial", "--doc", str(page)) == 2
    err = capsys.readouterr().err
    assert "--doc" in err and err.count("\n") == 1 and not out.exists()

    from keytween.evaluation.report import DOC_BEGIN, DOC_END

    page.write_text(f"intro\n{DOC_BEGIN}\n{DOC_END}\n")
    code = main(
        [
            "eval",
            "--samples",
            "all",
            "--repeats",
            "1",
            "--steps",
            "2",
            "--protocol",
            "partial",
            "--methods",
            "real,full",
            "--mm-texts",
            "1",
            "--mm-samples",
            "11",
            "--model",
            str(tiny_model),
            "--evaluator",
            str(tiny_evaluator),
            "--workers",
            "1",
            "--quiet",
            "--out",
            str(out),
            "--doc",
            str(page),
        ]
    )
    assert code == 0, capsys.readouterr().err
    config = json.loads((out / "config.json").read_text())
    assert config["config"]["samples"] == 8 and config["config"]["whole_split"]  # every eligible test clip
    assert "--samples all" in config["command"] and "MModality" in page.read_text()
    assert "| *vs the paper* |" in page.read_text()


def test_a_motion_no_rigid_skeleton_fits_is_counted_not_a_crash():
    # A row's motion whose bones are metres long (linear interpolation of partial keys can give one) has
    # no BVH: its row's BVH keyframe error is over the other motions, the count is kept, a note names it.
    from types import SimpleNamespace

    from keytween.evaluation.scoring import _bvh_keyframe_error, unwritable_notes

    good = walking_clip(frames=40, seed=1)
    diverged = good * 40.0  # every bone 40 times its length: well over the 5 m a bone may have
    keys = Keyframes.from_joints(good, [0, 39])
    values = _bvh_keyframe_error([good, diverged], [keys, keys], 20.0)
    alone = _bvh_keyframe_error([good], [keys], 20.0)
    assert values == {"bvh_keyframe_error_cm": alone["bvh_keyframe_error_cm"], "unwritable": 1.0}
    assert np.isnan(_bvh_keyframe_error([diverged], [keys], 20.0)["bvh_keyframe_error_cm"])
    row = SimpleNamespace(label="Gradient", unwritable=1)
    table = SimpleNamespace(setting=SimpleNamespace(title="Sparsity K=5"), rows=[row])
    (note,) = unwritable_notes([table], 64)
    assert note.startswith("Sparsity K=5, Gradient: 1 of 64 motions give a bone over 5 m, which no rigid skeleton")
