"""JsonConfig: the to_dict / from_dict of keytween's frozen dataclass settings, saved as JSON beside every
checkpoint (the model's, the noise schedule's, training's, the evaluator's)."""

from __future__ import annotations

from dataclasses import asdict, fields
from typing import Any, ClassVar, TypeVar

from keytween.errors import InputError
from keytween.settings import check_fields

Config = TypeVar("Config", bound="JsonConfig")


class JsonConfig:
    """A dataclass whose settings round-trip through a plain dict: to_dict() for JSON, from_dict() back,
    refusing what is not an object, keys the class does not have (settings written by other code) and values
    of the wrong type or out of their bound (the fields' Settings, checked by __post_init__).
    KIND names the settings in those errors ("model", "training")."""

    KIND: ClassVar[str] = "config"

    def __post_init__(self) -> None:
        """Every field checked against its Setting (keytween.settings): type and bound, one line naming it."""
        check_fields(self, self.KIND)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict for JSON."""
        return asdict(self)  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls: type[Config], values: dict) -> Config:
        """Inverse of to_dict(); unknown keys are an error."""
        if not isinstance(values, dict):
            raise InputError(f"{cls.KIND} settings must be a JSON object, got {type(values).__name__}")
        unknown = set(values) - {f.name for f in fields(cls)}  # type: ignore[arg-type]
        if unknown:
            raise InputError(f"unknown {cls.KIND} settings {sorted(unknown)}")
        return cls(**cls._values(dict(values)))

    @classmethod
    def _values(cls, values: dict) -> dict:
        """The dict's values as the constructor takes them (JSON has no tuples); the default: as they are."""
        return values
