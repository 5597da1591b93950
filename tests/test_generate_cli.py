"""keytween generate / edit / demo: files written, report contents, bad input as one line + exit 2."""

import json

import numpy as np
import pytest

from keytween.bvh import load_bvh
from keytween.cli import main
from keytween.metrics import jitter, skating_ratio
from keytween.motion import Motion

KEYFRAMES = {
    "fps": 20, "length": 40, "text": "a person walks forward",
    "keyframes": [{"frame": 0, "joints": {"pelvis": [1.0, 0.93, 2.0]}, "facing_deg": 45},
                  {"frame": 39, "joints": {"pelvis": [2.0, 0.93, 3.0], "right_wrist": [2.2, 1.1, 3.3]}}],
}  # fmt: skip


def generate_quietly(model, out, *words, steps: int = 4) -> int:
    """`keytween generate --model MODEL --out OUT --steps STEPS --video none --quiet WORDS...`'s exit code."""
    return main(
        [
            "generate",
            "--model",
            str(model),
            "--out",
            str(out),
            "--steps",
            str(steps),
            "--video",
            "none",
            "--quiet",
            *map(str, words),
        ]
    )


@pytest.fixture
def keyframe_file(tmp_path):
    path = tmp_path / "k.json"
    path.write_text(json.dumps(KEYFRAMES))
    return path


@pytest.mark.slow
def test_generate_writes_npz_bvh_video_and_report(tmp_path, tiny_model, keyframe_file, capsys):
    out = tmp_path / "out"
    code = main(
        [
            "generate",
            "--keyframes",
            str(keyframe_file),
            "--model",
            str(tiny_model),
            "--samples",
            "2",
            "--steps",
            "4",
            "--out",
            str(out),
            "--video",
            "gif",
            "--quiet",
            "--plot-refinement",
        ]
    )
    assert code == 0, capsys.readouterr().err
    names = {p.name for p in out.iterdir()}
    assert {"sample_0.npz", "sample_0.bvh", "sample_0.gif", "sample_1.npz", "report.json", "keyframes.json"} <= names
    assert {"sample_0_refinement.png", "sample_1_refinement.png"} <= names
    report = json.loads((out / "report.json").read_text())
    assert report["text"] == "a person walks forward" and len(report["samples"]) == 2
    for index, sample in enumerate(report["samples"]):
        assert sample["keyframe_error_max_cm"] < 1e-2 and sample["constrained_entries"] == 3
        # The report's measures are those of the motion written next to it.
        written = Motion.load(out / f"sample_{index}.npz")
        assert sample["skating_ratio"] == pytest.approx(skating_ratio(written.joints, written.fps), abs=1e-6)
        assert sample["jitter_m_per_s3"] == pytest.approx(jitter(written.joints, written.fps), rel=1e-5)
        assert sample["jitter_m_per_s3"] > 0  # a 2 m walk in 2 s moves
    motion = Motion.load(out / "sample_0.npz")
    assert motion.num_frames == 40 and motion.keyframes is not None
    assert np.abs(motion.joints[39, 0] - [2.0, 0.93, 3.0]).max() < 1e-4
    # The default BVH is a rigid skeleton: report.json says how far it is from the motion's joints.
    rigid = load_bvh(out / "sample_0.bvh", retarget=False).joints
    deviation = np.linalg.norm(rigid - motion.joints, axis=-1).max()
    assert abs(report["samples"][0]["bvh_max_deviation_cm"] - 100 * deviation) < 1e-3
    exact = tmp_path / "exact"
    assert generate_quietly(tiny_model, exact, "--keyframes", keyframe_file, "--bvh-joint-positions") == 0
    exact_report = json.loads((exact / "report.json").read_text())["samples"][0]
    assert exact_report["bvh_max_deviation_cm"] < 1e-3 and exact_report["bvh_keyframe_error_max_cm"] < 1e-3
    # An existing folder is kept unless --force.
    again = generate_quietly(tiny_model, out, "--keyframes", keyframe_file, steps=2)
    assert again == 2 and "--force" in capsys.readouterr().err
    assert (out / "sample_1.npz").exists()
    # --force replaces an earlier output, never a folder holding anything else (a user's notes, a subfolder).
    (out / "notes.txt").write_text("mine")
    forced = generate_quietly(tiny_model, out, "--keyframes", keyframe_file, "--force", steps=2)
    assert forced == 2 and "notes.txt" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "mine" and (out / "sample_1.npz").exists()
    (out / "notes.txt").unlink()
    assert generate_quietly(tiny_model, out, "--keyframes", keyframe_file, "--force", "--samples", "1", steps=2) == 0
    assert not (out / "sample_1.npz").exists() and (out / "sample_0.npz").exists()  # replaced, not merged


