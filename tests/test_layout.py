"""The package's layout against docs/design.md: the module map lists every module of the tree (and
nothing else), and no module imports from a later layer than its own (no upward imports)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

import keytween

PACKAGE = Path(keytween.__file__).parent
DESIGN = Path(__file__).parents[1] / "docs" / "design.md"


def tree_modules() -> set[str]:
    """Every module under src/keytween, by its dotted name (a package by its own name)."""
    names = set()
    for path in PACKAGE.rglob("*.py"):
        parts = ("keytween", *path.relative_to(PACKAGE).with_suffix("").parts)
        names.add(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def module_map() -> dict[str, int]:
    """Module -> layer number from the module table of docs/design.md's "Modules" section."""
    section = DESIGN.read_text().split("## Modules", 1)[1].split("\n## ", 1)[0]
    layers: dict[str, int] = {}
    for line in section.splitlines():
        cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
        if len(cells) != 3 or not cells[0].startswith("`"):
            continue
        names = re.findall(r"`([\w.]+)`", cells[0])
        layer = int(re.match(r"\d+", cells[1]).group())
        for name in names:
            full = names[0] + name if name.startswith(".") else name
            assert full not in layers, f"docs/design.md lists {full} twice"
            layers[full] = layer
    return layers


def imports_of(path: Path, module: str, known: set[str]) -> list[tuple[int, str]]:
    """(line, module) of every keytween module that `module`'s file imports, at any depth of the file
    (lazy imports inside functions count: they are dependencies all the same)."""
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names if alias.name.split(".")[0] == "keytween"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            if source.split(".")[0] != "keytween":
                continue
            for alias in node.names:  # `from keytween.data import corpus` imports the module keytween.data.corpus
                submodule = f"{source}.{alias.name}"
                found.append((node.lineno, submodule if submodule in known else source))
    return found


def test_the_module_map_lists_every_module_of_the_tree():
    listed, present = set(module_map()), tree_modules()
    assert not present - listed, f"modules missing from docs/design.md's module map: {sorted(present - listed)}"
    assert not listed - present, f"docs/design.md lists modules the tree does not have: {sorted(listed - present)}"


@pytest.mark.slow
def test_no_module_imports_from_a_later_layer():
    layers = module_map()
    known = set(layers)
    upward = []
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = ("keytween", *path.relative_to(PACKAGE).with_suffix("").parts)
        module = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        for line, target in imports_of(path, module, known):
            assert target in layers, f"{module} (line {line}) imports {target}, which docs/design.md does not list"
            if layers[target] > layers[module]:
                upward.append(
                    f"{module} (layer {layers[module]}, line {line}) imports {target} (layer {layers[target]})"
                )
    assert not upward, "upward imports:\n" + "\n".join(upward)


def test_the_import_check_sees_upward_imports(tmp_path):
    # The check itself: a lazy import inside a function, a `from package import submodule` and a relative
    # import are all found and resolved.
    source = tmp_path / "probe.py"
    source.write_text(
        "def f():\n    from keytween.studio import app\n\nfrom .cli import main\nimport keytween.data.corpus\n"
    )
    known = {"keytween.studio", "keytween.studio.app", "keytween.cli", "keytween.data.corpus"}
    found = imports_of(source, "keytween.probe", known)
    assert sorted(found) == [(2, "keytween.studio.app"), (4, "keytween.cli"), (5, "keytween.data.corpus")]


# The size rule of docs/design.md ("Layout"): modules and functions past these lengths say why at their top.
MODULE_LINES = 520
FUNCTION_LINES = 80
ROOT = Path(__file__).parents[1]
SOURCES = ("src", "tests", "benchmarks", "tools")


@pytest.mark.slow
def test_no_module_or_function_is_over_long_without_a_reason():
    """A module of the package, benchmarks/ or tools/ over MODULE_LINES lines, or a function there over
    FUNCTION_LINES (as ruff formats them), says why at its top: "# Long: ..." in a module's first lines,
    "# One piece: ..." after a function's docstring. Tests are exempt: one file per module tested."""
    long = []
    paths = [*PACKAGE.rglob("*.py"), *(ROOT / "benchmarks").glob("*.py"), *(ROOT / "tools").glob("*.py")]
    for path in sorted(paths):
        text = path.read_text()
        lines = text.splitlines()
        if len(lines) > MODULE_LINES and "# Long: " not in "\n".join(lines[:30]):
            long.append(f"{path.relative_to(ROOT)}: {len(lines)} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                top = "\n".join(lines[node.lineno - 1 : node.body[0].end_lineno + 3])
                if length > FUNCTION_LINES and "# One piece: " not in top:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {length} lines")
    assert not long, "over long without a reason:\n" + "\n".join(long)


def test_the_tree_is_formatted_and_linted():
    """`make lint` holds: ruff's checks and its formatter (pyproject.toml) leave every source file as it is."""
    import subprocess
    import sys

    for command in (["check", "--quiet"], ["format", "--check", "--quiet"]):
        done = subprocess.run(
            [sys.executable, "-m", "ruff", *command, *SOURCES], cwd=ROOT, capture_output=True, text=True
        )
        assert done.returncode == 0, f"ruff {' '.join(command)}:\n{done.stdout}{done.stderr}"
