"""The package's layout against docs/design.md: the module map lists every module of the tree (and
nothing else), no module imports from a later layer than its own (no upward imports, so none against the
three parts: the motion core, the diffusion layer, the application), and the import graph has no cycle."""

from __future__ import annotations

import ast
import importlib
import inspect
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


PARTS = ("core", "diffusion", "application")


def layer_parts() -> dict[int, str]:
    """Layer number -> its part (core, diffusion, application) from the layer table of docs/design.md."""
    section = DESIGN.read_text().split("## Modules", 1)[1].split("\n## ", 1)[0]
    parts: dict[int, str] = {}
    for line in section.splitlines():
        cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
        if len(cells) == 3 and re.match(r"\d+ ", cells[0]):
            parts[int(cells[0].split()[0])] = cells[1]
    return parts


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


def import_edges(path: Path, module: str, known: set[str]) -> list[tuple[int, str, bool]]:
    """(line, module, lazy) of every keytween module that `module`'s file imports, at any depth of the file;
    lazy: the import is inside a function (it runs when the function does). Imports under
    `if TYPE_CHECKING:` are module-level: the module's types depend on the target all the same."""
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found = []
    tree = ast.parse(path.read_text())
    lazy_lines = {
        inner.lineno
        for node in ast.walk(tree)
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
        for inner in ast.walk(node)
        if isinstance(inner, (ast.Import, ast.ImportFrom))
    }
    for node in ast.walk(tree):
        lazy = getattr(node, "lineno", None) in lazy_lines
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name, lazy) for alias in node.names if alias.name.split(".")[0] == "keytween"]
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
                found.append((node.lineno, submodule if submodule in known else source, lazy))
    return found


def imports_of(path: Path, module: str, known: set[str]) -> list[tuple[int, str]]:
    """(line, module) of every keytween module that `module`'s file imports, at any depth of the file
    (lazy imports inside functions count: they are dependencies all the same)."""
    return [(line, target) for line, target, _ in import_edges(path, module, known)]


def package_files() -> dict[str, Path]:
    """Every module of the package by its dotted name -> its file."""
    files = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = ("keytween", *path.relative_to(PACKAGE).with_suffix("").parts)
        files[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return files


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of a directed graph (its nodes in order, the first repeated at the end), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for target in sorted(graph.get(node, ())):
            if state.get(target) == 1:
                return path[path.index(target) :] + [target]
            if target not in state and (cycle := visit(target)):
                return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


# A lazy import (inside a function) may close an import cycle only where its line says why: "# lazy: ...".
LAZY_REASON = "# lazy: "


def import_graph(include_lazy: bool) -> dict[str, set[str]]:
    """Module -> the keytween modules it imports (module-level ones; with include_lazy, also the lazy ones
    whose line gives no LAZY_REASON)."""
    files = package_files()
    known = set(files)
    graph: dict[str, set[str]] = {}
    for module, path in files.items():
        lines = path.read_text().splitlines()
        graph[module] = {
            target
            for line, target, lazy in import_edges(path, module, known)
            if target != module and (not lazy or (include_lazy and LAZY_REASON not in lines[line - 1]))
        }
    return graph


def test_the_module_map_lists_every_module_of_the_tree():
    listed, present = set(module_map()), tree_modules()
    assert not present - listed, f"modules missing from docs/design.md's module map: {sorted(present - listed)}"
    assert not listed - present, f"docs/design.md lists modules the tree does not have: {sorted(listed - present)}"


def test_the_layers_make_three_parts_in_order_with_the_modules_the_design_puts_there():
    parts, layers = layer_parts(), module_map()
    assert set(parts.values()) == set(PARTS), f"docs/design.md's layer table names the parts {set(parts.values())}"
    in_order = [PARTS.index(parts[number]) for number in sorted(parts)]
    assert in_order == sorted(in_order), "the parts' layers must run core, then diffusion, then application"
    assert set(layers.values()) <= set(parts), "a module sits in a layer the layer table does not have"
    # Where the design puts them: the motion core knows no feature code, the diffusion layer no application.
    expected = {
        "core": ("keytween.skeleton", "keytween.geometry", "keytween.motion", "keytween.bvh", "keytween.bvh.parse",
                 "keytween.rotations", "keytween.corrections"),
        "diffusion": ("keytween.features", "keytween.keyframes", "keytween.conditioning", "keytween.model",
                      "keytween.diffusion", "keytween.refinement", "keytween.step_hooks", "keytween.pipeline",
                      "keytween.training", "keytween.checkpoint"),
        "application": ("keytween.keyframe_file", "keytween.settings.keyframes", "keytween.outputs",
                        "keytween.evaluation", "keytween.evaluation.runner", "keytween.cli", "keytween.studio",
                        "keytween.commands.generate", "keytween.render"),
    }  # fmt: skip
    for part, modules in expected.items():
        misplaced = [module for module in modules if parts[layers[module]] != part]
        assert not misplaced, f"docs/design.md puts {misplaced} outside the {part}"


@pytest.mark.slow
def test_no_module_imports_from_a_later_layer():
    layers, parts = module_map(), layer_parts()
    known = set(layers)
    upward = []
    for module, path in package_files().items():
        for line, target in imports_of(path, module, known):
            assert target in layers, f"{module} (line {line}) imports {target}, which docs/design.md does not list"
            if layers[target] > layers[module]:
                across = parts[layers[module]] != parts[layers[target]]
                against = f", the {parts[layers[module]]} importing the {parts[layers[target]]}" if across else ""
                upward.append(
                    f"{module} (layer {layers[module]}, line {line}) imports {target} (layer {layers[target]}{against})"
                )
    assert not upward, "upward imports:\n" + "\n".join(upward)


@pytest.mark.slow
def test_no_import_cycle():
    """No module imports itself back through others: at module level (TYPE_CHECKING imports included), nor
    through lazy imports inside functions unless the lazy line says why ("# lazy: ...")."""
    cycle = find_cycle(import_graph(include_lazy=False))
    assert cycle is None, "an import cycle at module level: " + " -> ".join(cycle)
    cycle = find_cycle(import_graph(include_lazy=True))
    assert cycle is None, f"an import cycle through a lazy import without '{LAZY_REASON}why': " + " -> ".join(cycle)


def test_the_cycle_check_sees_cycles_and_lazy_imports(tmp_path):
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"a"}}) == ["a", "a"]
    source = tmp_path / "probe.py"
    source.write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from keytween.cli import main\n\n"
        "def f():\n    import keytween.studio\n"
    )
    found = import_edges(source, "keytween.probe", {"keytween.cli", "keytween.studio"})
    assert sorted(found) == [(3, "keytween.cli", False), (6, "keytween.studio", True)]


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


