"""docs/settings.md, made from the settings' one definition (keytween.settings): every config's fields with
their option, type, default, bound and the studio's cap, and the keyframe file's fields from its JSON Schema.
tools/settings_table.py writes it (and the keyframe file's JSON Schema); tests check both are current."""

from __future__ import annotations

import argparse
from typing import Any

from keytween.checkpoint import SavedSettings
from keytween.diffusion import DiffusionConfig
from keytween.limits import MAX_COORDINATE
from keytween.model import ModelConfig
from keytween.sampling import SamplingConfig
from keytween.settings import Profile, Spec, specs
from keytween.settings.keyframes import file_schema
from keytween.settings.options import shown
from keytween.settings.run import STUDIO, CleanupSettings, EditSettings, GenerateSettings, ServeSettings
from keytween.training import TrainConfig

# (title, config, where it is read besides the options the table names)
GROUPS: tuple[tuple[str, type, str], ...] = (
    ("Sampling", SamplingConfig, "every sampling run: the library, the command line, the studio's requests"),
    ("Generation", GenerateSettings, "a generation: the command line, the studio's requests"),
    ("Editing", EditSettings, "an edit: the command line, the studio's edit requests"),
    ("Cleanup", CleanupSettings, "`keytween cleanup`: the skeleton solve of a motion from elsewhere"),
    ("Serving", ServeSettings, "`keytween serve`"),
    ("Training", TrainConfig, "a training run, saved as a checkpoint's `train` settings"),
    ("Model", ModelConfig, "a checkpoint's `model` settings (`train --size` names a set of them)"),
    ("Noise schedule", DiffusionConfig, "a checkpoint's `diffusion` settings"),
    ("Checkpoint", SavedSettings, "a checkpoint's `config.json` beside its settings"),
)


def options_of_settings() -> dict[tuple[str, str], str]:
    """(config name, field) -> its option and the commands that have it, e.g. "`--steps` (generate, edit)",
    read from the `keytween` command's parser (the options keytween.settings.options made)."""
    from keytween.cli import build_parser

    commands = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    found: dict[tuple[str, str], tuple[str, list[str]]] = {}
    for command, parser in commands.choices.items():
        for action in parser._actions:
            tag = getattr(action, "setting", None)
            if tag is not None:
                found.setdefault(tag, (action.option_strings[0], []))[1].append(command)
    return {tag: f"`{option}` ({', '.join(names)})" for tag, (option, names) in found.items()}


HEADER = """# Settings

Every setting keytween reads, from its one definition (`keytween.settings`): its type, default and bound. The
command line's options, their help, the studio's request fields and the checks of the configs saved beside
checkpoints are made from the same definitions; the studio serves some fields with tighter caps (its profile,
the "studio" column). A value outside its bound is refused with one line naming it (exit code 2 on the command
line, HTTP 422 in the studio, one line naming the file for a config read from disk).

This file is generated: `python tools/settings_table.py` writes it (and `src/keytween/schemas/keyframes.schema.json`);
`tests/test_settings.py` checks that both are current.
"""


def _cell(text: Any) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _kind(found: Spec) -> str:
    names = {int: "int", float: "float", str: "text", bool: "bool"}
    if found.kind is tuple:
        kind = f"list of {names.get(found.item, 'values')}"
    else:
        kind = names.get(found.kind, "name")
    return kind + (" or none" if found.optional else "")


def _default(found: Spec) -> str:
    if found.default is None:
        return found.setting.absent or "none"
    return f"`{shown(found.default)}`"


def _studio(found: Spec, profile: Profile) -> str:
    cap = profile.caps.get((found.config.__name__, found.name))
    return "" if cap is None else f"at most {shown(cap)}"


def settings_markdown() -> str:
    """The text of docs/settings.md."""
    lines = [HEADER]
    options = options_of_settings()
    for title, config, where in GROUPS:
        lines += [f"## {title}", "", f"`{config.__name__}`: {where}.", ""]
        lines += [
            "| setting | option | type | default | bound | studio | what it is |",
            "|---|---|---|---|---|---|---|",
        ]
        for found in specs(config).values():
            bound = found.bounds(compact=True)
            option = options.get((config.__name__, found.name), "")
            row = [f"`{found.name}`", option, _kind(found), _default(found), bound, _studio(found, STUDIO), found.help]
            lines.append("| " + " | ".join(_cell(cell) for cell in row) + " |")
        lines.append("")
    lines += _keyframe_file_lines()
    return "\n".join(lines).rstrip("\n") + "\n"


def _bound_of(schema: dict[str, Any]) -> str:
    words = []
    for key, word in (("minimum", "at least {}"), ("exclusiveMinimum", "above {}"), ("maximum", "at most {}"),
                      ("exclusiveMaximum", "below {}"), ("maxLength", "at most {} characters"),
                      ("minProperties", "at least {} joint"), ("const", "{}")):  # fmt: skip
        if key in schema:
            value = schema[key]
            words.append(word.format(f"{value:,}" if isinstance(value, int) else f"{value:g}"
                                     if isinstance(value, float) else f"`{value}`"))  # fmt: skip
    if "enum" in schema and len(schema["enum"]) <= 4:
        words.append("one of " + ", ".join(schema["enum"]))
    return ", ".join(words)


def _keyframe_file_lines() -> list[str]:
    schema = file_schema()
    entry = schema["$defs"]["KeyframeEntryIn"]
    lines = [
        "## Keyframe file",
        "",
        "`keytween.settings.keyframes.KeyframeFileIn` (the JSON Schema `src/keytween/schemas/keyframes.schema.json` "
        "is made from it): `generate --keyframes`, `edit --keyframes`, the studio's keyframes. Positions are also "
        f"refused beyond {MAX_COORDINATE:,.0f} m of the origin once units apply (`keytween.limits.MAX_COORDINATE`); "
        "joints may be named by their SMPL names or aliases.",
        "",
        "| field | type | default | bound | what it is |",
        "|---|---|---|---|---|",
    ]
    for prefix, definition in (("", schema), ("keyframes[].", entry)):
        for name, value in definition["properties"].items():
            branches = [branch for branch in value.get("anyOf", ()) if branch.get("type") != "null"]
            value = {**value, **branches[0]} if len(branches) == 1 else value
            kind = value.get("type", "object")
            kind = {"integer": "int", "number": "float", "string": "text", "array": "list"}.get(kind, kind)
            required = name in definition.get("required", ())
            default = "required" if required else (f"`{value['default']}`" if "default" in value else "none")
            row = [f"`{prefix}{name}`", kind, default, _bound_of(value), value.get("description", "")]
            lines.append("| " + " | ".join(_cell(cell) for cell in row) + " |")
    return lines
