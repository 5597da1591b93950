"""The core install without its extras: keytween imports, generates and solves; each command that needs a
missing extra (studio, video, plots, training) is refused in one line naming it, before any work."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from keytween.extras import EXTRAS, command_needs

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "src"
# The import names of every optional package (the extras' and the tests'): hidden from the child.
HIDDEN = sorted({module for modules in EXTRAS.values() for module in modules} | {"tensorboard", "diffusers"})

# A sitecustomize that makes the optional packages unimportable, as on a core-only install.
BLOCKER = """
import importlib.abc, sys
HIDDEN = set({hidden!r})
class Hide(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split(".")[0] in HIDDEN:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None
sys.meta_path.insert(0, Hide())
"""


@pytest.fixture(scope="module")
def core(tmp_path_factory):
    """Run python code in a child where only the core dependencies can be imported."""
    folder = tmp_path_factory.mktemp("core")
    (folder / "sitecustomize.py").write_text(BLOCKER.format(hidden=HIDDEN))
    environment = {**os.environ, "PYTHONPATH": f"{folder}{os.pathsep}{SOURCE}", "OMP_NUM_THREADS": "1"}

    def run(code: str, cwd: Path) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-c", code], cwd=cwd, env=environment, capture_output=True, text=True, timeout=600
        )

    return run


@pytest.mark.slow  # a child process that imports keytween and generates
def test_the_core_imports_generates_and_refuses_what_needs_an_extra(core, tmp_path, tiny_model):
    model = str(tiny_model)
    code = f"""
import json, sys
from keytween.cli import main
import keytween, keytween.pipeline, keytween.solve, keytween.bvh, keytween.io
codes = {{}}
codes["generate"] = main(["generate", "--model", {model!r}, "--text", "a person walks", "--length", "20",
                          "--steps", "2", "--video", "none", "--quiet", "--out", "made"])
for name, argv in {{
    "mp4": ["generate", "--model", {model!r}, "--text", "walk", "--length", "20", "--out", "refused"],
    "plot": ["generate", "--model", {model!r}, "--text", "walk", "--length", "20", "--video", "none",
             "--plot-refinement", "--out", "refused"],
    "serve": ["serve", "--port", "0"],
    "render": ["render", "made/sample_0.npz", "--out", "refused.mp4"],
}}.items():
    codes[name] = main(argv)
errors = []
for call in (lambda: keytween.render_motion, lambda: __import__("keytween.studio.app")):
    try:
        call()
    except keytween.InputError as error:
        errors.append(str(error))
print(json.dumps({{"codes": codes, "errors": errors, "hidden": sorted(m for m in sys.modules if m.split(".")[0]
                   in {HIDDEN!r})}}))
"""
    answer = core(code, tmp_path)
    assert answer.returncode == 0, answer.stderr[-3000:]
    result = json.loads(answer.stdout.strip().splitlines()[-1])
    assert result["hidden"] == []
    assert result["codes"] == {"generate": 0, "mp4": 2, "plot": 2, "serve": 2, "render": 2}
    assert (tmp_path / "made" / "sample_0.npz").is_file() and (tmp_path / "made" / "sample_0.bvh").is_file()
    assert not (tmp_path / "refused").exists() and not (tmp_path / "refused.mp4").exists()
    lines = [line for line in answer.stderr.splitlines() if "error:" in line]
    for extra in ("video", "plots", "studio"):
        assert any(f"pip install 'keytween[{extra}]'" in line for line in lines), (extra, lines)
    assert "Traceback" not in answer.stderr
    assert len(result["errors"]) == 2
    assert "'video' extra" in result["errors"][0] and "'studio' extra" in result["errors"][1]


def test_each_command_names_the_extras_it_needs():
    from keytween.cli import build_parser

    def needs(*argv: str) -> list[str]:
        return [extra for extra, _ in command_needs(build_parser(argv[0]).parse_args(list(argv)))]

    assert needs("generate", "--text", "walk", "--length", "20", "--out", "o") == ["video"]
    assert needs("generate", "--text", "walk", "--length", "20", "--out", "o", "--video", "none") == []
    assert needs("edit", "--motion", "m.npz", "--out", "o", "--video", "gif") == ["video"]
    assert needs("serve") == ["studio", "video"]
    assert needs("train", "--out", "run") == ["training"]
    assert needs("train", "--out", "run", "--no-tensorboard") == []
    assert needs("demo") == ["video"]
    assert needs("convert", "a.npy", "b.npz") == []


def test_the_extras_list_their_packages_and_no_source_imports_an_unlisted_one():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    assert {"studio", "video", "plots", "training", "clip", "all", "dev"} <= set(extras)
    listed = " ".join(project["dependencies"] + [d for deps in extras.values() for d in deps]).lower()
    assert "sentence-transformers" not in listed  # keytween never imports it
    core = " ".join(project["dependencies"]).lower()
    for package in ("fastapi", "uvicorn", "matplotlib", "imageio-ffmpeg", "tensorboard", "transformers", "diffusers"):
        assert package not in core, package
    assert "diffusers" in " ".join(extras["dev"])  # only the tests use it
    # No module of the package imports diffusers or sentence-transformers; transformers only in text.py.
    for path in SOURCE.rglob("*.py"):
        text = path.read_text()
        if "diffusers" not in text and "transformers" not in text:
            continue
        for node in ast.walk(ast.parse(text)):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            names += [node.module] if isinstance(node, ast.ImportFrom) and node.module and not node.level else []
            for name in names:
                top = name.split(".")[0]
                assert top not in ("diffusers", "sentence_transformers"), (path, name)
                assert top != "transformers" or path.name == "text.py", (path, name)
