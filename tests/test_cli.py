import os

import numpy as np
import pytest

import keytween
from keytween.cli import main
from keytween.features import features_to_joints, joints_to_features
from keytween.motion import Motion


def test_help_and_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert keytween.__version__ in capsys.readouterr().out
    assert main([]) == 0
    assert "convert" in capsys.readouterr().out


def test_convert_between_features_joints_and_npz(tmp_path, walk):
    features = joints_to_features(walk)
    np.save(tmp_path / "clip.npy", features)
    assert main(["convert", str(tmp_path / "clip.npy"), str(tmp_path / "clip.npz")]) == 0
    motion = Motion.load(tmp_path / "clip.npz")
    assert motion.fps == 20.0 and np.abs(motion.joints - features_to_joints(features)).max() < 1e-6
    assert main(["convert", str(tmp_path / "clip.npz"), str(tmp_path / "joints.npy")]) == 0
    assert np.load(tmp_path / "joints.npy").shape == (len(walk) - 1, 22, 3)
    # joints .npy -> features .npy (the other kind), then back to joints: the same motion.
    assert main(["convert", str(tmp_path / "joints.npy"), str(tmp_path / "again.npy")]) == 0
    again = np.load(tmp_path / "again.npy")
    assert again.shape == (len(walk) - 2, 263)
    assert np.abs(features_to_joints(again) - motion.joints[:-1]).max() < 1e-5
    assert main(["convert", str(tmp_path / "joints.npy"), str(tmp_path / "abs.npy"), "--layout", "absolute"]) == 0
    assert np.abs(features_to_joints(np.load(tmp_path / "abs.npy"), "absolute") - motion.joints[:-1]).max() < 1e-5


@pytest.mark.parametrize(
    "content,message",
    [(np.zeros((10, 21, 3)), "expected features"), (np.full((10, 263), np.nan), "NaN"), (np.zeros((1, 22, 3)), None)],
)
def test_convert_bad_input_is_one_line_and_exit_2(tmp_path, capsys, content, message):
    np.save(tmp_path / "bad.npy", content)
    target = tmp_path / "out.npy"
    code = main(["convert", str(tmp_path / "bad.npy"), str(target), "--to", "features"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert err.count("\n") == 1 and ("bad.npy" in err or "frame" in err), err
    if message:
        assert message in err
    assert not target.exists()


def test_convert_refuses_to_overwrite(tmp_path, capsys, walk):
    np.save(tmp_path / "j.npy", walk)
    (tmp_path / "out.npz").write_bytes(b"precious")
    assert main(["convert", str(tmp_path / "j.npy"), str(tmp_path / "out.npz")]) == 2
    assert "--force" in capsys.readouterr().err
    assert (tmp_path / "out.npz").read_bytes() == b"precious"
    assert main(["convert", str(tmp_path / "j.npy"), str(tmp_path / "out.npz"), "--force"]) == 0
    assert main(["convert", str(tmp_path / "j.npy"), str(tmp_path / "out.txt")]) == 2
    assert "unsupported file type" in capsys.readouterr().err


def test_thread_choice(monkeypatch):
    from keytween.cli import choose_threads
    from keytween.errors import InputError

    monkeypatch.delenv("KEYTWEEN_THREADS", raising=False)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    assert choose_threads(3) == 3
    assert 1 <= choose_threads() <= len(os.sched_getaffinity(0))
    monkeypatch.setattr(os, "getloadavg", lambda: (50.0, 50.0, 50.0))
    assert choose_threads() == 1  # every core busy with other work: one thread, never more than are free
    monkeypatch.setenv("KEYTWEEN_THREADS", "2")
    assert choose_threads() == 2
    monkeypatch.setenv("KEYTWEEN_THREADS", "two")
    with pytest.raises(InputError, match="whole number"):
        choose_threads()
    with pytest.raises(InputError, match="at least 1"):
        choose_threads(0)
    # Far more threads than cores: clamped (OpenMP segfaults starting 100,000 threads).
    assert choose_threads(100_000) == 4 * len(os.sched_getaffinity(0))
    monkeypatch.setenv("KEYTWEEN_THREADS", "100000")
    assert choose_threads() == 4 * len(os.sched_getaffinity(0))
