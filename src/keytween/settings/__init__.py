"""One definition of every setting: each config is a frozen dataclass whose fields carry a `Setting` (help text,
one bound, choices) beside their type and default. The command line's options (keytween.settings.options), the
studio's request fields (`Spec.pydantic_field`), the checks of configs read from disk (`check_values`) and
docs/settings.md (keytween.settings.table) are all read from it; a `Profile` (the studio's) tightens some bounds
of the same fields by name.

Importing this needs neither torch nor pydantic.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import operator
import types
import typing
from dataclasses import dataclass, field
from typing import Any

from keytween.errors import InputError
from keytween.limits import MAX_FPS, MAX_FRAMES, MAX_SEED, MAX_TEXT_CHARS, MIN_FPS

SETTING = "keytween.setting"  # the key of a field's Setting in its dataclass metadata


@dataclass(frozen=True)
class Setting:
    """What a field means and may hold: help text, one bound ([low, high]; low_open: (low, high]; high_open:
    [low, high)), the names it may take (choices), the most characters or items (max_length), the command-line
    option when it is not --the-field-name (option), a unit, what a default of None means (absent), and what
    +inf means where a float field takes it (unbounded)."""

    help: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None
    max_length: int | None = None
    option: str | None = None
    unit: str = ""
    absent: str = ""  # what a default of None means ("the keyframe file's length")
    unbounded: str = ""  # what +inf means where it is accepted ("none": no limit), beside the bound

    def pydantic_bounds(self) -> dict[str, Any]:
        """The bound as pydantic's Field arguments (ge, gt, le, lt, max_length)."""
        bounds: dict[str, Any] = {}
        if self.low is not None:
            bounds["gt" if self.low_open else "ge"] = self.low
        if self.high is not None:
            bounds["lt" if self.high_open else "le"] = self.high
        if self.max_length is not None:
            bounds["max_length"] = self.max_length
        return bounds

    def capped(self, high: float) -> Setting:
        """The same setting with a tighter upper bound (a profile's)."""
        if self.high is not None and high > self.high:
            raise ValueError(f"a profile may only tighten a bound: {high} is above {self.high}")
        return dataclasses.replace(self, high=high, high_open=False)


# Quantities that several configs share, defined once.
# Frame rates from MIN_FPS to MAX_FPS (keytween.limits): a BVH Frame Time of 1e-320 s would be 10^320 fps.
FPS = Setting("frames per second", low=MIN_FPS, high=MAX_FPS, unit="fps")
FRAMES = Setting("frames of a motion", low=2, high=MAX_FRAMES, unit="frames")
SEED = Setting("seed of every random choice", low=0, high=MAX_SEED)
# A prompt's characters: keytween.limits.MAX_TEXT_CHARS, the cap every text that enters has.
TEXT = Setting("what the character does", max_length=MAX_TEXT_CHARS)


def setting(default: Any = dataclasses.MISSING, about: Setting | str = "", **bounds: Any) -> Any:
    """A dataclass field with its default and its Setting (given, or made of help text `about` and `bounds`:
    Setting's other fields; given with `bounds`, those replace the given Setting's)."""
    described = Setting(about, **bounds) if isinstance(about, str) else dataclasses.replace(about, **bounds)
    return field(default=default, metadata={SETTING: described})


