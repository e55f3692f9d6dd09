"""The spec format of user scenes: reading and validating ``scene.toml`` / ``scene.json`` (see ``scene_env``).

User scenes without code: an MJCF file of objects and a small spec file make a Panda task environment.

A scene directory holds ``scene.toml`` (or ``scene.json``, same fields) and the MJCF file it names. The spec
says which joints, sites and bodies form s_O, which entries the entropy term and the state error use, the
contact sites of the distance term, p(M) (one static body's x / y / yaw ranges), the initial object state,
the goals, the evaluation starts, the latent size and the coverage bins. The full format is in
docs/environments.md ("User scenes"); ``examples/scenes/door`` is a worked example.

Reading a spec is three checks, each failure one :class:`EnvironmentSpecError` that names the file and the field:
the fields' types, ranges, required and unknown keys (pydantic models, strict: ``true`` is not a number, "1" is
not 1); the references among them that no type can say (state names, consecutive entries, goal sizes); and, in
:func:`load_spec`, the names against the compiled objects file.

``ula.envs.make(path)`` and ``ula.envs.env_id(path)`` accept the directory or the spec file: the scene is
registered on first use as ``ula/Scene-<name>-v0`` with the same time limit as the built-in tasks. The robot
scene (the Panda, a table whose top is z = 0, a light and the ``overview`` camera) is generated around the
objects file and written once per content into the system's temporary directory.
"""

from __future__ import annotations

import itertools
import json
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import pydantic
from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, StringConstraints, TypeAdapter

from ula.errors import EnvironmentSpecError

ID_PREFIX = "ula/Scene-"
SPEC_FILES = ("scene.toml", "scene.json")
AXES = {"x": 0, "y": 1, "z": 2}
FREE_KEYS = ("x", "y", "yaw")


@dataclass(frozen=True)
class StateEntry:
    """One scalar of s_O: a hinge / slide joint's position, or a site's / body's x, y, z (m) or yaw (rad)."""

    name: str
    kind: str  # "joint", "site" or "body"
    target: str
    axis: str | None = None


@dataclass(frozen=True)
class SceneSpec:
    """A validated scene spec (see docs/environments.md, "User scenes")."""

    path: Path
    name: str
    objects: Path
    latent_dim: int
    gripper: str
    state: tuple[StateEntry, ...]
    entropy: tuple[str, ...]
    error: tuple[str, ...]
    unit: str
    contact_sites: tuple[str, ...]
    reach_weight: float
    placement_body: str | None
    placement: dict[str, tuple[float, float]]
    initial_prob: float
    initial: dict[str, Any]  # joint -> (lo, hi), or free joint -> {x / y / yaw: (lo, hi)}
    goals: tuple[tuple[float, ...], ...]
    starts: tuple[dict[str, float], ...]
    coverage_edges: tuple[float, ...]
    scene_xml: Path

    @property
    def env_id(self) -> str:
        return f"{ID_PREFIX}{self.name}-v0"


# ----- reading and checking -----
def spec_error(file: Path, field: str, why: str) -> EnvironmentSpecError:
    return EnvironmentSpecError(f"scene spec {file}: field '{field}': {why}")


def spec_file(path: str | os.PathLike) -> Path:
    """The spec file of a scene directory (``scene.toml`` or ``scene.json``) or the file itself."""
    p = Path(path).expanduser()
    if p.is_dir():
        for n in SPEC_FILES:
            if (p / n).is_file():
                return (p / n).resolve()
        raise EnvironmentSpecError(f"scene directory {p} has no {' or '.join(SPEC_FILES)}; see docs/environments.md")
    if p.is_file():
        return p.resolve()
    raise EnvironmentSpecError(f"no scene directory or spec file at {p}")


def looks_like_scene(name: str) -> bool:
    """Whether an environment name is meant as a scene path (an existing path, a spec file name, or a path)."""
    return Path(name).expanduser().exists() or name.endswith((".toml", ".json")) or os.sep in name


# ----- the fields, as pydantic validates them (types, ranges, required and unknown keys) -----
_STRICT = ConfigDict(extra="forbid", strict=True)
Text = Annotated[str, StringConstraints(min_length=1)]
Number = Annotated[float, Field(allow_inf_nan=False)]


