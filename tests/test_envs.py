"""Every registered environment: Gymnasium API, time limit, determinism, warnings, the command guard, placements."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from helpers import random_rollout

from ula import envs
from ula.envs import opening, pouring, robot
from ula.errors import EnvironmentSpecError, UlaError

ENV_NAMES = sorted(envs.TASKS)
SCENES = sorted(robot.ASSETS.glob("*.xml"))


# ----- Gymnasium API -----
@pytest.mark.parametrize("name", ENV_NAMES)
def test_check_env(name):
    env = gym.make(envs.TASKS[name].env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning fails
        check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("name", ENV_NAMES)
def test_registered_with_a_time_limit(name):
    env = envs.make(name)
    assert env.spec.id == envs.TASKS[name].env_id
    assert env.spec.max_episode_steps == envs.EPISODE_STEPS
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape)
    for i in range(envs.EPISODE_STEPS):
        _, reward, terminated, truncated, _ = env.step(zero)
        assert reward == 0.0 and not terminated
        assert truncated == (i == envs.EPISODE_STEPS - 1)
    env.close()


def test_env_id_accepts_names_and_ids():
    assert envs.env_id("opening") == "ula/Opening-v0"
    assert envs.env_id("Opening") == "ula/Opening-v0"
    assert envs.env_id("ula/opening-v0") == "ula/Opening-v0"
    with pytest.raises(EnvironmentSpecError, match="known environments: household, household-carry, household-cup, opening"):
        envs.env_id("juggling")
    assert issubclass(EnvironmentSpecError, UlaError)


@pytest.mark.parametrize("name", ENV_NAMES)
def test_observations_shape_dtype_finite(name):
    env = envs.make(name)
    base = env.unwrapped
    obs, info = env.reset(seed=3)
    assert obs.shape == env.observation_space.shape == (len(base.layout.names),)
    assert obs.dtype == np.float64 and np.all(np.isfinite(obs))
    assert env.observation_space.contains(obs)
    assert set(info) >= {"ee_to_object", "warnings"}
    np.testing.assert_array_equal(obs[:7], base.joint_positions())
    np.testing.assert_array_equal(obs[slice(*base.layout.object_slice)], base.object_state())
    assert env.action_space.shape == (7,)
    np.testing.assert_array_equal(env.action_space.high, base.qd_limit)
    env.close()


# ----- determinism -----
@pytest.mark.parametrize("name", ENV_NAMES)
def test_seeded_determinism(name):
    a, b = envs.make(name), envs.make(name)
    np.testing.assert_array_equal(random_rollout(a, seed=7, n_steps=30), random_rollout(b, seed=7, n_steps=30))
    # Reusing one env after other episodes gives the same episode again.
    random_rollout(a, seed=8, n_steps=5)
    np.testing.assert_array_equal(random_rollout(a, seed=7, n_steps=30), random_rollout(b, seed=7, n_steps=30))
    assert not np.array_equal(random_rollout(a, seed=7, n_steps=5), random_rollout(b, seed=9, n_steps=5))
    a.close(), b.close()


# ----- physics health -----
@pytest.mark.parametrize("name", ENV_NAMES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_actions_raise_no_mujoco_warning(name, seed):
    env = envs.make(name)
    base = env.unwrapped
    n_steps = 2 * round(1.0 / base.control_dt)  # 2 s of simulated time
    random_rollout(env, seed=seed, n_steps=n_steps)
    assert base.data.time >= 1.0
    assert base.data.warning.number.sum() == 0, {
        mujoco.mjtWarning(i).name: int(n) for i, n in enumerate(base.data.warning.number) if n}
    env.close()


@pytest.mark.parametrize("scene", SCENES, ids=[p.stem for p in SCENES])
def test_every_scene_file_steps_one_second_without_warnings(scene: Path):
    model = mujoco.MjModel.from_xml_path(str(scene))
    data = mujoco.MjData(model)
    adr = np.array([model.joint(n).qposadr[0] for n in robot.JOINT_NAMES])
    acts = np.array([model.actuator(n).actadr[0] for n in robot.JOINT_NAMES])
    data.qpos[adr] = robot.HOME_Q
    data.act[acts] = robot.HOME_Q
    rng = np.random.default_rng(0)
    arm = np.array([model.actuator(n).id for n in robot.JOINT_NAMES])
    while data.time < 1.0:
        if round(data.time / model.opt.timestep) % 50 == 0:
            data.ctrl[arm] = rng.uniform(-robot.QD_MAX, robot.QD_MAX) * 0.5
        mujoco.mj_step(model, data)
    assert data.warning.number.sum() == 0
    assert np.all(np.isfinite(data.qpos))


def test_env_step_is_the_control_steps_physics_step_by_step(opening_env):
    """env.step runs the 50 physics steps in one mj_step call: the same result as 50 calls."""
    base = opening_env.unwrapped
    action = np.full(7, 0.4)
    opening_env.reset(seed=3)
    for _ in range(3):
        base.apply_command(action)
        for _ in range(base.n_substeps):
            mujoco.mj_step(base.model, base.data)
    expected = base.data.qpos.copy()
    opening_env.reset(seed=3)
    for _ in range(3):
        opening_env.step(action)
    np.testing.assert_array_equal(base.data.qpos, expected)


# ----- the command guard -----
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_commands_zero_velocity(opening_env, bad):
    base = opening_env.unwrapped
    opening_env.reset(seed=0)
    opening_env.step(np.full(7, 0.5))  # moving, so that a stop is visible
    action = np.full(7, 0.3)
    action[2] = bad
    obs, *_ = opening_env.step(action)
    np.testing.assert_array_equal(base.data.ctrl[base.arm_ctrl], np.zeros(7))
    assert np.all(np.isfinite(obs))


def test_malformed_action_commands_zero_velocity(opening_env):
    base = opening_env.unwrapped
    opening_env.reset(seed=0)
    for action in (np.ones(6), np.ones((2, 7)), np.ones(8)):
        np.testing.assert_array_equal(base.apply_command(action), np.zeros(7))
        np.testing.assert_array_equal(base.data.ctrl[base.arm_ctrl], np.zeros(7))


def test_commands_are_clipped_to_the_velocity_limits(bare_opening_env):
    base = bare_opening_env.unwrapped
    bare_opening_env.reset(seed=0, options={"q": robot.HOME_Q})
    sent = base.apply_command(np.full(7, 100.0))
    np.testing.assert_array_equal(sent, base.qd_limit)
    np.testing.assert_array_equal(base.data.ctrl[base.arm_ctrl], base.qd_limit)
    np.testing.assert_array_equal(base.apply_command(np.full(7, -100.0)), -base.qd_limit)
    # Asking for more than the Panda allows still gives the Panda's limits.
    fast = envs.OpeningEnv(max_joint_speed=50.0)
    np.testing.assert_array_equal(fast.qd_limit, robot.QD_MAX)


def test_guard_velocity_never_leaves_the_joint_range():
    rng = np.random.default_rng(0)
    dt = 0.1
    for _ in range(2000):
        q = rng.uniform(robot.Q_MIN, robot.Q_MAX)
        if rng.uniform() < 0.3:  # sit on a limit
            q = np.where(rng.uniform(size=7) < 0.5, robot.Q_MIN, robot.Q_MAX)
        qd = rng.normal(0.0, 5.0, 7)
        qd_max = rng.uniform(0.1, 5.0, 7)
        out = robot.guard_velocity(qd, q, dt, qd_max)
        assert np.all(np.abs(out) <= np.minimum(qd_max, robot.QD_MAX) + 1e-12)
        nxt = q + out * dt
        assert np.all(nxt <= robot.Q_MAX + 1e-12) and np.all(nxt >= robot.Q_MIN - 1e-12)
        assert np.all(np.sign(out) * np.sign(qd) >= 0)  # clipping never reverses a command


def test_guard_velocity_stops_at_a_limit_and_rejects_bad_input():
    dt = 0.1
    np.testing.assert_array_equal(robot.guard_velocity(np.ones(7), robot.Q_MAX, dt), np.zeros(7))
    np.testing.assert_array_equal(robot.guard_velocity(-np.ones(7), robot.Q_MAX, dt), -np.ones(7))
    q = robot.HOME_Q.copy()
    q[3] = robot.Q_MAX[3] - 0.01  # 1 cm-rad of room: 0.1 rad/s at most
    np.testing.assert_allclose(robot.guard_velocity(np.full(7, 1.0), q, dt)[3], 0.1)
    bad_q = robot.HOME_Q.copy()
    bad_q[0] = np.nan
    np.testing.assert_array_equal(robot.guard_velocity(np.ones(7), bad_q, dt), np.zeros(7))
    np.testing.assert_array_equal(robot.guard_velocity(np.ones(3), robot.HOME_Q, dt), np.zeros(7))


def test_guard_velocities_guards_each_row_alone():
    """The look-ahead's batched guard gives, row by row, what the guard of one command gives; a bad row stops
    only itself."""
    rng = np.random.default_rng(1)
    qd = rng.normal(0.0, 3.0, (300, 7))
    q = rng.uniform(robot.Q_MIN - 0.1, robot.Q_MAX + 0.1, (300, 7))
    qd[rng.uniform(size=qd.shape) < 0.01] = np.nan
    qd[rng.uniform(size=qd.shape) < 0.01] = -np.inf
    q[rng.uniform(size=q.shape) < 0.01] = np.inf
    qd_max = robot.QD_MAX * 0.5
    batch = robot.guard_velocities(qd, q, 0.1, qd_max)
    rows = np.array([robot.guard_velocity(a, x, 0.1, qd_max) for a, x in zip(qd, q)])
    np.testing.assert_array_equal(batch, rows)

    def reference(a, x):  # the guard written out for one row, independent of guard_velocities
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(x))):
            return np.zeros(7)
        a = np.clip(a, -qd_max, qd_max)
        return np.clip(a, -np.maximum(x - robot.Q_MIN, 0.0) / 0.1, np.maximum(robot.Q_MAX - x, 0.0) / 0.1)

    np.testing.assert_array_equal(batch, np.array([reference(a, x) for a, x in zip(qd, q)]))
    bad = ~(np.isfinite(qd).all(1) & np.isfinite(q).all(1))
    assert 0 < bad.sum() < len(bad) and np.all(batch[bad] == 0.0) and np.any(batch[~bad] != 0.0)
    np.testing.assert_array_equal(robot.guard_velocities(np.ones((2, 3)), q[:2], 0.1), np.zeros((2, 7)))


@pytest.mark.parametrize("joint", [0, 6])  # joints whose full sweep from home hits nothing
@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_full_speed_command_stops_at_the_position_limit(bare_opening_env, joint, direction):
    base = bare_opening_env.unwrapped
    bare_opening_env.reset(seed=0, options={"q": robot.HOME_Q, "opening": 0.0})
    action = np.zeros(7)
    action[joint] = direction * base.qd_limit[joint]
    worst = 0.0
    for _ in range(70):  # 7 s: far more than the sweep takes
        bare_opening_env.step(action)
        q = base.joint_positions()
        worst = max(worst, float(np.max(q - robot.Q_MAX)), float(np.max(robot.Q_MIN - q)))
        act = base.data.act[base._arm_act]
        assert np.all(act <= robot.Q_MAX) and np.all(act >= robot.Q_MIN)
    limit = robot.Q_MAX[joint] if direction > 0 else robot.Q_MIN[joint]
    assert base.joint_positions()[joint] == pytest.approx(limit, abs=1e-3)
    assert worst < 1e-4  # the soft joint limit lets it in by no more than this (rad)


def test_observation_stays_in_space_at_joint_limits(opening_env):
    opening_env.reset(seed=1, options={"opening": 0.0})
    for _ in range(60):
        obs, *_ = opening_env.step(opening_env.unwrapped.qd_limit)
    assert opening_env.observation_space.contains(obs)


# ----- placements and reset options -----
def test_placements_differ_across_seeds_and_stay_in_range(opening_env):
    base = opening_env.unwrapped
    seen = []
    handles = []
    for seed in range(20):
        obs, _ = opening_env.reset(seed=seed)
        p = base.placement
        for key, (lo, hi) in opening.PLACEMENT_RANGE.items():
            assert lo <= p[key] <= hi, (key, p[key])
        body = base.model.body("cabinet")
        np.testing.assert_allclose(body.pos[:2], [p["x"], p["y"]])
        np.testing.assert_allclose(body.quat, [np.cos(p["yaw"] / 2), 0, 0, np.sin(p["yaw"] / 2)])
        seen.append(tuple(p[k] for k in sorted(p)))
        handles.append(obs[8:11])
    assert len(set(seen)) == 20
    seen_arr = np.array(seen)
    # They cover the ranges rather than clustering (20 uniform draws span most of each range).
    for i, key in enumerate(sorted(opening.PLACEMENT_RANGE)):
        lo, hi = opening.PLACEMENT_RANGE[key]
        assert np.ptp(seen_arr[:, i]) > 0.5 * (hi - lo)
    assert np.ptp(np.array(handles)[:, 1]) > 0.1  # the handle moves with the cabinet


@pytest.mark.parametrize("name", ENV_NAMES)
def test_every_env_samples_placements_in_its_documented_range(name):
    env = envs.make(name)
    base = env.unwrapped
    ranges = sys.modules[type(base).__module__].PLACEMENT_RANGE
    seen = set()
    for seed in range(10):
        obs, _ = env.reset(seed=seed)
        assert set(base.placement) == set(ranges)
        for key, (lo, hi) in ranges.items():
            assert lo <= base.placement[key] <= hi, (key, base.placement[key])
        seen.add(tuple(sorted(base.placement.items())))
        assert env.observation_space.contains(obs)
    assert len(seen) == 10
    env.close()


@pytest.mark.parametrize("name", ENV_NAMES)
def test_each_registry_entry_agrees_with_its_compiled_model(name):
    """The registry's facts, written without a model, hold in the model: goals over the error entries, starts
    that are reset options the env honours, coverage bins inside the error variable's range, the latent size."""
    task = envs.TASKS[name]
    env = envs.make(name)
    base = env.unwrapped
    assert base.task is task and env.spec.id == task.env_id and base.latent_dim == task.latent_dim in (1, 2)
    lo, hi = base.layout.error_slice
    assert all(len(g) == hi - lo for g in task.goals) and task.unit in ("m", "rad")
    edges = np.asarray(task.coverage_edges)
    assert np.all(np.diff(edges) > 0)
    for start in task.starts:
        obs, _ = env.reset(seed=0, options=start)
        for value in start.values():  # each start option is the error variable's initial value
            assert obs[lo] == pytest.approx(value)
    np.testing.assert_array_equal(base.qd_limit, task.qd_limit)
    if name in ("opening", "scooping"):  # the bins span the joint's whole range
        joint = base.model.joint("drawer" if name == "opening" else "lid").id
        np.testing.assert_allclose(edges[[0, -1]], base.model.jnt_range[joint])
    if name == "pouring":  # lip height: upside down to upright
        np.testing.assert_allclose(edges[[0, -1]], [-pouring.CUP_HEIGHT, pouring.CUP_HEIGHT])
    if name == "reaching":  # a goal is a cup's target, in the row frame the observation uses
        for k, goal in enumerate(task.goals):
            frame = base.data.xmat[base.model.body("cups").id].reshape(3, 3)
            rel = frame.T @ (base.data.site_xpos[base.model.site(f"cup{k + 1}").id]
                             - base.data.site_xpos[base.model.site("cup2").id])
            np.testing.assert_allclose(goal, (rel[1], rel[0], rel[2]), atol=1e-9)
    env.close()


