"""keytween.files' writing side: atomic writes under one temp-name scheme (unique per writer, in the
destination folder), their leftovers found and recognised, versioned JSON records."""

from __future__ import annotations

import json
import os
import threading

import pytest

from keytween.errors import CheckpointError, InputError
from keytween.files import atomic_write, atomic_write_text, read_record, temp_files, temp_path, temp_writer_pid
from keytween.outputs import check_folder


def test_concurrent_writers_of_one_file_never_share_a_temp_name(tmp_path):
    target = tmp_path / "cache.json"
    seen: list = []
    start = threading.Barrier(8)

    def write(temp, text):
        seen.append(temp)
        start.wait()  # every writer holds its temp file at once before any renames
        temp.write_text(text)

    threads = [
        threading.Thread(target=atomic_write, args=(target, lambda t, i=i: write(t, f"writer {i}" * 1000)))
        for i in range(8)
    ]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(set(seen)) == 8 and all(temp.parent == tmp_path for temp in seen)
    assert target.read_text() in {f"writer {i}" * 1000 for i in range(8)}  # one whole file, never a mix
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache.json"]


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temp(tmp_path):
    target = atomic_write_text(tmp_path / "report.json", "old\n")

    def broken(temp):
        temp.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(target, broken, fsync=True)
    assert target.read_text() == "old\n" and list(tmp_path.iterdir()) == [target]


def test_temp_names_are_found_next_to_their_file_and_name_their_writer(tmp_path):
    target = tmp_path / "corpus [v1].npz"  # glob characters in the name are taken literally
    temp = temp_path(target)
    temp.write_bytes(b"")
    (tmp_path / ".other.npz.1.ab.tmp").write_bytes(b"")
    assert temp_files(target) == [temp] and temp.parent == tmp_path and temp.name.startswith(f".{target.name}.")
    assert temp_writer_pid(temp) == os.getpid() and temp_writer_pid(tmp_path / "plain.tmp") == -1


def test_force_accepts_an_earlier_output_with_an_interrupted_write_only(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "sample_0.npz").write_bytes(b"x")
    temp_path(out / "sample_0.mp4").write_bytes(b"half a video")
    assert check_folder(out, force=True) == out
    (out / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="notes.txt"):
        check_folder(out, force=True)
    assert check_folder(out, force=True, ours=None) == out  # a writer that replaces only its own files


def test_a_record_of_another_format_or_unreadable_names_the_file(tmp_path):
    good, old, broken = tmp_path / "good.json", tmp_path / "old.json", tmp_path / "broken.json"
    good.write_text(json.dumps({"format": 2, "x": 1}))
    old.write_text(json.dumps({"format": 1}))
    broken.write_text("{")
    assert read_record(good, 2, "config") == {"format": 2, "x": 1}
    with pytest.raises(CheckpointError, match=f"{old}: checkpoint config format 1 is not 2"):
        read_record(old, 2, "checkpoint config", CheckpointError)
    with pytest.raises(InputError, match=f"{broken}: unreadable config"):
        read_record(broken, 2, "config")
