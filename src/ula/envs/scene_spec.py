"""User scenes without code: an MJCF file of objects and a small spec file make a Panda task environment.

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

import hashlib
import itertools
import json
import math
import os
import re
import tempfile
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from ula.envs import robot
from ula.envs.base import PandaTaskEnv
from ula.errors import EnvironmentSpecError

ID_PREFIX = "ula/Scene-"
SPEC_FILES = ("scene.toml", "scene.json")
FIELDS = ("name", "objects", "latent_dim", "gripper", "state", "entropy", "error", "contact_sites", "placement",
          "initial", "goals", "starts", "coverage")
REQUIRED = ("name", "objects", "state", "entropy", "error", "contact_sites", "goals", "coverage")
AXES = {"x": 0, "y": 1, "z": 2}
FREE_KEYS = ("x", "y", "yaw")
_FREE, _HINGE, _SLIDE = (int(t) for t in (mujoco.mjtJoint.mjJNT_FREE, mujoco.mjtJoint.mjJNT_HINGE,
                                            mujoco.mjtJoint.mjJNT_SLIDE))
_NAME = re.compile(r"^[A-Za-z0-9_]+$")

_SCENE = """<mujoco model="scene-{name}">
  <include file="{panda}"/>
  <compiler meshdir="{dir}" texturedir="{dir}"/>
  <option timestep="0.002"/>
  <visual>
    <global offwidth="960" offheight="720"/>
    <quality shadowsize="0"/>
  </visual>
  <asset>
    <texture name="ula_grid" type="2d" builtin="checker" rgb1="0.35 0.3 0.25" rgb2="0.4 0.35 0.3" width="256"
             height="256"/>
    <material name="ula_table" texture="ula_grid" texrepeat="6 6"/>
  </asset>
  <worldbody>
    <light pos="0.5 0 2" dir="0 0 -1" directional="true"/>
    <camera name="overview" pos="1.6 -1.1 1.1" xyaxes="0.57 0.82 0 -0.35 0.25 0.9"/>
    <geom name="table" type="box" size="0.8 0.8 0.02" pos="0.4 0 -0.02" material="ula_table"/>
    <geom name="floor" type="plane" size="3 3 0.1" pos="0 0 -1" rgba="0.3 0.3 0.3 1"/>
  </worldbody>
  <include file="{objects}"/>