def test_errors_are_shown_in_their_task_s_unit():
    """Metres in cm, radians as radians (a lid angle is not a length), a user scene's own unit as it is."""
    from dataclasses import replace

    from ula.envs import registry

    assert registry.task("opening").show(0.0123) == "1.23 cm"
    assert registry.task("scooping").show(0.4) == "0.400 rad"
    door = registry.task(str(Path(__file__).parents[1] / "examples" / "scenes" / "door"))
    assert door.show(0.4) == "0.400 rad"
    assert replace(door, unit="").show(0.4) == "0.4000" and replace(door, unit="N").show(2) == "2.0000 N"


def test_registry_is_read_without_compiling_a_model(monkeypatch):
    """What stages need to know of a task (and of a user scene) comes from the registry, not from a model."""
    from ula import config, pipeline
    from ula.envs import registry

    def refuse(*args, **kwargs):
        raise AssertionError("a model was compiled")

    monkeypatch.setattr(mujoco.MjModel, "from_xml_path", refuse)
    door = Path(__file__).parents[1] / "examples" / "scenes" / "door"
    own = config.PRESETS["default"]().rollout.deterministic  # what a task without its own setting takes
    for name in (*envs.TASKS, str(door)):
        task = registry.task(name)
        preset = config.load_preset("default", name, 0)
        assert preset.pretrain.reward.distance_weight == task.reach_weight
        assert preset.rollout.deterministic == (own if task.deterministic_rollouts is None
                                                else task.deterministic_rollouts)
        np.testing.assert_array_equal(pipeline.coverage_edges(name), task.coverage_edges)
    assert registry.task(str(door)).unit == "rad" and registry.task("ula/Pushing-v0").latent_dim == 2
    assert registry.in_comparison("main") == ("opening", "pouring", "scooping", "pushing")
    with pytest.raises(EnvironmentSpecError, match="unknown environment 'nope'"):
        registry.task("nope")


