"""User scenes: the worked example, the spec format (TOML and JSON), free joints, and malformed specs."""

from __future__ import annotations

import json
import re
import shutil
import tomllib
import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from ula import envs
from ula.envs import scene_env, scene_spec
from ula.errors import EnvironmentSpecError

DOOR = Path(__file__).resolve().parents[1] / "examples" / "scenes" / "door"

BLOCK_XML = """<mujoco>
  <worldbody>
    <body name="block" pos="0.5 0 0.025">
      <freejoint name="block"/>
      <geom name="block" type="box" size="0.025 0.025 0.025" mass="0.2" rgba="0.8 0.5 0.2 1"/>
      <site name="block" size="0.01"/>
    </body>
  </worldbody>
</mujoco>
"""

BLOCK_SPEC = {
    "name": "test_block",
    "objects": "block.xml",
    "latent_dim": 2,
    "state": [{"name": "block_x", "body": "block", "axis": "x"}, {"name": "block_y", "body": "block", "axis": "y"},
              {"name": "block_yaw", "body": "block", "axis": "yaw"}],
    "entropy": ["block_x", "block_y"],
    "error": ["block_x", "block_y"],
    "contact_sites": ["block"],
    "initial": {"joints": {"block": {"x": [0.45, 0.55], "y": [-0.1, 0.1], "yaw": [-0.5, 0.5]}}},
    "goals": [[0.6, 0.1], [0.6, -0.1]],
    "starts": [{"block.x": 0.5, "block.y": 0.0}],
    "coverage": {"edges": [0.3, 0.5, 0.7]},
}


@pytest.fixture
def door_copy(tmp_path) -> Path:
    """A copy of the door example whose spec a test may edit."""
    out = tmp_path / "door"
    shutil.copytree(DOOR, out)
    return out


def door_raw() -> dict:
    return tomllib.loads((DOOR / "scene.toml").read_text())


def write_json(directory: Path, raw: dict) -> Path:
    """The spec as ``scene.json`` beside a copy of the door's objects; returns the spec file."""
    directory.mkdir(parents=True, exist_ok=True)
    shutil.copy(DOOR / "door.xml", directory / "door.xml")
    path = directory / "scene.json"
    path.write_text(json.dumps(raw))
    return path


# ----- the worked example -----
def test_door_example_builds_passes_check_env_and_steps_without_warnings():
    assert envs.env_id(str(DOOR)) == "ula/Scene-door-v0"
    assert envs.env_id(DOOR / "scene.toml") == "ula/Scene-door-v0"  # the spec file works as well
    env = envs.make(DOOR)
    base = env.unwrapped
    assert env.spec.id == "ula/Scene-door-v0" and env.spec.max_episode_steps == envs.EPISODE_STEPS
    assert base.layout.names[7:] == ("door_angle", "handle_x", "handle_y", "handle_z")
    assert base.layout.entropy_slice == base.layout.error_slice == (7, 8)
    assert base.latent_dim == 1 and not base.gripper_open
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(base)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    states = [obs]
    for _ in range(12):
        obs, *_ = env.step(rng.uniform(env.action_space.low, env.action_space.high))
        states.append(obs)
    assert base.data.time >= 1.0 and base.data.warning.number.sum() == 0
    # Seeded: a second env replays the same episode.
    other = envs.make(str(DOOR))
    replay = [other.reset(seed=0)[0]]
    rng = np.random.default_rng(0)
    for _ in range(12):
        replay.append(other.step(rng.uniform(env.action_space.low, env.action_space.high))[0])
    np.testing.assert_array_equal(np.array(states), np.array(replay))
    env.close(), other.close()