</mujoco>
"""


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
    contact_sites: tuple[str, ...]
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
def _fail(file: Path, field: str, why: str) -> EnvironmentSpecError:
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
        raise _fail(file, unknown[0], f"unknown field; known fields: {', '.join(FIELDS)}")
    for key in REQUIRED:
        if key not in raw:
            raise _fail(file, key, "missing (required)")
    return raw


def _str(file: Path, field: str, v: Any) -> str:
    if not isinstance(v, str) or not v:
        raise _fail(file, field, f"must be a non-empty string, got {v!r}")
    return v


def _num(file: Path, field: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _fail(file, field, f"must be a finite number, got {v!r}")
    return float(v)


def _range(file: Path, field: str, v: Any) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) != 2:
        raise _fail(file, field, f"must be a range [low, high], got {v!r}")
    lo, hi = _num(file, field, v[0]), _num(file, field, v[1])
    if lo > hi:
        raise _fail(file, field, f"low {lo} is above high {hi}")
    return lo, hi


def _names(file: Path, field: str, v: Any) -> tuple[str, ...]:
    if not isinstance(v, list) or not v:
        raise _fail(file, field, f"must be a non-empty list of names, got {v!r}")
    return tuple(_str(file, f"{field}[{i}]", x) for i, x in enumerate(v))


def _state(file: Path, v: Any) -> tuple[StateEntry, ...]:
    if not isinstance(v, list) or not v:
        raise _fail(file, "state", "must be a non-empty list of entries such as {name = 'angle', joint = 'hinge'}")
    out = []
    for i, e in enumerate(v):
        f = f"state[{i}]"
        if not isinstance(e, dict):
            raise _fail(file, f, f"must be a table with 'name' and one of 'joint', 'site', 'body', got {e!r}")
        kinds = [k for k in ("joint", "site", "body") if k in e]
        extra = sorted(set(e) - {"name", "joint", "site", "body", "axis"})
        if extra:
            raise _fail(file, f"{f}.{extra[0]}", "unknown key; known: name, joint, site, body, axis")
        if len(kinds) != 1:
            raise _fail(file, f, "needs exactly one of 'joint', 'site', 'body'")
        kind = kinds[0]
        name = _str(file, f"{f}.name", e.get("name"))
        axis = e.get("axis")
        allowed = () if kind == "joint" else ("x", "y", "z") if kind == "site" else ("x", "y", "z", "yaw")
        if kind == "joint" and axis is not None:
            raise _fail(file, f"{f}.axis", "a joint entry takes no axis (it is the joint's position)")
        if kind != "joint" and axis not in allowed:
            raise _fail(file, f"{f}.axis", f"must be one of {', '.join(allowed)}, got {axis!r}")
        out.append(StateEntry(name, kind, _str(file, f"{f}.{kind}", e[kind]), axis))
    names = [e.name for e in out]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup:
        raise _fail(file, "state", f"name '{dup}' appears twice")
    return tuple(out)


def _run(file: Path, field: str, v: Any, names: list[str]) -> tuple[str, ...]:
    run = _names(file, field, v)
    for n in run:
        if n not in names:
            raise _fail(file, field, f"'{n}' is not a state name; state names: {', '.join(names)}")
    idx = [names.index(n) for n in run]
    if idx != list(range(idx[0], idx[0] + len(idx))):
        raise _fail(file, field, "must be consecutive state entries, in state order")
    return run


def _coverage(file: Path, v: Any) -> tuple[float, ...]:
    if not isinstance(v, dict):
        raise _fail(file, "coverage", "must be a table: {edges = [...]} or {low = ..., high = ..., bins = ...}")
    if "edges" in v:
        edges = v["edges"]
        if not isinstance(edges, list) or len(edges) < 2:
            raise _fail(file, "coverage.edges", "must list at least two bin edges")
        out = [_num(file, "coverage.edges", x) for x in edges]
    else:
        for k in ("low", "high", "bins"):
            if k not in v:
                raise _fail(file, f"coverage.{k}", "missing (or give coverage.edges)")
        bins = v["bins"]
        if isinstance(bins, bool) or not isinstance(bins, int) or bins < 1:
            raise _fail(file, "coverage.bins", f"must be a positive integer, got {bins!r}")
        out = np.linspace(_num(file, "coverage.low", v["low"]), _num(file, "coverage.high", v["high"]),
                          bins + 1).tolist()
    if not all(b > a for a, b in itertools.pairwise(out)):
        raise _fail(file, "coverage", "bin edges must increase")
    return tuple(out)


def _parse(file: Path, raw: dict[str, Any]) -> dict[str, Any]:
    """Check the types and cross-references of the fields that need no model."""
    name = _str(file, "name", raw["name"])
    if not _NAME.match(name):
        raise _fail(file, "name", f"use letters, digits and '_' only, got {name!r}")
    objects = (file.parent / _str(file, "objects", raw["objects"])).resolve()
    if not objects.is_file():
        raise _fail(file, "objects", f"no MJCF file at {objects}")
    latent_dim = raw.get("latent_dim", 1)
    if latent_dim not in (1, 2) or isinstance(latent_dim, bool):
        raise _fail(file, "latent_dim", f"must be 1 or 2 (a joystick), got {latent_dim!r}")
    gripper = raw.get("gripper", "closed")
    if gripper not in ("open", "closed"):
        raise _fail(file, "gripper", f"must be 'open' or 'closed', got {gripper!r}")
    state = _state(file, raw["state"])
    names = [e.name for e in state]
    error = _run(file, "error", raw["error"], names)

    placement, body = {}, None
    if "placement" in raw:
        p = raw["placement"]
        if not isinstance(p, dict):
            raise _fail(file, "placement", "must be a table: {body = ..., x = [lo, hi], y = [...], yaw = [...]}")
        extra = sorted(set(p) - {"body", *FREE_KEYS})
        if extra:
            raise _fail(file, f"placement.{extra[0]}", "unknown key; known: body, x, y, yaw")
        body = _str(file, "placement.body", p.get("body"))
        placement = {k: _range(file, f"placement.{k}", p[k]) for k in FREE_KEYS if k in p}

    initial, prob = {}, 1.0
    if "initial" in raw:
        ini = raw["initial"]
        if not isinstance(ini, dict):
            raise _fail(file, "initial", "must be a table: {random_prob = ..., joints = {name = [lo, hi]}}")
        extra = sorted(set(ini) - {"random_prob", "joints"})
        if extra:
            raise _fail(file, f"initial.{extra[0]}", "unknown key; known: random_prob, joints")
        prob = _num(file, "initial.random_prob", ini.get("random_prob", 1.0))
        if not 0.0 <= prob <= 1.0:
            raise _fail(file, "initial.random_prob", f"must lie in [0, 1], got {prob}")
        joints = ini.get("joints", {})
        if not isinstance(joints, dict):
            raise _fail(file, "initial.joints", "must be a table of joint name = [low, high]")
        for j, r in joints.items():
            f = f"initial.joints.{j}"
            if isinstance(r, dict):  # a free joint: ranges of its x, y, yaw
                bad = sorted(set(r) - set(FREE_KEYS))
                if bad or not r:
                    raise _fail(file, f, "a free joint takes ranges of x, y, yaw only")
                initial[j] = {k: _range(file, f"{f}.{k}", r[k]) for k in FREE_KEYS if k in r}
            else:
                initial[j] = _range(file, f, r)

    goals = raw["goals"]
    if not isinstance(goals, list) or not goals:
        raise _fail(file, "goals", "must be a non-empty list of goal states over the 'error' entries")
    out_goals = []
    for i, g in enumerate(goals):
        if not isinstance(g, list) or len(g) != len(error):
            raise _fail(file, f"goals[{i}]", f"must list {len(error)} number(s) ({', '.join(error)}), got {g!r}")
        out_goals.append(tuple(_num(file, f"goals[{i}]", x) for x in g))

    starts = raw.get("starts", [{}])
    if not isinstance(starts, list) or not starts:
        raise _fail(file, "starts", "must be a non-empty list of tables (joint name = value)")
    out_starts = []
    for i, s in enumerate(starts):
        if not isinstance(s, dict):
            raise _fail(file, f"starts[{i}]", f"must be a table of joint name = value, got {s!r}")
        out_starts.append({k: _num(file, f"starts[{i}].{k}", v) for k, v in s.items()})

    return {
        "path": file, "name": name, "objects": objects, "latent_dim": int(latent_dim), "gripper": gripper,
        "state": state, "entropy": _run(file, "entropy", raw["entropy"], names), "error": error,
        "contact_sites": _names(file, "contact_sites", raw["contact_sites"]), "placement_body": body,
        "placement": placement, "initial_prob": prob, "initial": initial, "goals": tuple(out_goals),
        "starts": tuple(out_starts), "coverage_edges": _coverage(file, raw["coverage"]),
    }


def _scene_xml(file: Path, name: str, objects: Path) -> Path:
    """Write the robot scene around ``objects`` (once per content) and return its path."""
    try:
        root = ET.parse(objects).getroot()
    except ET.ParseError as exc:
        raise _fail(file, "objects", f"{objects} is not valid XML ({exc})") from exc
    if root.tag != "mujoco":
        raise _fail(file, "objects", f"{objects} must have a <mujoco> root element, not <{root.tag}>")
    for c in root.iter("compiler"):
        if c.get("angle", "radian") != "radian":
            raise _fail(file, "objects", "angles are in radians (the Panda model sets <compiler angle='radian'>)")
    text = _SCENE.format(name=name, panda=robot.PANDA_XML, dir=objects.parent, objects=objects)
    digest = hashlib.sha256((text + objects.read_text()).encode()).hexdigest()[:16]
    out = Path(tempfile.gettempdir()) / "ula-scenes" / f"{name}-{digest}" / "scene.xml"
    if not out.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, out)  # atomic: concurrent makers never see half a file
    return out


def _check_model(spec: SceneSpec, model: mujoco.MjModel) -> None:
    """Check every name in the spec against the compiled scene."""
    file = spec.path
    arm = set(robot.JOINT_NAMES) | {"finger_joint1", "finger_joint2"}

    def joint(field: str, j: str, kinds: tuple[int, ...]) -> None:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        if jid < 0 or j in arm:
            known = [model.joint(i).name for i in range(model.njnt) if model.joint(i).name not in arm]
            raise _fail(file, field, f"no object joint '{j}' in {spec.objects.name} (joints: {', '.join(known)})")
        if int(model.jnt_type[jid]) not in kinds:
            what = "a free" if kinds == (_FREE,) else "a hinge or slide"
            raise _fail(file, field, f"joint '{j}' must be {what} joint")

    def named(field: str, kind: mujoco.mjtObj, n: str, what: str) -> int:
        i = mujoco.mj_name2id(model, kind, n)
        if i < 0:
            raise _fail(file, field, f"no {what} '{n}' in {spec.objects.name}")
        return i

    scalar = (_HINGE, _SLIDE)
    for i, e in enumerate(spec.state):
        f = f"state[{i}].{e.kind}"
        if e.kind == "joint":
            joint(f, e.target, scalar)
        else:
            named(f, mujoco.mjtObj.mjOBJ_SITE if e.kind == "site" else mujoco.mjtObj.mjOBJ_BODY, e.target, e.kind)
    for i, s in enumerate(spec.contact_sites):
        named(f"contact_sites[{i}]", mujoco.mjtObj.mjOBJ_SITE, s, "site")
    if spec.placement_body is not None:
        b = named("placement.body", mujoco.mjtObj.mjOBJ_BODY, spec.placement_body, "body")
        if model.body_parentid[b] != 0 or model.body_jntnum[b] != 0:
            raise _fail(file, "placement.body", f"body '{spec.placement_body}' must be a child of the worldbody "
                        "without joints (a static body that the placement moves)")
    for j, r in spec.initial.items():
        joint(f"initial.joints.{j}", j, (_FREE,) if isinstance(r, dict) else scalar)
    options = _option_keys(model, arm)
    for i, s in enumerate(spec.starts):
        for k in s:
            if k not in options:
                raise _fail(file, f"starts[{i}].{k}", f"not a joint option; options: {', '.join(sorted(options))}")


def _option_keys(model: mujoco.MjModel, arm: set[str]) -> set[str]:
    """Reset options that set an object joint: a hinge / slide joint's name, or '<free joint>.x / .y / .yaw'."""
    keys = set()
    for i in range(model.njnt):
        n = model.joint(i).name
        if not n or n in arm:
            continue
        if int(model.jnt_type[i]) == _FREE:
            keys |= {f"{n}.{k}" for k in FREE_KEYS}
        elif int(model.jnt_type[i]) in (_HINGE, _SLIDE):
            keys.add(n)
    return keys


