"""Pouring, Scooping, Pushing and Reaching (and the door scene's hinge): interface, placements, goals, start options
and task geometry."""

from __future__ import annotations

import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from helpers import random_rollout

from ula import envs
from ula.envs import pouring, pushing, reaching, robot, scooping
from ula.errors import EnvironmentSpecError

NEW = {"pouring": pouring, "scooping": scooping, "pushing": pushing, "reaching": reaching}
LATENT = {"pouring": 1, "scooping": 1, "pushing": 2, "reaching": 1}


@pytest.fixture(params=sorted(NEW))
def name(request) -> str:
    return request.param


# ----- the interface every task shares -----
def test_registered_under_its_name_with_the_time_limit(name):
    assert envs.env_id(name) == f"ula/{name.capitalize()}-v0"
    env = envs.make(name)
    assert env.spec.max_episode_steps == envs.EPISODE_STEPS
    assert env.unwrapped.latent_dim == LATENT[name]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.close()


def test_layout_goals_starts_and_coverage_agree(name):
    env = envs.make(name)
    base = env.unwrapped
    layout = base.layout
    n_err = layout.error_slice[1] - layout.error_slice[0]
    assert layout.names[7:] == base.object_names
    assert layout.names[slice(*layout.error_slice)] == base.error_names
    assert layout.names[slice(*layout.entropy_slice)] == base.entropy_names
    assert base.goals() and all(g.shape == (n_err,) for g in base.goals())
    edges = base.coverage_edges()
    assert edges.ndim == 1 and len(edges) >= 3 and np.all(np.diff(edges) > 0)
    for start in base.start_options():
        assert all(isinstance(float(v), float) for v in start.values())  # evaluation records them as floats
        obs, _ = env.reset(seed=0, options={**start, "q": robot.HOME_Q})
        assert env.observation_space.contains(obs)
    env.close()


def test_placements_are_seeded_and_stay_in_their_ranges(name):
    env = envs.make(name)
    base = env.unwrapped
    ranges = NEW[name].PLACEMENT_RANGE
    seen = []
    for seed in range(12):
        env.reset(seed=seed)
        p = base.placement
        assert set(p) == set(ranges)
        assert all(ranges[k][0] <= p[k] <= ranges[k][1] for k in p)
        seen.append(tuple(p.values()))
    assert len(set(seen)) == 12
    env.reset(seed=3)
    first = dict(base.placement)
    env.reset(seed=4)
    env.reset(seed=3)
    assert base.placement == first
    env.close()


def test_one_second_of_random_actions_raises_no_warning_and_is_deterministic(name):
    a, b = envs.make(name), envs.make(name)
    ta = random_rollout(a, seed=2, n_steps=12)
    base = a.unwrapped
    assert base.data.time >= 1.0
    assert base.data.warning.number.sum() == 0, {
        mujoco.mjtWarning(i).name: int(n) for i, n in enumerate(base.data.warning.number) if n}
    np.testing.assert_array_equal(ta, random_rollout(b, seed=2, n_steps=12))
    assert np.all(np.isfinite(ta))
    a.close(), b.close()


def test_contact_sites_are_the_distance_term(name):
    env = envs.make(name)
    base = env.unwrapped
    _, info = env.reset(seed=0, options={"q": robot.HOME_Q})
    ee = base.ee_position()
    expected = min(np.linalg.norm(base.data.site(s).xpos - ee) for s in base.contact_sites)
    assert info["ee_to_object"] == pytest.approx(expected)
    env.close()


