"""The spec format of user scenes: reading and validating ``scene.toml`` / ``scene.json`` (see ``scene_env``).

User scenes without code: an MJCF file of objects and a small spec file make a Panda task environment.

A scene directory holds ``scene.toml`` (or ``scene.json``, same fields) and the MJCF file it names. The spec
says which joints, sites and bodies form s_O, which entries the entropy term and the state error use, the
contact sites of the distance term, p(M) (one static body's x / y / yaw ranges), the initial object state,
the goals, the evaluation starts, the latent size and the coverage bins. The full format is in
docs/environments.md ("User scenes"); ``examples/scenes/door`` is a worked example.

``ula.envs.make(path)`` and ``ula.envs.env_id(path)`` accept the directory or the spec file: the scene is
registered on first use as ``ula/Scene-<name>-v0`` with the same time limit as the built-in tasks. The robot
scene (the Panda, a table whose top is z = 0, a light and the ``overview`` camera) is generated around the
objects file and written once per content into the system's temporary directory.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ula.errors import EnvironmentSpecError

ID_PREFIX = "ula/Scene-"
SPEC_FILES = ("scene.toml", "scene.json")
FIELDS = ("name", "objects", "latent_dim", "gripper", "state", "entropy", "error", "unit", "contact_sites",
          "reach_weight", "placement", "initial", "goals", "starts", "coverage")
REQUIRED = ("name", "objects", "state", "entropy", "error", "contact_sites", "goals", "coverage")
AXES = {"x": 0, "y": 1, "z": 2}
FREE_KEYS = ("x", "y", "yaw")
_NAME = re.compile(r"^[A-Za-z0-9_]+$")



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


def _read(file: Path) -> dict[str, Any]:
    try:
        if file.suffix == ".json":
            raw = json.loads(file.read_text())
        else:
            raw = tomllib.loads(file.read_text())
    except (json.JSONDecodeError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise EnvironmentSpecError(f"scene spec {file} cannot be parsed ({exc})") from exc
    if not isinstance(raw, dict):
        raise EnvironmentSpecError(f"scene spec {file} must hold a table / object of fields")
    unknown = sorted(set(raw) - set(FIELDS))
    if unknown:
        raise spec_error(file, unknown[0], f"unknown field; known fields: {', '.join(FIELDS)}")
    for key in REQUIRED:
        if key not in raw:
            raise spec_error(file, key, "missing (required)")
    return raw


def _str(file: Path, field: str, v: Any) -> str:
    if not isinstance(v, str) or not v:
        raise spec_error(file, field, f"must be a non-empty string, got {v!r}")
    return v


def _num(file: Path, field: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise spec_error(file, field, f"must be a finite number, got {v!r}")
    return float(v)


def _range(file: Path, field: str, v: Any) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) != 2:
        raise spec_error(file, field, f"must be a range [low, high], got {v!r}")
    lo, hi = _num(file, field, v[0]), _num(file, field, v[1])
    if lo > hi:
        raise spec_error(file, field, f"low {lo} is above high {hi}")
    return lo, hi


def _names(file: Path, field: str, v: Any) -> tuple[str, ...]:
    if not isinstance(v, list) or not v:
        raise spec_error(file, field, f"must be a non-empty list of names, got {v!r}")
    return tuple(_str(file, f"{field}[{i}]", x) for i, x in enumerate(v))


def _state(file: Path, v: Any) -> tuple[StateEntry, ...]:
    if not isinstance(v, list) or not v:
        raise spec_error(file, "state", "must be a non-empty list of entries such as {name = 'angle', joint = 'hinge'}")
    out = []
    for i, e in enumerate(v):
        f = f"state[{i}]"
        if not isinstance(e, dict):
            raise spec_error(file, f, f"must be a table with 'name' and one of 'joint', 'site', 'body', got {e!r}")
        kinds = [k for k in ("joint", "site", "body") if k in e]
        extra = sorted(set(e) - {"name", "joint", "site", "body", "axis"})
        if extra:
            raise spec_error(file, f"{f}.{extra[0]}", "unknown key; known: name, joint, site, body, axis")
        if len(kinds) != 1:
            raise spec_error(file, f, "needs exactly one of 'joint', 'site', 'body'")
        kind = kinds[0]
        name = _str(file, f"{f}.name", e.get("name"))
        axis = e.get("axis")
        allowed = () if kind == "joint" else ("x", "y", "z") if kind == "site" else ("x", "y", "z", "yaw")
        if kind == "joint" and axis is not None:
            raise spec_error(file, f"{f}.axis", "a joint entry takes no axis (it is the joint's position)")
        if kind != "joint" and axis not in allowed:
            raise spec_error(file, f"{f}.axis", f"must be one of {', '.join(allowed)}, got {axis!r}")
        out.append(StateEntry(name, kind, _str(file, f"{f}.{kind}", e[kind]), axis))
    names = [e.name for e in out]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup:
        raise spec_error(file, "state", f"name '{dup}' appears twice")
    return tuple(out)


def _run(file: Path, field: str, v: Any, names: list[str]) -> tuple[str, ...]:
    run = _names(file, field, v)
    for n in run:
        if n not in names:
            raise spec_error(file, field, f"'{n}' is not a state name; state names: {', '.join(names)}")
    idx = [names.index(n) for n in run]
    if idx != list(range(idx[0], idx[0] + len(idx))):
        raise spec_error(file, field, "must be consecutive state entries, in state order")
    return run


def _coverage(file: Path, v: Any) -> tuple[float, ...]:
    if not isinstance(v, dict):
        raise spec_error(file, "coverage", "must be a table: {edges = [...]} or {low = ..., high = ..., bins = ...}")
    if "edges" in v:
        edges = v["edges"]
        if not isinstance(edges, list) or len(edges) < 2:
            raise spec_error(file, "coverage.edges", "must list at least two bin edges")
        out = [_num(file, "coverage.edges", x) for x in edges]
    else:
        for k in ("low", "high", "bins"):
            if k not in v:
                raise spec_error(file, f"coverage.{k}", "missing (or give coverage.edges)")
        bins = v["bins"]
        if isinstance(bins, bool) or not isinstance(bins, int) or bins < 1:
            raise spec_error(file, "coverage.bins", f"must be a positive integer, got {bins!r}")
        out = np.linspace(_num(file, "coverage.low", v["low"]), _num(file, "coverage.high", v["high"]),
                          bins + 1).tolist()
    if not all(b > a for a, b in itertools.pairwise(out)):
        raise spec_error(file, "coverage", "bin edges must increase")
    return tuple(out)


def _parse(file: Path, raw: dict[str, Any]) -> dict[str, Any]:
    """Check the types and cross-references of the fields that need no model."""
    name = _str(file, "name", raw["name"])
    if not _NAME.match(name):
        raise spec_error(file, "name", f"use letters, digits and '_' only, got {name!r}")
    objects = (file.parent / _str(file, "objects", raw["objects"])).resolve()
    if not objects.is_file():
        raise spec_error(file, "objects", f"no MJCF file at {objects}")
    latent_dim = raw.get("latent_dim", 1)
    if latent_dim not in (1, 2) or isinstance(latent_dim, bool):
        raise spec_error(file, "latent_dim", f"must be 1 or 2 (a joystick), got {latent_dim!r}")
    reach_weight = _num(file, "reach_weight", raw.get("reach_weight", 1.0))
    if not reach_weight > 0:
        raise spec_error(file, "reach_weight", f"must be > 0, got {reach_weight}")
    gripper = raw.get("gripper", "closed")
    if gripper not in ("open", "closed"):
        raise spec_error(file, "gripper", f"must be 'open' or 'closed', got {gripper!r}")
    state = _state(file, raw["state"])
    names = [e.name for e in state]
    error = _run(file, "error", raw["error"], names)
    unit = raw.get("unit", "")
    if not isinstance(unit, str):
        raise spec_error(file, "unit", f"must be a string (the state error's unit, e.g. 'm' or 'rad'), got {unit!r}")

    placement, body = {}, None
    if "placement" in raw:
        p = raw["placement"]
        if not isinstance(p, dict):
            raise spec_error(file, "placement", "must be a table: {body = ..., x = [lo, hi], y = [...], yaw = [...]}")
        extra = sorted(set(p) - {"body", *FREE_KEYS})
        if extra:
            raise spec_error(file, f"placement.{extra[0]}", "unknown key; known: body, x, y, yaw")
        body = _str(file, "placement.body", p.get("body"))
        placement = {k: _range(file, f"placement.{k}", p[k]) for k in FREE_KEYS if k in p}

    initial, prob = {}, 1.0
    if "initial" in raw:
        ini = raw["initial"]
        if not isinstance(ini, dict):
            raise spec_error(file, "initial", "must be a table: {random_prob = ..., joints = {name = [lo, hi]}}")
        extra = sorted(set(ini) - {"random_prob", "joints"})
        if extra:
            raise spec_error(file, f"initial.{extra[0]}", "unknown key; known: random_prob, joints")
        prob = _num(file, "initial.random_prob", ini.get("random_prob", 1.0))
        if not 0.0 <= prob <= 1.0:
            raise spec_error(file, "initial.random_prob", f"must lie in [0, 1], got {prob}")
        joints = ini.get("joints", {})
        if not isinstance(joints, dict):
            raise spec_error(file, "initial.joints", "must be a table of joint name = [low, high]")
        for j, r in joints.items():
            f = f"initial.joints.{j}"
            if isinstance(r, dict):  # a free joint: ranges of its x, y, yaw
                bad = sorted(set(r) - set(FREE_KEYS))
                if bad or not r:
                    raise spec_error(file, f, "a free joint takes ranges of x, y, yaw only")
                initial[j] = {k: _range(file, f"{f}.{k}", r[k]) for k in FREE_KEYS if k in r}
            else:
                initial[j] = _range(file, f, r)

    goals = raw["goals"]
    if not isinstance(goals, list) or not goals:
        raise spec_error(file, "goals", "must be a non-empty list of goal states over the 'error' entries")
    out_goals = []
    for i, g in enumerate(goals):
        if not isinstance(g, list) or len(g) != len(error):
            raise spec_error(file, f"goals[{i}]", f"must list {len(error)} number(s) ({', '.join(error)}), got {g!r}")
        out_goals.append(tuple(_num(file, f"goals[{i}]", x) for x in g))

    starts = raw.get("starts", [{}])
    if not isinstance(starts, list) or not starts:
        raise spec_error(file, "starts", "must be a non-empty list of tables (joint name = value)")
    out_starts = []
    for i, s in enumerate(starts):
        if not isinstance(s, dict):
            raise spec_error(file, f"starts[{i}]", f"must be a table of joint name = value, got {s!r}")
        out_starts.append({k: _num(file, f"starts[{i}].{k}", v) for k, v in s.items()})

    return {
        "path": file, "name": name, "objects": objects, "latent_dim": int(latent_dim), "gripper": gripper,
        "state": state, "entropy": _run(file, "entropy", raw["entropy"], names), "error": error, "unit": unit,
        "contact_sites": _names(file, "contact_sites", raw["contact_sites"]), "reach_weight": reach_weight,
        "placement_body": body,
        "placement": placement, "initial_prob": prob, "initial": initial, "goals": tuple(out_goals),
        "starts": tuple(out_starts), "coverage_edges": _coverage(file, raw["coverage"]),
    }




def read_fields(file: Path) -> dict[str, Any]:
    """The validated fields of a spec file (paths resolved); raises :class:`EnvironmentSpecError` naming the field."""
    return _parse(file, _read(file))