def load_spec(path: str | os.PathLike) -> SceneSpec:
    """Read and validate a scene (directory or spec file); raises :class:`EnvironmentSpecError` naming the field."""
    file = spec_file(path)
    fields = _parse(file, _read(file))
    xml = _scene_xml(file, fields["name"], fields["objects"])
    spec = SceneSpec(**fields, scene_xml=xml)
    try:
        model = mujoco.MjModel.from_xml_path(str(xml))
    except ValueError as exc:
        raise _fail(file, "objects", f"the scene does not compile with {spec.objects.name}: {exc}") from exc
    _check_model(spec, model)
    return spec


def register(path: str | os.PathLike) -> str:
    """Register the scene at ``path`` with Gymnasium (if not yet) and return its id ``ula/Scene-<name>-v0``."""
    import gymnasium as gym

    from ula.envs import EPISODE_STEPS

    spec = load_spec(path)
    if spec.env_id in gym.registry:
        other = gym.registry[spec.env_id].kwargs.get("spec_path")
        if other != str(spec.path):
            raise _fail(spec.path, "name", f"a scene named '{spec.name}' is already registered from {other}; give "
                        "this scene another name")
        return spec.env_id
    gym.register(id=spec.env_id, entry_point="ula.envs.scene_spec:SceneEnv", kwargs={"spec_path": str(spec.path)},
                 max_episode_steps=EPISODE_STEPS)
    return spec.env_id