def test_same_seed_same_placement(opening_env):
    opening_env.reset(seed=5)
    first = dict(opening_env.unwrapped.placement)
    opening_env.reset(seed=6)
    opening_env.reset(seed=5)
    assert opening_env.unwrapped.placement == first


def test_reset_options_are_honoured(opening_env):
    base = opening_env.unwrapped
    placement = {"x": 0.65, "y": 0.05, "yaw": 0.1}
    obs, _ = opening_env.reset(seed=0, options={"placement": placement, "opening": 0.1, "q": robot.HOME_Q})
    assert base.placement == placement
    assert obs[7] == pytest.approx(0.1)
    np.testing.assert_array_equal(obs[:7], robot.HOME_Q)
    obs, _ = opening_env.reset(seed=0, options={"opening": 5.0})
    assert obs[7] == pytest.approx(opening.DRAWER_TRAVEL)  # clipped to the drawer's travel
    obs, _ = opening_env.reset(seed=0, options={"q": robot.Q_MAX + 1.0})
    np.testing.assert_array_equal(obs[:7], robot.Q_MAX)  # clipped to the joint range


def test_initial_openings_mix_closed_and_random(opening_env):
    openings = np.array([opening_env.reset(seed=s)[0][7] for s in range(60)])
    assert np.all((openings >= 0.0) & (openings <= opening.DRAWER_TRAVEL))
    closed = np.mean(openings == 0.0)
    assert 0.1 < closed < 0.6  # random_opening_prob = 0.7 by default
    assert np.ptp(openings) > 0.15