# ----- Pouring -----
def test_pouring_cup_starts_upright_in_the_hand_and_follows_it():
    env = envs.make("pouring")
    base = env.unwrapped
    obs, _ = env.reset(seed=0, options={"q": robot.HOME_Q})
    s = dict(zip(base.object_names, obs[7:]))
    assert s["tilt"] == pytest.approx(0.0, abs=1e-6)
    assert s["lip_height"] == pytest.approx(pouring.CUP_HEIGHT)
    # Fingertip centre at home is (0.42, 0, 0.20); the cup's mouth is 3 cm above it, its base 7 cm below.
    np.testing.assert_allclose([s["cup_x"], s["cup_y"], s["cup_z"]], [0.42, 0.0, 0.13], atol=1e-3)
    assert s["bowl_x"] == pytest.approx(base.placement["x"]) and s["bowl_y"] == pytest.approx(base.placement["y"])
    np.testing.assert_allclose([s["mouth_dx"], s["mouth_dy"], s["mouth_dz"]],
                               [0.42 - s["bowl_x"], -s["bowl_y"], 0.23 - pouring.BOWL_RIM], atol=1e-3)
    action = np.zeros(7)
    action[5] = -0.8  # pitch the wrist: the cup tilts with the hand
    for _ in range(10):
        obs, *_ = env.step(action)
    hand = base.data.body("hand")
    pos, quat = np.zeros(3), np.zeros(4)
    mujoco.mju_mulPose(pos, quat, hand.xpos, hand.xquat, base._grasp_pos, base._grasp_quat)
    np.testing.assert_allclose(base.data.body("cup").xpos, pos, atol=2e-3)  # the weld holds within 2 mm
    assert obs[7 + base.object_names.index("tilt")] > 0.5
    env.close()


def test_pouring_goal_is_the_same_relative_to_every_bowl():
    env = envs.make("pouring")
    base = env.unwrapped
    obs_a, _ = env.reset(seed=0, options={"q": robot.HOME_Q, "placement": {"x": 0.5, "y": 0.0}})
    obs_b, _ = env.reset(seed=0, options={"q": robot.HOME_Q, "placement": {"x": 0.6, "y": 0.1}})
    err = slice(*base.layout.error_slice)
    np.testing.assert_allclose(obs_b[err] - obs_a[err], [0.0, -0.1, -0.1, 0.0], atol=1e-9)
    (goal,) = base.goals()
    assert goal[0] < 0.0 and goal[3] > 0.0  # tilted past horizontal, mouth above the bowl
    assert np.degrees(np.arccos(goal[0] / pouring.CUP_HEIGHT)) > 90.0
    env.close()


# ----- Scooping -----
def test_scooping_lid_option_is_honoured_clipped_and_the_lid_holds_its_angle():
    env = envs.make("scooping")
    obs, _ = env.reset(seed=0, options={"lid_angle": 0.9, "q": robot.HOME_Q})
    assert obs[7] == pytest.approx(0.9)
    for _ in range(10):
        obs, *_ = env.step(np.zeros(7))
    assert obs[7] == pytest.approx(0.9, abs=2e-3)  # the stiff hinge holds against gravity
    obs, _ = env.reset(seed=0, options={"lid_angle": 5.0})
    assert obs[7] == pytest.approx(scooping.LID_RANGE)
    angles = np.array([env.reset(seed=s)[0][7] for s in range(40)])
    assert 0.1 < np.mean(angles == 0.0) < 0.6 and np.ptp(angles) > 1.0
    assert all(0.0 < g[0] < scooping.LID_RANGE for g in env.unwrapped.goals())
    env.close()


@pytest.mark.parametrize(("name", "joint", "closed"), [
    ("scooping", "lid", {"lid_angle": 0.0}),
    (str(Path(__file__).parents[1] / "examples" / "scenes" / "door"), "door", {"door": 0.0})])
def test_a_closed_hinge_does_not_give_way_when_pushed_shut(name, joint, closed):
    # The lid and the door rest on their joint limits (no contacts with the box or the frame): a hand pressing them
    # shut must not sink them past closed, which the entropy term would reward as novelty. With MuJoCo's default
    # limit 10 N m sank the lid 0.048 rad and the door 0.011.
    env = envs.make(name)
    model, data = env.unwrapped.model, env.unwrapped.data
    jnt = model.joint(joint).id
    env.reset(seed=0, options={**closed, "q": robot.HOME_Q})
    assert data.qpos[model.jnt_qposadr[jnt]] == 0.0
    data.qfrc_applied[model.jnt_dofadr[jnt]] = -10.0  # N m toward closed
    angles = [env.step(np.zeros(7))[0][7] for _ in range(20)]
    assert min(angles) > -2e-3
    env.close()