# ----- the environment -----
class SceneEnv(PandaTaskEnv):
    """A Panda task described by a scene spec (see :func:`load_spec`).

    Reset options: ``placement`` (dict of the spec's placement keys), one per object joint (a hinge / slide
    joint's name -> its position; ``<free joint>.x``, ``.y`` (m), ``.yaw`` (rad)), ``q`` (7 joint positions),
    ``gripper_open`` (bool). Without a joint's option, the spec's ``initial`` range is drawn from with
    probability ``initial.random_prob`` (one draw per episode decides for every joint), and the joint's default
    position in the MJCF file is used otherwise.

    Args:
        spec_path: the scene directory or spec file.
        **kwargs: :class:`PandaTaskEnv` arguments (``gripper`` defaults to the spec's).
    """

    def __init__(self, spec_path: str, **kwargs: Any) -> None:
        self.spec_data = load_spec(spec_path)
        s = self.spec_data
        self.scene_xml = s.scene_xml
        self.object_names = tuple(e.name for e in s.state)
        self.entropy_names = s.entropy
        self.error_names = s.error
        self.contact_sites = s.contact_sites
        self.latent_dim = s.latent_dim
        kwargs.setdefault("gripper", s.gripper)
        super().__init__(**kwargs)
        m = self.model
        self._readers = []
        for e in s.state:
            if e.kind == "joint":
                self._readers.append(("qpos", int(m.joint(e.target).qposadr[0]), None))
            elif e.kind == "site":
                self._readers.append(("site", m.site(e.target).id, AXES[e.axis]))
            else:
                self._readers.append(("body", m.body(e.target).id, None if e.axis == "yaw" else AXES[e.axis]))
        arm = set(robot.JOINT_NAMES) | {"finger_joint1", "finger_joint2"}
        self._option_keys = _option_keys(m, arm)

    def sample_placement(self, rng: np.random.Generator) -> dict[str, float]:
        return {k: float(rng.uniform(*r)) for k, r in self.spec_data.placement.items()}

    def apply_placement(self, placement: dict[str, float]) -> None:
        if self.spec_data.placement_body is None:
            return
        body = self.model.body(self.spec_data.placement_body)
        if "x" in placement:
            body.pos[0] = placement["x"]
        if "y" in placement:
            body.pos[1] = placement["y"]
        if "yaw" in placement:
            half = 0.5 * placement["yaw"]
            body.quat[:] = (np.cos(half), 0.0, 0.0, np.sin(half))

    def reset_objects(self, rng: np.random.Generator, options: dict[str, Any]) -> None:
        s = self.spec_data
        draw = bool(s.initial) and rng.uniform() < s.initial_prob
        for j, r in s.initial.items():
            if isinstance(r, dict):
                values = {k: float(rng.uniform(*rk)) for k, rk in r.items()} if draw else {}
                self._set_free(j, values)
            elif draw:
                self._set_scalar(j, float(rng.uniform(*r)))
        for key, value in options.items():
            if key not in self._option_keys:
                continue
            if "." in key:
                j, k = key.rsplit(".", 1)
                self._set_free(j, {k: float(value)})
            else:
                self._set_scalar(key, float(value))

    def _set_scalar(self, joint: str, value: float) -> None:
        j = self.model.joint(joint)
        if self.model.jnt_limited[j.id]:
            value = float(np.clip(value, *self.model.jnt_range[j.id]))
        self.data.qpos[j.qposadr[0]] = value

    def _set_free(self, joint: str, values: dict[str, float]) -> None:
        j = self.model.joint(joint)
        a = j.qposadr[0]
        if "x" in values:
            self.data.qpos[a] = values["x"]
        if "y" in values:
            self.data.qpos[a + 1] = values["y"]
        if "yaw" in values:  # upright, turned about the vertical
            half = 0.5 * values["yaw"]
            self.data.qpos[a + 3:a + 7] = (np.cos(half), 0.0, 0.0, np.sin(half))
        self.data.qvel[j.dofadr[0]:j.dofadr[0] + 6] = 0.0

    def object_state(self, data: mujoco.MjData | None = None) -> np.ndarray:
        data = self.data if data is None else data
        out = np.empty(len(self._readers))
        for i, (kind, idx, axis) in enumerate(self._readers):
            if kind == "qpos":
                out[i] = data.qpos[idx]
            elif kind == "site":
                out[i] = data.site_xpos[idx, axis]
            elif axis is not None:
                out[i] = data.xpos[idx, axis]
            else:
                mat = data.xmat[idx]
                out[i] = np.arctan2(mat[3], mat[0])  # heading of the body's x axis
        return out

    def goals(self) -> list[np.ndarray]:
        return [np.array(g) for g in self.spec_data.goals]

    def coverage_edges(self) -> np.ndarray:
        return np.array(self.spec_data.coverage_edges)

    def start_options(self) -> list[dict[str, Any]]:
        return [dict(s) for s in self.spec_data.starts]
