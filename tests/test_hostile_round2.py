"""A representative share of benchmarks/hostile.py's cases, run as the benchmark runs them (each forked under
`ulimit -v 4000000` with a time limit) and classified the same way: every one must be ok (exit 0 with valid
output, or exit 2 with one line naming the problem), with no file lost, nothing partial left and a peak
under 1 GB. The benchmark runs all of them (docs/hardening.md)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import hostile  # noqa: E402  (the benchmark's generator and runner)

# (group, a word of the command line): one case each, a cause of each kind the generator looks for.
REPRESENTATIVE = [
    ("json:generate --keyframes", "digits_5000"),
    ("json:generate --keyframes", "nested_100k"),
    ("json:edit --keyframes", "non_utf8"),
    ("json:cleanup --mapping", "map_deep"),
    ("json:convert --mapping", "float_1e400"),
    ("json:import-joints --captions", "cap_digits"),
    ("keys:generate", "kf_fps_30"),
    ("keys:generate", "kf_fps_1e-300"),
    ("keys:generate", "kf_text_20k"),
    ("keys:cleanup", "kf_pelvis_1e30"),
    ("npz:edit", "text_20M"),
    ("npz:convert", "joints_1e39"),
    ("npz:convert", "fps_1e-300"),
    ("npz:convert", "frames_1M"),
    ("npz:render", "text_dollar"),
    ("bvh:convert", "ft_1e-320"),
    ("bvh:cleanup", "ft_1e-320"),
    ("bvh:convert", "pos_1e300"),
    ("bvh:edit", "non_utf8"),
    ("npy:import-joints", "huge_header"),
    ("npy:import-joints", "1e39"),
    ("model:generate", "cfg_heads_0"),
    ("model:generate", "cfg_channels_200000"),
    ("model:serve", "cfg_digits"),
    ("model:export-model", "cfg_nested"),
    ("run:train --resume", "latest_binary"),
    ("run:train --resume", "metrics_junk"),
    ("text:render --title", "walk walk"),
    ("text:generate --text (mp4)", "$\\foo$"),
    ("text:generate --text", "\udcff"),
    ("output:generate", "/proc/m"),
    ("output:convert", "x" * 300),
    ("lost:generate --force", "--force"),
    ("lost:render --force", "--force"),
    ("disk:generate", "--force"),
    ("disk:convert", "--force"),
    ("semantic", ",,,"),
    ("semantic", "20:60"),
    ("semantic", "400x80000"),
    ("number:train", "--lr 1e308"),
    ("number:cleanup", "--smoothing 1e308"),
    ("number:serve", "--quota-mb 1e308"),
    ("number:eval", "--repeats 1000000000"),
]


def _chosen() -> list[hostile.Case]:
    cases = hostile.all_cases()
    chosen = []
    for group, word in REPRESENTATIVE:
        found = [case for case in cases if case.group == group and word in " ".join(case.argv)]
        assert found, (group, word)
        chosen.append(found[0])
    return chosen


# Slow as a whole: its cases run as command lines in child processes (make test-fast leaves them out).
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("hostile")


@pytest.fixture(scope="module")
def results(scratch) -> list[hostile.Result]:
    return hostile.run_cases(_chosen(), workers=1, scratch=scratch, progress=False)


def test_the_representative_cases_cover_every_kind_of_input():
    groups = {case.group.split(":")[0] for case in _chosen()}
    assert groups == {"json", "keys", "npz", "bvh", "npy", "model", "run", "text", "output", "lost", "disk",
                      "semantic", "number"}  # fmt: skip


@pytest.mark.parametrize("index", range(len(REPRESENTATIVE)), ids=[f"{g} {ascii(w[:20])}" for g, w in REPRESENTATIVE])
def test_hostile_input_is_refused_in_one_line_or_done_right(results, index):
    result = results[index]
    assert result.kind == "ok", f"{result.case.line}: {result.kind}: {result.detail}"
    assert result.peak_mb < hostile.PEAK_LIMIT_KB / 1024, f"{result.case.line}: {result.peak_mb:.0f} MB"


def test_the_classifier_sees_what_it_must(scratch):
    # The runner's own check: a case known bad in each way is classified so (a generator that called everything
    # ok would pass every case above).
    cases = [
        hostile.Case("check", ["convert", "in/good.npz", "out.bvh"], refuse=True),  # exit 0 where refusal was due
        hostile.Case("check", ["convert", "in/good.npz", "out.bvh", "--fps", "x"]),  # exit 2, one line: ok
    ]
    found = hostile.run_cases(cases, workers=1, scratch=scratch, progress=False)
    assert [result.kind for result in found] == ["accepted-bad", "ok"], [(r.kind, r.detail) for r in found]