def test_scooping_edge_rises_as_the_lid_opens():
    env = envs.make("scooping")
    placement = {"x": 0.54, "y": 0.0, "yaw": 0.0}
    closed, _ = env.reset(seed=0, options={"lid_angle": 0.0, "placement": placement})
    opened, _ = env.reset(seed=0, options={"lid_angle": np.pi / 2, "placement": placement})
    # 23.5 cm from the hinge: closed in front of the box at the lid's height, at 90 deg straight above the hinge.
    np.testing.assert_allclose(closed[8:11], [0.54 + 0.2 - 0.235, 0.0, 0.105], atol=1e-6)
    np.testing.assert_allclose(opened[8:11], [0.54 + 0.2, 0.0, 0.105 + 0.235], atol=1e-6)
    env.close()


# ----- Pushing -----
def test_pushing_ball_starts_at_the_placement_or_the_option():
    env = envs.make("pushing")
    base = env.unwrapped
    obs, _ = env.reset(seed=1)
    np.testing.assert_allclose(obs[7:], [base.placement["x"], base.placement["y"]])
    obs, _ = env.reset(seed=1, options={"ball_x": 0.5, "ball_y": -0.05})
    np.testing.assert_allclose(obs[7:], [0.5, -0.05])
    for _ in range(5):
        obs, *_ = env.step(np.zeros(7))
    np.testing.assert_allclose(obs[7:], [0.5, -0.05], atol=1e-4)  # a ball at rest stays put
    lo = np.array([r[0] for r in pushing.PLACEMENT_RANGE.values()])
    hi = np.array([r[1] for r in pushing.PLACEMENT_RANGE.values()])
    for g in base.goals():
        nearest = np.clip(g, lo, hi)
        assert np.linalg.norm(g - nearest) >= 0.1  # every goal needs a push from every start spot
    env.close()


def test_pushing_a_kicked_ball_rolls_and_stops_on_the_table():
    env = envs.make("pushing")
    base = env.unwrapped
    env.reset(seed=0, options={"ball_x": 0.5, "ball_y": 0.0, "q": robot.HOME_Q})
    base.data.qvel[base._ball_qvel] = 0.5  # m/s along x
    for _ in range(20):
        obs, *_ = env.step(np.zeros(7))
    assert 0.55 < obs[7] < 0.75 and abs(obs[8]) < 1e-3
    assert np.linalg.norm(base.data.qvel[base._ball_qvel:base._ball_qvel + 3]) < 1e-3
    env.close()


# ----- Reaching -----
def test_reaching_error_is_the_distance_to_each_cup_target():
    env = envs.make("reaching")
    base = env.unwrapped
    err = slice(*base.layout.error_slice)
    for seed in range(4):
        obs = random_rollout(env, seed=seed, n_steps=5)[-1]
        ee = base.ee_position()
        for goal, cup in zip(base.goals(), reaching.CUPS):
            distance = np.linalg.norm(obs[err] - goal)
            assert distance == pytest.approx(np.linalg.norm(ee - base.data.site(cup).xpos), abs=1e-9)
        np.testing.assert_allclose(obs[10:12], base.data.body("cup1").xpos[:2])
    env.close()


def test_reaching_cups_follow_the_placement():
    env = envs.make("reaching")
    obs, _ = env.reset(seed=0, options={"placement": {"x": 0.5, "y": 0.0, "yaw": np.pi / 2}})
    # Turned by 90 deg the row runs along -x: cup 1 (at -0.2 along the row) lies at x = 0.7.
    np.testing.assert_allclose(obs[10:16], [0.7, 0.0, 0.5, 0.0, 0.3, 0.0], atol=1e-9)
    env.close()


def test_unknown_names_still_fail_with_the_known_list():
    known = "household, household-carry, household-cup, opening, pouring, pushing, reaching"
    with pytest.raises(EnvironmentSpecError, match=f"known environments: {known}"):
        envs.env_id("juggling")