def _ordered(value: tuple[float, float]) -> tuple[float, float]:
    if value[0] > value[1]:
        raise ValueError(f"low {value[0]} is above high {value[1]}")
    return value


Range = Annotated[tuple[Number, Number], AfterValidator(_ordered)]


class _Entry(BaseModel):
    model_config = _STRICT
    name: Text
    joint: Text | None = None
    site: Text | None = None
    body: Text | None = None
    axis: Literal["x", "y", "z", "yaw"] | None = None


class _FreeRanges(BaseModel):
    model_config = _STRICT
    x: Range | None = None
    y: Range | None = None
    yaw: Range | None = None


class _Placement(_FreeRanges):
    body: Text


_RANGE, _FREE = TypeAdapter(Range), TypeAdapter(_FreeRanges)


def _joint_ranges(value: Any) -> tuple[float, float] | _FreeRanges:
    """A hinge / slide joint's [low, high], or a free joint's table of x, y, yaw ranges."""
    try:
        return (_FREE if isinstance(value, dict) else _RANGE).validate_json(json.dumps(value))
    except pydantic.ValidationError as exc:
        error = exc.errors(include_url=False)[0]
        raise ValueError(f"must be [low, high] or a table of x, y, yaw ranges ({error['msg'].lower()})") from None


class _Initial(BaseModel):
    model_config = _STRICT
    random_prob: Annotated[Number, Field(ge=0.0, le=1.0)] = 1.0
    joints: dict[str, Annotated[Any, BeforeValidator(_joint_ranges)]] = {}


class _Coverage(BaseModel):
    model_config = _STRICT
    edges: Annotated[list[Number], Field(min_length=2)] | None = None
    low: Number | None = None
    high: Number | None = None
    bins: Annotated[int, Field(ge=1)] | None = None


class _Spec(BaseModel):
    model_config = _STRICT
    name: Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9_]+$")]
    objects: Text
    latent_dim: Literal[1, 2] = 1
    gripper: Literal["open", "closed"] = "closed"
    state: Annotated[list[_Entry], Field(min_length=1)]
    entropy: Annotated[list[Text], Field(min_length=1)]
    error: Annotated[list[Text], Field(min_length=1)]
    unit: str = ""
    contact_sites: Annotated[list[Text], Field(min_length=1)]
    reach_weight: Annotated[Number, Field(gt=0)] = 1.0
    placement: _Placement | None = None
    initial: _Initial | None = None
    goals: Annotated[list[list[Number]], Field(min_length=1)]
    starts: Annotated[list[dict[str, Number]], Field(min_length=1)] = [{}]
    coverage: _Coverage


FIELDS = tuple(_Spec.model_fields)
REQUIRED = tuple(k for k, f in _Spec.model_fields.items() if f.is_required())