def test_home_noise_stays_within_its_half_width(opening_env):
    base = opening_env.unwrapped
    for seed in range(10):
        obs, _ = opening_env.reset(seed=seed)
        assert np.all(np.abs(obs[:7] - robot.HOME_Q) <= base.home_noise + 1e-12)


def test_layout_names_the_observation(opening_env):
    layout = opening_env.unwrapped.layout
    assert layout.names == ("q1", "q2", "q3", "q4", "q5", "q6", "q7", "opening", "handle_x", "handle_y", "handle_z")
    assert layout.object_slice == (7, 11)
    assert layout.entropy_slice == layout.error_slice == (7, 8)
    assert type(layout).from_dict(layout.to_dict()) == layout


def test_goals_and_start_options_are_inside_the_travel(opening_env):
    base = opening_env.unwrapped
    for goal in base.goals():
        assert goal.shape == (1,) and 0.0 < goal[0] < opening.DRAWER_TRAVEL
    for start in base.start_options():
        assert 0.0 <= start["opening"] <= opening.DRAWER_TRAVEL
    edges = base.coverage_edges()
    np.testing.assert_allclose(edges, [0.0, 0.05, 0.1, 0.15, 0.2, 0.25])


def test_gripper_option_moves_the_fingers(opening_env):
    base = opening_env.unwrapped
    opening_env.reset(seed=0, options={"gripper_open": True})
    finger = base.model.joint("finger_joint1").qposadr[0]
    assert base.data.qpos[finger] == pytest.approx(robot.GRIPPER_OPEN)
    opening_env.reset(seed=0, options={"gripper_open": False})
    assert base.data.qpos[finger] == pytest.approx(robot.GRIPPER_CLOSED)