# The keyframe types besides Keyframes: none of them, nor a function that takes or returns one, is imported
# from one part into another (docs/design.md, "Modules": one keyframe type crosses each boundary).
OTHER_KEYFRAME_TYPES = ("KeyframeSelection", "Constraints", "KeyframeFile", "KeyframeFileIn", "KeyframeEntryIn")


def names_between_parts() -> list[tuple[str, int, str, str]]:
    """(module, line, source, name) of every `from source import name` where source lies in another part."""
    layers, parts = module_map(), layer_parts()
    found = []
    for module, path in package_files().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.ImportFrom) or node.module not in layers:
                continue
            if parts[layers[node.module]] == parts[layers[module]]:
                continue
            found += [(module, node.lineno, node.module, alias.name) for alias in node.names
                      if f"{node.module}.{alias.name}" not in layers]  # fmt: skip
    return found


def is_other_keyframe_type(value: object) -> bool:
    """Whether value is one of OTHER_KEYFRAME_TYPES or a function whose annotations name one."""
    if isinstance(value, type):
        return value.__name__ in OTHER_KEYFRAME_TYPES
    if not inspect.isfunction(value):
        return False
    annotations = " ".join(str(annotation) for annotation in inspect.get_annotations(value).values())
    return any(re.search(rf"\b{name}\b", annotations) for name in OTHER_KEYFRAME_TYPES)


def test_one_keyframe_type_crosses_each_boundary_between_the_parts():
    crossing = [
        f"{module} (line {line}) imports {name} from {source}"
        for module, line, source, name in names_between_parts()
        if is_other_keyframe_type(getattr(importlib.import_module(source), name))
    ]
    assert not crossing, "keyframe types other than Keyframes between the parts:\n" + "\n".join(crossing)


def test_the_keyframe_type_check_sees_types_and_functions_that_take_or_return_them():
    from keytween import keyframes, refinement

    assert is_other_keyframe_type(keyframes.KeyframeSelection) and is_other_keyframe_type(refinement.Constraints)
    assert is_other_keyframe_type(keyframes.sample_inbetween) and is_other_keyframe_type(
        keyframes.keyframes_from_selection
    )
    assert not is_other_keyframe_type(keyframes.inbetween_keyframes) and not is_other_keyframe_type(keyframes.PELVIS)
    assert not is_other_keyframe_type(refinement.Placement)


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