def test_door_example_goals_starts_placements_and_initial_state():
    env = envs.make(DOOR)
    base = env.unwrapped
    np.testing.assert_allclose(np.array(base.goals()), [[0.4], [0.8], [1.2]])
    np.testing.assert_allclose(base.coverage_edges(), [0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5])
    assert base.start_options() == [{"door": 0.0}, {"door": 0.7}]
    obs, _ = env.reset(seed=0, options={"door": 0.7, "placement": {"x": 0.64, "y": 0.12, "yaw": 0.0}})
    assert obs[7] == pytest.approx(0.7)
    # The handle sits 16 cm from the hinge along the door and 5 cm in front of it: turned by 0.7 rad toward
    # the robot about the hinge at (0.64, 0.12).
    c, s = np.cos(0.7), np.sin(0.7)
    expected = np.array([0.64, 0.12]) + np.array([[c, s], [-s, c]]) @ np.array([-0.05, -0.16])
    np.testing.assert_allclose(obs[8:10], expected, atol=1e-9)
    obs, _ = env.reset(seed=0, options={"door": 9.0})
    assert obs[7] == pytest.approx(1.5)  # clipped to the hinge range
    ranges = base.spec_data.placement
    angles = []
    for seed in range(30):
        obs, _ = env.reset(seed=seed)
        assert all(ranges[k][0] <= v <= ranges[k][1] for k, v in base.placement.items())
        np.testing.assert_allclose(base.model.body("frame").pos[:2], [base.placement["x"], base.placement["y"]])
        angles.append(obs[7])
    angles = np.array(angles)
    assert 0.1 < np.mean(angles == 0.0) < 0.6 and np.ptp(angles) > 1.0  # random_prob = 0.7
    env.close()


def test_json_spec_and_free_joint_objects(tmp_path):
    (tmp_path / "block.xml").write_text(BLOCK_XML)
    (tmp_path / "scene.json").write_text(json.dumps(BLOCK_SPEC))
    env = envs.make(tmp_path)
    base = env.unwrapped
    assert env.spec.id == "ula/Scene-test_block-v0" and base.latent_dim == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(base)
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        assert 0.45 <= obs[7] <= 0.55 and -0.1 <= obs[8] <= 0.1 and -0.5 <= obs[9] <= 0.5
    obs, _ = env.reset(seed=0, options={"block.x": 0.52, "block.y": -0.03, "block.yaw": 0.3})
    np.testing.assert_allclose(obs[7:], [0.52, -0.03, 0.3], atol=1e-9)
    for _ in range(10):
        obs, *_ = env.step(np.zeros(7))
    np.testing.assert_allclose(obs[7:], [0.52, -0.03, 0.3], atol=2e-3)  # it rests on the table
    assert base.data.warning.number.sum() == 0
    env.close()


def test_scene_files_are_written_once_per_content(door_copy):
    a = scene_env.load_spec(DOOR)
    b = scene_env.load_spec(DOOR)
    assert a.scene_xml == b.scene_xml and a.scene_xml.is_file()
    assert mujoco.MjModel.from_xml_path(str(a.scene_xml)).nu == 8  # 7 arm joints + the gripper


def test_a_scene_sets_the_weight_of_its_reach_term(tmp_path):
    from ula.config import load_preset

    assert load_preset("default", str(DOOR), 0).pretrain.reward.distance_weight == 1.0
    raw = door_raw()
    raw["name"] = "door_reach3"
    raw["reach_weight"] = 3
    path = write_json(tmp_path / "scene", raw)
    assert load_preset("default", str(path), 0).pretrain.reward.distance_weight == 3.0


def test_a_second_scene_with_a_taken_name_is_refused(door_copy):
    envs.env_id(DOOR)
    with pytest.raises(EnvironmentSpecError, match="field 'name'.*already registered"):
        envs.env_id(door_copy)


def test_missing_scene_paths_are_clear_errors(tmp_path):
    with pytest.raises(EnvironmentSpecError, match="no scene directory or spec file"):
        envs.env_id(str(tmp_path / "nowhere" / "scene.toml"))
    with pytest.raises(EnvironmentSpecError, match="has no scene.toml or scene.json"):
        envs.env_id(tmp_path)


# ----- malformed specs: the error names the field -----
def _drop(key):
    return lambda r: r.pop(key)


def _set(key, value):
    return lambda r: r.__setitem__(key, value)