def _where(loc: tuple[Any, ...]) -> str:
    """A pydantic location as the spec's field path: ``state[0].joint``, ``initial.joints.door``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


def _read(file: Path) -> _Spec:
    try:
        raw = json.loads(file.read_text()) if file.suffix == ".json" else tomllib.loads(file.read_text())
    except (json.JSONDecodeError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise EnvironmentSpecError(f"scene spec {file} cannot be parsed ({exc})") from exc
    if not isinstance(raw, dict):
        raise EnvironmentSpecError(f"scene spec {file} must hold a table / object of fields")
    try:
        return _Spec.model_validate_json(json.dumps(raw), strict=True)
    except pydantic.ValidationError as exc:
        error = exc.errors(include_url=False)[0]
        where = _where(error["loc"])
        if error["type"] == "extra_forbidden":
            section = {"state": _Entry, "placement": _Placement, "initial": _Initial, "coverage": _Coverage}
            known = FIELDS if len(error["loc"]) == 1 else tuple(section[error["loc"][0]].model_fields)
            why = f"unknown field; known fields: {', '.join(known)}"
        elif error["type"] == "missing":
            why = "missing (required)"
        else:
            msg = error["msg"].removeprefix("Value error, ")
            why = f"{msg[0].lower()}{msg[1:]}, got {error['input']!r}"
        raise spec_error(file, where, why) from None


# ----- what a type cannot say: names that refer to each other, files, orders -----
def _state(file: Path, entries: list[_Entry]) -> tuple[StateEntry, ...]:
    out = []
    for i, e in enumerate(entries):
        f = f"state[{i}]"
        kinds = [k for k in ("joint", "site", "body") if getattr(e, k) is not None]
        if len(kinds) != 1:
            raise spec_error(file, f, "needs exactly one of 'joint', 'site', 'body'")
        kind = kinds[0]
        allowed = () if kind == "joint" else ("x", "y", "z") if kind == "site" else ("x", "y", "z", "yaw")
        if kind == "joint" and e.axis is not None:
            raise spec_error(file, f"{f}.axis", "a joint entry takes no axis (it is the joint's position)")
        if kind != "joint" and e.axis not in allowed:
            raise spec_error(file, f"{f}.axis", f"must be one of {', '.join(allowed)}, got {e.axis!r}")
        out.append(StateEntry(e.name, kind, getattr(e, kind), e.axis))
    names = [e.name for e in out]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup:
        raise spec_error(file, "state", f"name '{dup}' appears twice")
    return tuple(out)


def _run(file: Path, field: str, run: list[str], names: list[str]) -> tuple[str, ...]:
    for n in run:
        if n not in names:
            raise spec_error(file, field, f"'{n}' is not a state name; state names: {', '.join(names)}")
    idx = [names.index(n) for n in run]
    if idx != list(range(idx[0], idx[0] + len(idx))):
        raise spec_error(file, field, "must be consecutive state entries, in state order")
    return tuple(run)


def _coverage(file: Path, c: _Coverage) -> tuple[float, ...]:
    if c.edges is not None:
        out = list(c.edges)
    else:
        for k in ("low", "high", "bins"):
            if getattr(c, k) is None:
                raise spec_error(file, f"coverage.{k}", "missing (or give coverage.edges)")
        out = np.linspace(c.low, c.high, c.bins + 1).tolist()
    if not all(b > a for a, b in itertools.pairwise(out)):
        raise spec_error(file, "coverage", "bin edges must increase")
    return tuple(out)


def _parse(file: Path, spec: _Spec) -> dict[str, Any]:
    """The fields of a validated spec, with the cross-references checked that need no model."""
    objects = (file.parent / spec.objects).resolve()
    if not objects.is_file():
        raise spec_error(file, "objects", f"no MJCF file at {objects}")
    state = _state(file, spec.state)
    names = [e.name for e in state]
    error = _run(file, "error", spec.error, names)
    placement = {} if spec.placement is None else {
        k: getattr(spec.placement, k) for k in FREE_KEYS if getattr(spec.placement, k) is not None}
    initial: dict[str, Any] = {}
    for j, r in (spec.initial.joints if spec.initial else {}).items():
        if isinstance(r, _FreeRanges):  # a free joint: ranges of its x, y, yaw
            initial[j] = {k: getattr(r, k) for k in FREE_KEYS if getattr(r, k) is not None}
            if not initial[j]:
                raise spec_error(file, f"initial.joints.{j}", "a free joint takes ranges of x, y, yaw")
        else:
            initial[j] = r
    for i, g in enumerate(spec.goals):
        if len(g) != len(error):
            raise spec_error(file, f"goals[{i}]", f"must list {len(error)} number(s) ({', '.join(error)}), got {g!r}")
    return {
        "path": file, "name": spec.name, "objects": objects, "latent_dim": spec.latent_dim, "gripper": spec.gripper,
        "state": state, "entropy": _run(file, "entropy", spec.entropy, names), "error": error, "unit": spec.unit,
        "contact_sites": tuple(spec.contact_sites), "reach_weight": spec.reach_weight,
        "placement_body": spec.placement.body if spec.placement else None, "placement": placement,
        "initial_prob": spec.initial.random_prob if spec.initial else 1.0, "initial": initial,
        "goals": tuple(tuple(g) for g in spec.goals), "starts": tuple(dict(x) for x in spec.starts),
        "coverage_edges": _coverage(file, spec.coverage),
    }


def read_fields(file: Path) -> dict[str, Any]:
    """The validated fields of a spec file (paths resolved); raises :class:`EnvironmentSpecError` naming the field."""
    return _parse(file, _read(file))
