"""Command-line options made from settings (keytween.settings): the option's type, choices, default and help
text (with the default and the bound) come from the field, and `check_options` checks the values given
against the same bound, before any work."""

from __future__ import annotations

import argparse
from typing import Any

from keytween.settings import Profile, Spec, spec

FROM_SCHEMA: Any = object()  # the option's default is the field's


def shown(value: Any) -> str:
    """A default as the help text shows it."""
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, tuple):
        return ", ".join(shown(item) for item in value)
    return str(value)


def help_text(found: Spec, note: str | None = None) -> str:
    """The field's help, then its default (or `note` about it) and its bound, as one option's help."""
    parts = []
    if note is not None:
        parts.append(note)
    elif found.default is not None:
        parts.append(f"default {shown(found.default)}")
    elif found.setting.absent:
        parts.append(f"default: {found.setting.absent}")
    bound = "" if found.setting.choices else found.bounds(compact=True)
    if bound:
        parts.append(bound)
    text = f"{found.help} ({'; '.join(parts)})" if parts else found.help
    return text.replace("%", "%%")  # argparse formats help with %


def add_option(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    config: type,
    name: str,
    *,
    default: Any = FROM_SCHEMA,
    note: str | None = None,
    profile: Profile | None = None,
    **extra: Any,
) -> argparse.Action:
    """Add the option of config's field `name`: default FROM_SCHEMA takes the field's, None leaves the field's
    to the code that reads it (the help still says it, or says `note`), another value is the command's own;
    `extra` goes to add_argument."""
    found = spec(config, name, profile)
    value = found.default if default is FROM_SCHEMA else default
    if note is None and default is not FROM_SCHEMA and default is not None:
        note = f"default {shown(default)}"  # a command's own default for the field (demo's 3 samples)
    arguments: dict[str, Any] = {"default": value, "help": help_text(found, note)}
    if found.kind is bool:  # --name, and --no-name where the default is on
        arguments["action"] = argparse.BooleanOptionalAction if value is True else "store_true"
    elif found.setting.choices:
        arguments["choices"] = found.setting.choices
        arguments["default"] = None if value is None else str(value)
    elif found.kind in (int, float):
        arguments["type"] = found.kind
    if found.kind in (int, float) and "metavar" not in extra:
        metavar = {"s": "SECONDS", "days": "DAYS", "MB": "MB", "frames": "FRAMES", "steps": "STEPS"}
        arguments["metavar"] = metavar.get(found.setting.unit, "N" if found.kind is int else "X")
    arguments["dest"] = extra.pop("dest", name)
    action = parser.add_argument(found.option, **{**arguments, **extra})
    action.setting = (config.__name__, name)  # type: ignore[attr-defined]  # read by keytween.settings.table
    return action


def check_options(args: argparse.Namespace, config: type, names: tuple[str, ...], profile: Profile | None = None):
    """Check the given values (not None) of config's fields `names` on args against their bounds; InputError."""
    for name in names:
        value = getattr(args, name, None)
        if value is not None:
            found = spec(config, name, profile)
            setattr(args, name, found.check(value, found.option))