@pytest.mark.slow
def test_the_fast_preset(tmp_path, tiny_model, keyframe_file, capsys):
    out = tmp_path / "fast"
    code = main(
        [
            "--threads",
            "1",
            "generate",
            "--keyframes",
            str(keyframe_file),
            "--model",
            str(tiny_model),
            "--preset",
            "fast",
            "--precision",
            "bfloat16",
            "--out",
            str(out),
            "--video",
            "none",
            "--quiet",
        ]
    )
    assert code == 0, capsys.readouterr().err
    report = json.loads((out / "report.json").read_text())
    assert report["preset"] == "fast" and report["steps"] == 10 and report["timestep_spacing"] == "trailing"
    assert report["precision"] == "bfloat16"
    assert report["samples"][0]["keyframe_error_max_cm"] < 1e-2


@pytest.mark.slow
def test_keyframes_from_a_motion_and_editing(tmp_path, tiny_model, walk, capsys):
    source = Motion(walk[:40], 20.0, "a person walks")
    source.save(tmp_path / "walk.npz")
    out = tmp_path / "from"
    code = generate_quietly(
        tiny_model,
        out,
        "--text",
        "walk",
        "--keyframes-from",
        tmp_path / "walk.npz",
        "--frames",
        "0,20,39",
        "--joints",
        "pelvis,left_wrist",
        steps=3,
    )
    assert code == 0, capsys.readouterr().err
    generated = Motion.load(out / "sample_0.npz")
    assert np.abs(generated.joints[[0, 20, 39]][:, [0, 20]] - walk[[0, 20, 39]][:, [0, 20]]).max() < 1e-4
    edited = tmp_path / "edited"
    moved = (walk[30, 0] + [0.0, 0.0, 0.3]).tolist()  # the pelvis 30 cm further at frame 30
    (tmp_path / "moved.json").write_text(json.dumps({"keyframes": [{"frame": 30, "joints": {"pelvis": moved}}]}))
    code = main(
        [
            "edit",
            "--motion",
            str(tmp_path / "walk.npz"),
            "--keyframes",
            str(tmp_path / "moved.json"),
            "--lock",
            "0:10",
            "--model",
            str(tiny_model),
            "--steps",
            "3",
            "--out",
            str(edited),
            "--video",
            "none",
            "--quiet",
        ]
    )
    assert code == 0, capsys.readouterr().err
    result = Motion.load(edited / "sample_0.npz")
    assert np.abs(result.joints[:10] - walk[:10]).max() < 1e-4
    report = json.loads((edited / "report.json").read_text())
    assert np.abs(result.joints[30, 0] - moved).max() < 1e-4
    change = 100 * np.linalg.norm(result.joints - walk[:40], axis=-1).mean()
    assert report["locked"] == [[0, 10]] and report["mean_joint_change_from_source_cm"] == pytest.approx(
        change, rel=1e-4
    )
    assert 0.5 < change < 30  # the body moves towards the key over the frames around it, not the whole clip


@pytest.mark.slow
def test_a_30_fps_source_is_resampled_by_time_and_said_so(tmp_path, tiny_model, capsys):
    from conftest import walking_clip
    from keytween.bvh import save_bvh

    walk30 = walking_clip(frames=91, fps=30.0)  # 3 s
    save_bvh(Motion(walk30, 30.0), tmp_path / "walk30.bvh")
    out = tmp_path / "from30"
    code = generate_quietly(
        tiny_model,
        out,
        "--text",
        "walk",
        "--keyframes-from",
        tmp_path / "walk30.bvh",
        "--frames",
        "0,30,60",
        "--bvh-preset",
        "keytween",
        steps=3,
    )
    err = capsys.readouterr().err
    assert code == 0, err
    assert "is 30 fps; resampled by time to the model's 20 fps (61 frames" in err
    generated = Motion.load(out / "sample_0.npz")
    assert generated.num_frames == 61 and generated.fps == 20.0  # 3 s, not 4.55 s of slow motion
    # Frame 30 at 20 fps is 1.5 s: the source's frame 45 at 30 fps.
    assert np.abs(generated.joints[30] - walk30[45]).max() < 1e-3
    Motion(walk30, 30.0).save(tmp_path / "walk30.npz")
    code = main(
        [
            "edit",
            "--motion",
            str(tmp_path / "walk30.npz"),
            "--lock",
            "0:10",
            "--model",
            str(tiny_model),
            "--steps",
            "2",
            "--out",
            str(tmp_path / "edit30"),
            "--video",
            "none",
            "--quiet",
        ]
    )
    assert code == 0 and "resampled by time" in capsys.readouterr().err
    assert Motion.load(tmp_path / "edit30" / "sample_0.npz").num_frames == 61


