"""Typed settings: frozen dataclasses whose fields pydantic validates, with errors that name the field.

Every config of a run (``PretrainConfig``, ``HumanConfig``, ...) is declared with :func:`settings`. A field's type
says what it accepts, ranges included (``Annotated[int, Field(ge=1)]``), so a value is checked once, where the
config is made, whether it comes from Python, a preset file or ``dataclasses.replace``; rules that tie several
fields together stay in ``__post_init__``. Floats must be finite. A failure raises :class:`ConfigError` with the
dotted name of each wrong field.

Preset files are read with :func:`parse`, strictly: a JSON 3.0 is not an integer, "3" is not a number, and a
field the config does not have is an error that lists the ones it does.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from typing import Annotated, Any, TypeVar

import pydantic
from pydantic import ConfigDict, Field, TypeAdapter

from ula.errors import ConfigError

T = TypeVar("T")

MAX_COUNT = 10**9
"""Bound of every count and size: beyond it a value is a typo, and would only exhaust memory or time."""
Positive = Annotated[int, Field(ge=1, le=MAX_COUNT)]
"""An integer in [1, :data:`MAX_COUNT`] (a count, a size)."""
MAX_PLACEMENTS = 10_000
"""Most evaluation placements (each one some seconds of simulation per start and goal)."""


def at_most(high: int) -> Any:
    """A count in [1, ``high``], for counts whose cost grows with them (placements, pairs, buffer rows)."""
    return Annotated[int, Field(ge=1, le=high)]

NonNegative = Annotated[int, Field(ge=0)]
"""An integer >= 0 (a seed, a step)."""
PositiveFloat = Annotated[float, Field(gt=0)]
"""A finite float > 0."""
NonNegativeFloat = Annotated[float, Field(ge=0)]
"""A finite float >= 0."""
MAX_SEED = 2**31 - 1
"""Largest seed (numpy takes up to 2^32 - 1; stages add offsets to a run's seed): settings and flags alike."""
Seed = Annotated[int, Field(ge=0, le=MAX_SEED)]
"""A random seed, 0 .. :data:`MAX_SEED`."""

_CONFIG = ConfigDict(extra="forbid", allow_inf_nan=False)


def plain(value: Any) -> Any:
    """The JSON form of a config value (``dataclasses.asdict`` of a config, a dict of them): paths as strings,
    tuples as lists, as a config file written and read back holds them."""
    return json.loads(json.dumps(value, default=str))


def settings(cls: type[T]) -> type[T]:
    """Make ``cls`` a frozen, validated dataclass of settings (see the module docstring)."""
    made = pydantic.dataclasses.dataclass(frozen=True, config=_CONFIG)(cls)
    init = made.__init__

    @functools.wraps(init)
    def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
        try:
            init(self, *args, **kwargs)
        except pydantic.ValidationError as exc:
            raise ConfigError(message(exc, cls.__name__, made)) from None

    made.__init__ = __init__  # type: ignore[method-assign]
    return made


def parse(cls: type[T], base: T, changes: dict[str, Any], what: str = "preset") -> T:
    """``base`` with the (nested) field values of ``changes`` applied, validated strictly as JSON values are."""
    if not isinstance(changes, dict):
        raise ConfigError(f"{what} must be an object of fields, got {changes!r}")
    merged = _merge(dataclasses.asdict(base), changes)  # type: ignore[call-overload]
    try:
        return TypeAdapter(cls).validate_json(json.dumps(merged), strict=True)
    except pydantic.ValidationError as exc:
        raise ConfigError(message(exc, what, cls)) from None


def _merge(base: dict[str, Any], changes: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in changes.items():
        out[key] = _merge(out[key], value) if isinstance(out.get(key), dict) and isinstance(value, dict) else value
    return out


def message(exc: pydantic.ValidationError, what: str, cls: type) -> str:
    """One line for a validation failure: each wrong field by its dotted name (under ``what``, unless it is
    "preset"), with what it must be."""
    parts = []
    for error in exc.errors(include_url=False):
        loc = ".".join(str(x) for x in ((what,) if what != "preset" else ()) + tuple(error["loc"]))
        if error["type"] in ("unexpected_keyword_argument", "extra_forbidden"):
            known = _fields_at(cls, error["loc"][:-1])
            parts.append(f"unknown config field '{loc}'" + (f"; known: {', '.join(known)}" if known else ""))
        else:
            text = error["msg"][0].lower() + error["msg"][1:]
            parts.append(f"{loc}: {text}" + ("" if error["type"].startswith("missing") else f", got {error['input']!r}"))
    return "; ".join(parts)


def _fields_at(cls: Any, loc: tuple[Any, ...]) -> list[str]:
    """Names of the fields of the (nested) settings class at ``loc``."""
    for key in loc:
        fields = getattr(cls, "__pydantic_fields__", {})
        if key not in fields:
            return []
        cls = fields[key].annotation
    return sorted(getattr(cls, "__pydantic_fields__", {}))