def test_physics_state_round_trips(opening_env):
    base = opening_env.unwrapped
    random_rollout(opening_env, seed=0, n_steps=3)
    state = base.physics_state()
    data = mujoco.MjData(base.model)
    mujoco.mj_setState(base.model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    np.testing.assert_array_equal(data.qpos, base.data.qpos)
    np.testing.assert_array_equal(data.act, base.data.act)


# ----- the velocity servo -----
def test_free_joint_tracks_the_commanded_velocity_and_stops_on_release(opening_env):
    base = opening_env.unwrapped
    opening_env.reset(seed=0, options={"q": robot.HOME_Q, "opening": 0.0})
    action = np.zeros(7)
    action[0] = 0.8
    for _ in range(5):
        opening_env.step(action)
    assert base.data.qvel[base._arm_qpos[0]] == pytest.approx(0.8, rel=0.02)  # free motion: no lag left
    q_release = base.joint_positions()
    opening_env.step(np.zeros(7))
    assert np.max(np.abs(base.data.qvel[base._arm_qpos])) < 0.02
    for _ in range(10):
        opening_env.step(np.zeros(7))
    assert np.max(np.abs(base.joint_positions() - q_release)) < 5e-3  # it stops where the stick was released


def test_released_arm_holds_the_cup_without_sagging():
    env = envs.make("pouring")
    base = env.unwrapped
    env.reset(seed=0)
    action = np.zeros(7)
    action[5] = 0.8
    for _ in range(10):
        env.step(action)
    for _ in range(5):
        env.step(np.zeros(7))
    q = base.joint_positions()
    for _ in range(50):
        env.step(np.zeros(7))
    assert np.max(np.abs(base.joint_positions() - q)) < 2e-4  # 5 s with a cup in the hand
    env.close()


def test_released_command_after_pushing_into_the_table_stops_the_arm(bare_opening_env):
    """A blocked joint must not wind the servo's set-point up: releasing the stick ends the push at once."""
    base = bare_opening_env.unwrapped
    bare_opening_env.reset(seed=0, options={"q": robot.HOME_Q, "opening": 0.0})
    qd = np.zeros(7)
    qd[1] = 0.6  # shoulder forward: the hand swings down onto the table and stays pressed on it
    blocked = 0
    for _ in range(30):
        bare_opening_env.step(qd)
        blocked += base.data.ncon > 0 and np.linalg.norm(base.data.qvel[base._arm_qpos]) < 0.3
    assert blocked > 10
    servo = base.servo
    lead = base.data.act[base._arm_act][1] - base.joint_positions()[1]
    # free-motion lead + torque-limit offset + one step's integration: not wound up
    assert lead <= qd[1] * servo.kv[1] / servo.kp[1] + servo.force_max[1] / servo.kp[1] + qd[1] * base.control_dt
    pressed = base.joint_positions()[1]
    most = pressed
    for _ in range(20):
        bare_opening_env.step(np.zeros(7))
        most = max(most, base.joint_positions()[1])
    assert most <= pressed + 1e-3  # no further push into the table (the contact eases the arm back)
    # at rest within 2 s (the wrist, pressed beyond its 12 N m, yields to the contact for ~1 s first)
    assert np.max(np.abs(base.data.qvel[base._arm_qpos])) < 0.01


def test_servo_setpoint_rules():
    servo = robot.Servo(kp=np.full(7, 1000.0), kv=np.full(7, 100.0), force_max=np.full(7, 10.0))  # lead 0.1 s/rad
    q = np.zeros(7)
    moving = np.array([1.0, -1.0, 0.0, 1.0, -1.0, 0.0, 0.5])
    setpoint = np.array([0.5, -0.5, 0.3, -0.2, 0.2, -0.1, 0.02])
    np.testing.assert_allclose(servo.setpoint(setpoint, q, moving, moving),
                               [0.11, -0.11, 0.01, -0.01, 0.01, -0.01, 0.02])  # lead + 0.01 rad torque band
    released = servo.setpoint(setpoint, q, np.zeros(7), moving)
    np.testing.assert_array_equal(released, [0.0, 0.0, 0.01, 0.0, 0.0, -0.01, 0.0])  # snapped where it moved
    held = servo.setpoint(np.full(7, 0.004), q, np.zeros(7), np.zeros(7))
    np.testing.assert_array_equal(held, np.full(7, 0.004))  # a held load's offset stays


def test_import_leaves_the_environment_alone_and_rendering_says_what_it_needs(tmp_path):
    """Importing ula sets no variable (MuJoCo on macOS rejects MUJOCO_GL=egl); without a display, rendering asks
    for an offscreen backend, and with MUJOCO_GL=egl it renders."""
    import os
    import subprocess

    script = ("import os, ula, ula.cli, ula.envs\n"
              "print('MUJOCO_GL' in os.environ)\n"
              "env = ula.envs.make('opening', render_mode='rgb_array'); env.reset(seed=0)\n"
              "try:\n    print(env.render().shape)\n"
              "except ula.errors.RenderError as exc:\n    print(exc)\n")
    base = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL")}
    out = subprocess.run([sys.executable, "-c", script], env=base, capture_output=True, text=True, timeout=120,
                         cwd=tmp_path, check=True).stdout.splitlines()
    assert out[0] == "False"
    assert "MUJOCO_GL=egl" in out[1]
    if sys.platform.startswith("linux"):
        egl = subprocess.run([sys.executable, "-c", script], env={**base, "MUJOCO_GL": "egl"}, capture_output=True,
                             text=True, timeout=120, cwd=tmp_path, check=False)
        if egl.returncode != 0 or "(360, 480, 3)" not in egl.stdout:
            pytest.skip(f"no EGL on this machine: {egl.stdout[-300:]}{egl.stderr[-300:]}")
        assert egl.stdout.splitlines()[1] == "(360, 480, 3)"