@pytest.mark.parametrize(
    "arguments,message",
    [
        (["--text", "walk", "--length", "100000"], "exceeds this model's maximum"),
        (["--text", "walk", "--length", "1"], "at least 2"),
        (["--length", "20"], "give --text"),
        (["--text", "walk", "--length", "20", "--samples", "1000"], "samples"),
        (["--text", "walk", "--keyframes", "missing.json"], "file not found"),
        (["--text", "walk", "--keyframes-from", "missing.npz"], "--frames"),
        (["--text", "walk", "--frames", "0,1"], "--keyframes-from"),
    ],
)
def test_bad_generate_requests(tmp_path, tiny_model, capsys, arguments, message, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = main(["generate", *arguments, "--model", str(tiny_model), "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_bad_models_and_edits(tmp_path, tiny_model, capsys, walk):
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "config.json").write_text("{}")
    assert (
        main(
            [
                "generate",
                "--text",
                "w",
                "--length",
                "20",
                "--model",
                str(tmp_path / "broken"),
                "--out",
                str(tmp_path / "o"),
            ]
        )
        == 2
    )
    assert "config.json" in capsys.readouterr().err
    Motion(walk, 20.0).save(tmp_path / "m.npz")
    assert (
        main(
            [
                "edit",
                "--motion",
                str(tmp_path / "m.npz"),
                "--lock",
                "0-4",
                "--model",
                str(tiny_model),
                "--out",
                str(tmp_path / "e"),
            ]
        )
        == 2
    )
    assert "START:END" in capsys.readouterr().err
    # A motion at another frame rate is resampled by time (test_a_30_fps_source_is_resampled_by_time_and_said_so).


@pytest.mark.slow
def test_demo_runs_the_example(tmp_path, tiny_model, capsys):
    assert main(["demo", "--model", str(tiny_model), "--samples", "1", "--out", str(tmp_path / "demo")]) == 0
    assert (tmp_path / "demo" / "sample_0.mp4").is_file() and (tmp_path / "demo" / "sample_0.bvh").is_file()
    report = json.loads((tmp_path / "demo" / "report.json").read_text())
    assert report["samples"][0]["keyframe_error_max_cm"] < 1e-2


@pytest.mark.slow
def test_generated_files_are_skeletal_and_exact_in_the_bvh(tmp_path, tiny_model, keyframe_file, capsys):
    out = tmp_path / "out"
    assert generate_quietly(tiny_model, out, "--keyframes", keyframe_file) == 0
    line = capsys.readouterr().out
    assert "in the BVH" in line and "bones +-0.00 cm" in line
    sample = json.loads((out / "report.json").read_text())["samples"][0]
    assert sample["bvh_keyframe_error_max_cm"] < 1e-2 and sample["bvh_max_deviation_cm"] < 1e-2
    assert sample["bone_length_deviation_cm"] < 1e-3 and sample["skeletal"] and sample["warnings"] == []
    # The facing keyframe (45 degrees at frame 0) holds in the BVH too, and the CLI says so.
    assert sample["bvh_facing_error_max_deg"] < 1e-2 and sample["facing_error_max_deg"] < 1e-2
    assert "facing error max" in line
    motion = Motion.load(out / "sample_0.npz")
    assert motion.is_skeletal and motion.contacts is not None
    bvh = load_bvh(out / "sample_0.bvh")
    assert bvh.is_skeletal and np.abs(bvh.joints - motion.joints).max() < 1e-5


@pytest.mark.slow
def test_an_unreachable_keyframe_is_a_warning_with_exit_0(tmp_path, tiny_model, capsys):
    far = {"frame": 20, "joints": {"pelvis": [0, 0.93, 0], "right_wrist": [-2.5, 1.2, 0]}}
    stated = {
        "fps": 20,
        "length": 30,
        "text": "a person reaches out",
        "keyframes": [{"frame": 0, "joints": {"pelvis": [0, 0.93, 0]}}, far],
    }
    path = tmp_path / "far.json"
    path.write_text(json.dumps(stated))
    out = tmp_path / "out"
    assert generate_quietly(tiny_model, out, "--keyframes", path) == 0
    err = capsys.readouterr().err
    # Generation's policy for implausible keys misses the lower-ranked key of the conflict, in every sample,
    # and says why.
    assert "warning: sample 0: keyframe at frame 20: right_wrist missed by" in err
    assert "because it conflicts with the key of pelvis (out of reach)" in err
    sample = json.loads((out / "report.json").read_text())["samples"][0]
    assert len(sample["warnings"]) == 1 and "right_wrist" in sample["warnings"][0]
    motion = Motion.load(out / "sample_0.npz")
    assert np.abs(motion.joints[[0, 20], 0] - [0, 0.93, 0]).max() < 1e-4  # the reachable keys are met


@pytest.mark.slow
def test_raw_output_is_the_network_joints(tmp_path, tiny_model, keyframe_file, capsys):
    out = tmp_path / "out"
    assert generate_quietly(tiny_model, out, "--keyframes", keyframe_file, "--raw") == 0
    report = json.loads((out / "report.json").read_text())
    assert report["skeleton_solve"] is None and not report["samples"][0]["skeletal"]
    assert not Motion.load(out / "sample_0.npz").is_skeletal