@dataclass(frozen=True)
class Spec:
    """One field of a config as the schema states it: name, type (kind: int, float, str, bool, tuple or another
    class; item: a tuple's item type; optional: None allowed), default and Setting."""

    config: type
    name: str
    kind: type
    item: type | None
    optional: bool
    default: Any
    setting: Setting

    @property
    def option(self) -> str:
        """The command-line option of the field."""
        return self.setting.option or "--" + self.name.replace("_", "-")

    @property
    def help(self) -> str:
        """The help text."""
        return self.setting.help

    def bounds(self, compact: bool = False) -> str:
        """The bound in words ("at least 1 and at most 1000", compact: "1 to 1,000 steps", with the unit; "above
        0", "at most 1000 characters"), or ""."""
        s = self.setting
        if s.choices:
            return "one of " + ", ".join(s.choices)
        bound = _range(s.low, s.high, s.low_open, s.high_open, compact)
        if compact and bound and s.unit:
            bound += f" {s.unit}"
        if s.unbounded:
            bound += f", or inf ({s.unbounded})"
        if s.max_length is not None:
            most = f"at most {s.max_length:,} {'characters' if self.kind is str else 'items'}"
            return f"{most}, each {bound}" if bound else most
        return bound

    def check(self, value: Any, what: str | None = None) -> Any:
        """value as the field holds it (an int as an int, a float as a finite float, a list as a tuple), or an
        InputError in one line naming `what` (default: the field's name) and the bound."""
        what = what or self.name
        if value is None:
            if self.optional:
                return None
            raise InputError(f"{what} must be given")
        if self.kind is tuple:
            if not isinstance(value, list | tuple):
                raise InputError(f"{what} must be a list, got {_shown(value)}")
            if self.setting.max_length is not None and len(value) > self.setting.max_length:
                raise InputError(f"{what} may hold at most {self.setting.max_length} items, got {len(value)}")
            return tuple(self._scalar(item, self.item, f"{what}[{i}]") for i, item in enumerate(value))
        return self._scalar(value, self.kind, what)

    def _scalar(self, value: Any, kind: type | None, what: str) -> Any:
        s = self.setting
        if kind is int:
            if isinstance(value, bool):
                raise InputError(f"{what} must be a whole number, got {value!r}")
            try:
                number: Any = operator.index(value)
            except TypeError:
                raise InputError(f"{what} must be a whole number, got {_shown(value)}") from None
        elif kind is float:
            if s.unbounded and isinstance(value, numbers.Real) and not isinstance(value, bool) and value == math.inf:
                return math.inf
            if not isinstance(value, numbers.Real) or isinstance(value, bool) or not math.isfinite(float(value)):
                raise InputError(f"{what} must be a finite number, got {_shown(value)}")
            number = float(value)
        elif kind is bool:
            if not isinstance(value, bool):
                raise InputError(f"{what} must be true or false, got {_shown(value)}")
            return value
        elif kind is str:
            if not isinstance(value, str):
                raise InputError(f"{what} must be text, got {_shown(value)}")
            if s.max_length is not None and len(value) > s.max_length:
                raise InputError(f"{what} may be at most {s.max_length:,} characters, got {len(value):,}")
            if s.choices and value not in s.choices:
                raise InputError(f"{what} must be one of {', '.join(s.choices)}, got {_shown(value)}")
            return value
        else:
            if s.choices and str(value) not in s.choices:
                raise InputError(f"{what} must be one of {', '.join(s.choices)}, got {_shown(value)}")
            return value
        low_fails = s.low is not None and (number <= s.low if s.low_open else number < s.low)
        high_fails = s.high is not None and (number >= s.high if s.high_open else number > s.high)
        if low_fails or high_fails:
            shown = str(number) if kind is int else f"{number:g}"
            raise InputError(f"{what} must be {self.bounds()}, got {shown}")
        return number

    def pydantic_bounds(self) -> dict[str, Any]:
        """The bound as pydantic's Field arguments (ge, gt, le, lt, max_length)."""
        return self.setting.pydantic_bounds()

    def pydantic_field(self, default: Any = dataclasses.MISSING, **extra: Any) -> Any:
        """A pydantic Field of this setting for a request model: its default (or `default`), bound and help."""
        from pydantic import Field

        value = self.default if default is dataclasses.MISSING else default
        value = list(value) if isinstance(value, tuple) else value
        return Field(value, description=self.help, **self.pydantic_bounds(), **extra)


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _range(
    low: float | None, high: float | None, low_open: bool = False, high_open: bool = False, compact: bool = False
) -> str:
    """A bound in the words keytween.limits' checks use ("at least 1 and at most 1000", "above 0"), or compact for
    help and docs ("1 to 1,000")."""

    def show(bound: float) -> str:
        if isinstance(bound, int):
            return f"{bound:,}" if compact else str(bound)
        return f"{bound:g}"

    if compact and low is not None and high is not None and not (low_open or high_open):
        return f"{show(low)} to {show(high)}"

    parts = [] if low is None else [f"{'above' if low_open else 'at least'} {show(low)}"]
    return " and ".join(parts + ([] if high is None else [f"{'below' if high_open else 'at most'} {show(high)}"]))


def _kind(annotation: Any) -> tuple[type, type | None, bool]:
    """(kind, item, optional) of a field's type hint."""
    optional = False
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        arguments = [a for a in typing.get_args(annotation) if a is not type(None)]
        optional = len(arguments) < len(typing.get_args(annotation))
        annotation = arguments[0]
        origin = typing.get_origin(annotation)
    if origin is tuple:
        return tuple, typing.get_args(annotation)[0], optional
    return annotation, None, optional


def specs(config: type) -> dict[str, Spec]:
    """The fields of a config class that carry a Setting, by name, in their order."""
    cached = _SPECS.get(config)
    if cached is None:
        hints = typing.get_type_hints(config)
        cached = {}
        for item in dataclasses.fields(config):
            if SETTING not in item.metadata:
                continue
            kind, element, optional = _kind(hints[item.name])
            default = item.default if item.default is not dataclasses.MISSING else None
            cached[item.name] = Spec(config, item.name, kind, element, optional, default, item.metadata[SETTING])
        _SPECS[config] = cached
    return cached


_SPECS: dict[type, dict[str, Spec]] = {}


def spec(config: type, name: str, profile: Profile | None = None) -> Spec:
    """One field's Spec, with a profile's tighter bound where it has one."""
    found = specs(config)[name]
    cap = None if profile is None else profile.caps.get((config.__name__, name))
    return found if cap is None else dataclasses.replace(found, setting=found.setting.capped(cap))


def check_fields(instance: Any, kind: str | None = None) -> None:
    """Check every field of a config instance that carries a Setting against it, storing what the field holds
    (ints as ints, floats as floats, lists as tuples); errors name the setting (and `kind`: "model settings")."""
    for name, found in specs(type(instance)).items():
        what = name.replace("_", " ") if kind is None else f"{kind} setting {name}"
        object.__setattr__(instance, name, found.check(getattr(instance, name), what))


@dataclass(frozen=True)
class Profile:
    """Tighter upper bounds on some fields (by config class name and field), for one place that serves them."""

    name: str
    caps: dict[tuple[str, str], float]
    about: str = ""

    def spec(self, config: type, name: str) -> Spec:
        """The field's Spec under this profile."""
        return spec(config, name, self)