MALFORMED = {
    "goals": _drop("goals"),
    "goal": _set("goal", [[0.1]]),
    "name": _set("name", "my door"),
    "objects": _set("objects", "missing.xml"),
    "latent_dim": _set("latent_dim", 3),
    "gripper": _set("gripper", "half"),
    "state[0].joint": lambda r: r["state"][0].__setitem__("joint", "hinge"),
    "state[1].axis": lambda r: r["state"][1].__setitem__("axis", "w"),
    "state[2].site": lambda r: r["state"][2].__setitem__("site", "knob"),
    "entropy": _set("entropy", ["opening"]),
    "error": _set("error", ["door_angle", "handle_y"]),
    "contact_sites[0]": _set("contact_sites", ["knob"]),
    "reach_weight": _set("reach_weight", 0),
    "unit": _set("unit", 3),
    "starts[0].door": _set("starts", [{"door": True}]),  # strict: true is not a number
    "placement.z": lambda r: r["placement"].__setitem__("z", [0.0, 0.1]),
    "goals[1]": _set("goals", [[0.4], [0.8, 0.1]]),
    "starts[0].drawer": _set("starts", [{"drawer": 0.0}]),
    "placement.body": lambda r: r["placement"].__setitem__("body", "door"),
    "placement.x": lambda r: r["placement"].__setitem__("x", [0.7, 0.6]),
    "initial.joints.door": lambda r: r["initial"].__setitem__("joints", {"door": [0.0]}),
    "initial.joints.frame": lambda r: r["initial"].__setitem__("joints", {"frame": [0.0, 1.0]}),
    "initial.random_prob": lambda r: r["initial"].__setitem__("random_prob", 1.5),
    "coverage.bins": lambda r: r["coverage"].__setitem__("bins", 0),
}


@pytest.mark.parametrize("field", sorted(MALFORMED))
def test_malformed_spec_names_the_offending_field(tmp_path, field):
    raw = door_raw()
    MALFORMED[field](raw)
    path = write_json(tmp_path / "scene", raw)
    with pytest.raises(EnvironmentSpecError, match=re.escape(f"field '{field}'")):
        envs.env_id(path)


def test_objects_that_do_not_compile_or_use_degrees_are_refused(tmp_path):
    raw = door_raw()
    path = write_json(tmp_path / "scene", raw)
    xml = (DOOR / "door.xml").read_text()
    (path.parent / "door.xml").write_text(xml.replace('<body name="door"', '<body name="link1"'))
    with pytest.raises(EnvironmentSpecError, match="field 'objects'.*does not compile"):
        envs.env_id(path)
    (path.parent / "door.xml").write_text(xml.replace("<asset>", '<compiler angle="degree"/>\n  <asset>'))
    with pytest.raises(EnvironmentSpecError, match="field 'objects'.*radians"):
        envs.env_id(path)
    (path.parent / "scene.json").write_text("{not json")
    with pytest.raises(EnvironmentSpecError, match="cannot be parsed"):
        envs.env_id(path)


def test_builtin_names_are_not_taken_for_paths():
    assert envs.env_id("opening") == "ula/Opening-v0"
    assert not scene_spec.looks_like_scene("opening")
    assert scene_spec.looks_like_scene("my_scene.toml") and scene_spec.looks_like_scene(str(DOOR))


def test_cli_runs_a_user_scene(cli, tmp_path):
    """`ula run <scene dir>` end to end with a tiny budget (a few seconds)."""
    preset = tmp_path / "tiny.json"
    preset.write_text(json.dumps({
        "base": "quick",
        "pretrain": {"total_steps": 150, "checkpoint_every": 150, "sac": {"learning_starts": 100}},
        "rollout": {"n_pairs": 200, "n_snapshots": 1},
        "latent": {"epochs": 2},
        "eval": {"n_placements": 1, "human": {"grid": 3, "horizon": 1}},
    }))
    proc = cli("run", str(DOOR), "--preset", str(preset), "--out", str(tmp_path / "run"), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = json.loads((tmp_path / "run" / "results.json").read_text())
    assert results["env"] == "ula/Scene-door-v0"
