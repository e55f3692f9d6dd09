"""User scenes as environments: the generated robot scene, model checks, registration and :class:`SceneEnv`.

The spec format itself is read and validated in :mod:`ula.envs.scene_spec`.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from ula.envs import registry, robot
from ula.envs.base import EPISODE_STEPS, PandaTaskEnv
from ula.envs.scene_spec import AXES, FREE_KEYS, SceneSpec, read_fields, spec_error, spec_file
from ula.files import write_text_atomic

_FREE, _HINGE, _SLIDE = (int(t) for t in (mujoco.mjtJoint.mjJNT_FREE, mujoco.mjtJoint.mjJNT_HINGE,
                                            mujoco.mjtJoint.mjJNT_SLIDE))

_SCENE = """<mujoco model="scene-{name}">
  <include file="{panda}"/>
  <compiler meshdir="{dir}" texturedir="{dir}"/>
  <option timestep="0.004"/>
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
    <geom name="table" class="surface" type="box" size="0.8 0.8 0.02" pos="0.4 0 -0.02" material="ula_table"/>
    <geom name="floor" class="surface" type="plane" size="3 3 0.1" pos="0 0 -1" rgba="0.3 0.3 0.3 1"/>
  </worldbody>
  <include file="{objects}"/>
</mujoco>
"""


def _scene_xml(file: Path, name: str, objects: Path) -> Path:
    """Write the robot scene around ``objects`` (once per content) and return its path."""
    try:
        root = ET.parse(objects).getroot()
    except ET.ParseError as exc:
        raise spec_error(file, "objects", f"{objects} is not valid XML ({exc})") from exc
    if root.tag != "mujoco":
        raise spec_error(file, "objects", f"{objects} must have a <mujoco> root element, not <{root.tag}>")
    for c in root.iter("compiler"):
        if c.get("angle", "radian") != "radian":
            raise spec_error(file, "objects", "angles are in radians (the Panda model sets <compiler angle='radian'>)")
    text = _SCENE.format(name=name, panda=robot.PANDA_XML, dir=objects.parent, objects=objects)
    digest = hashlib.sha256((text + objects.read_text()).encode()).hexdigest()[:16]
    out = Path(tempfile.gettempdir()) / "ula-scenes" / f"{name}-{digest}" / "scene.xml"
    if not out.exists():
        write_text_atomic(out, text)  # concurrent makers never see half a file
    return out


def _check_model(spec: SceneSpec, model: mujoco.MjModel) -> None:
    """Check every name in the spec against the compiled scene."""
    file = spec.path
    arm = set(robot.JOINT_NAMES) | {"finger_joint1", "finger_joint2"}

    def joint(field: str, j: str, kinds: tuple[int, ...]) -> None:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        if jid < 0 or j in arm:
            known = [model.joint(i).name for i in range(model.njnt) if model.joint(i).name not in arm]
            raise spec_error(file, field, f"no object joint '{j}' in {spec.objects.name} (joints: {', '.join(known)})")
        if int(model.jnt_type[jid]) not in kinds:
            what = "a free" if kinds == (_FREE,) else "a hinge or slide"
            raise spec_error(file, field, f"joint '{j}' must be {what} joint")

    def named(field: str, kind: mujoco.mjtObj, n: str, what: str) -> int:
        i = mujoco.mj_name2id(model, kind, n)
        if i < 0:
            raise spec_error(file, field, f"no {what} '{n}' in {spec.objects.name}")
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
            raise spec_error(file, "placement.body", f"body '{spec.placement_body}' must be a child of the worldbody "
                        "without joints (a static body that the placement moves)")
    for j, r in spec.initial.items():
        joint(f"initial.joints.{j}", j, (_FREE,) if isinstance(r, dict) else scalar)
    options = _option_keys(model, arm)
    for i, s in enumerate(spec.starts):
        for k in s:
            if k not in options:
                raise spec_error(file, f"starts[{i}].{k}", f"not a joint option; options: {', '.join(sorted(options))}")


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
    fields = read_fields(file)
    xml = _scene_xml(file, fields["name"], fields["objects"])
    spec = SceneSpec(**fields, scene_xml=xml)
    try:
        model = mujoco.MjModel.from_xml_path(str(xml))
    except ValueError as exc:
        raise spec_error(file, "objects", f"the scene does not compile with {spec.objects.name}: {exc}") from exc
    _check_model(spec, model)
    return spec


def register(path: str | os.PathLike) -> str:
    """Register the scene at ``path`` with Gymnasium (if not yet) and return its id ``ula/Scene-<name>-v0``."""
    import gymnasium as gym

    spec = load_spec(path)
    if spec.env_id in gym.registry:
        other = gym.registry[spec.env_id].kwargs.get("spec_path")
        if other != str(spec.path):
            raise spec_error(spec.path, "name", f"a scene named '{spec.name}' is already registered from {other}; give "
                        "this scene another name")
        return spec.env_id
    gym.register(id=spec.env_id, entry_point="ula.envs.scene_env:SceneEnv", kwargs={"spec_path": str(spec.path)},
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
        self.task = registry.scene_task(vars(s))  # the spec just read, not read again
        self.placement_range = dict(s.placement)
        self.placement_body = s.placement_body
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

    def reset_number_keys(self) -> set[str]:
        """Every object joint's option (a hinge or slide joint's name, ``<free joint>.x / .y / .yaw``)."""
        return super().reset_number_keys() | self._option_keys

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
