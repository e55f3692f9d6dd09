"""The simulated human: its candidate grid, its choice (checked by brute force), episodes and evaluation."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from ula import decoders, envs
from ula.envs import TASKS, robot
from ula.errors import ArtifactError, ConfigError
from ula.evaluate import EvalConfig, evaluate, placements
from ula.human import HumanConfig, SimulatedHuman, latent_grid, run_episode
from ula.latent import Decoder

OPENING = TASKS["opening"]
GOAL = np.array([0.14])


@pytest.mark.parametrize("grid, dim", [(3, 1), (5, 1), (21, 1), (5, 2), (11, 2)])
def test_latent_grid(grid, dim):
    z = latent_grid(grid, dim)
    assert z.shape == (grid**dim, dim)
    np.testing.assert_array_equal(z[0], np.zeros(dim))
    assert z.min() == -1.0 and z.max() == 1.0
    assert len(np.unique(z, axis=0)) == grid**dim
    norms = np.linalg.norm(z, axis=1)
    assert np.all(np.diff(norms) >= 0)  # ordered by distance from the released stick
    np.testing.assert_allclose(np.unique(z), np.linspace(-1, 1, grid))


@pytest.mark.parametrize("grid, cap, dim, size", [(11, None, 2, 11), (11, 25, 1, 11), (11, 25, 2, 5), (11, 50, 2, 7),
                                                  (11, 3, 2, 3), (9, 1000, 3, 9)])
def test_max_candidates_shrinks_the_grid_to_an_odd_size_within_the_cap(grid, cap, dim, size):
    cfg = HumanConfig(grid=grid, max_candidates=cap)
    assert cfg.grid_size(dim) == size


@pytest.mark.parametrize("dim, size", [(1, 11), (2, 3), (3, 3)])
def test_two_stroke_plans_use_at_most_grid_inputs_per_stroke(dim, size):
    assert HumanConfig(grid=11).grid_size(dim, cap=11) == size


@pytest.mark.parametrize("kwargs", [{"grid": 4}, {"grid": 1}, {"grid": 2}, {"horizon": 0}, {"horizon": -1},
                                    {"max_candidates": 2}, {"detour": -2}, {"detour": 3}, {"detour": 4, "replan_every": 3},
                                    {"detour": 4, "detour_gain": 0.0}])
def test_human_config_validation(kwargs):
    with pytest.raises(ConfigError):
        HumanConfig(**kwargs)


def reset(env, seed: int = 0) -> None:
    env.reset(seed=seed, options={"q": robot.HOME_Q, "opening": 0.05,
                                  "placement": {"x": 0.62, "y": 0.0, "yaw": 0.0}})


@pytest.fixture
def make_human():
    """SimulatedHuman factory; closes every look-ahead thread pool it made."""
    made = []

    def make(env, decoder, config):
        human = SimulatedHuman(env.unwrapped, decoder, config)
        made.append(human)
        return human

    yield make
    for human in made:
        human.close()


def test_zero_decoder_means_the_stick_stays_released(opening_env, decoder_factory, make_human):
    reset(opening_env)
    human = make_human(opening_env, decoder_factory(opening_env, zero=True), HumanConfig(grid=5))
    z, cost = human.decide(GOAL)
    np.testing.assert_array_equal(z, [0.0])
    # Nothing moves, so J is that of the current state.
    base = opening_env.unwrapped
    assert cost == pytest.approx(human.cost(base.data, GOAL), rel=1e-6, abs=1e-12)


def brute_force_costs(env, human: SimulatedHuman, goal: np.ndarray) -> np.ndarray:
    """J of every candidate held for H control steps, each simulated on its own MjData with mj_step.

    As the human does, the action is re-decoded from each candidate's simulated state at every control step
    (decoded as one batch: float32 rounding differs between batch sizes) and made safe at that state by the env's own
    command path (its envelope), one state at a time.
    """
    base = env.unwrapped
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = base.physics_state()
    datas = []
    for _ in human.candidates:
        data = mujoco.MjData(base.model)
        mujoco.mj_setState(base.model, data, state0, spec)
        data.ctrl[:] = base.data.ctrl
        mujoco.mj_kinematics(base.model, data)
        datas.append(data)
    for _ in range(human.config.horizon):
        obs = np.array([base.observation(d) for d in datas])
        actions = human.decoder(human.candidates, obs)
        for data, action, o in zip(datas, actions, obs):
            qd, setpoint = base.commands(action[None], o[None, :7], data.act[base._arm_act][None],
                                         data.ctrl[base.arm_ctrl][None], data.qvel[base._arm_dof][None])
            data.act[base._arm_act], data.ctrl[base.arm_ctrl] = setpoint[0], qd[0]
            for _ in range(base.n_substeps):
                mujoco.mj_step(base.model, data)
            mujoco.mj_kinematics(base.model, data)
    return np.array([human.cost(d, goal) for d in datas])


@pytest.mark.parametrize("seed, horizon", [(0, 1), (1, 3)])
def test_decision_is_the_argmin_over_the_grid(opening_env, decoder_factory, make_human, seed, horizon):
    reset(opening_env, seed)
    cfg = HumanConfig(grid=7, horizon=horizon)
    human = make_human(opening_env, decoder_factory(opening_env, seed=seed, scale=3.0), cfg)
    costs = brute_force_costs(opening_env, human, GOAL)
    np.testing.assert_allclose(human.lookahead(GOAL), costs, rtol=1e-9, atol=1e-14)
    z, cost = human.decide(GOAL)
    best = int(np.argmin(costs))
    if costs[0] - costs[best] <= cfg.tolerance:
        best = 0
    np.testing.assert_array_equal(z, human.candidates[best])
    assert cost == pytest.approx(costs[best], rel=1e-9, abs=1e-14)
    assert np.ptp(costs) > cfg.tolerance  # the decoder moves the arm, so the choice is not trivial


def test_decision_is_deterministic(opening_env, decoder_factory, make_human):
    decoder = decoder_factory(opening_env, seed=4, scale=3.0)
    base = opening_env.unwrapped
    reset(opening_env)
    before = base.physics_state()
    first = make_human(opening_env, decoder, HumanConfig(grid=9, horizon=2, threads=2)).decide(GOAL)
    np.testing.assert_array_equal(base.physics_state(), before)  # deciding does not move the real arm
    again = make_human(opening_env, decoder, HumanConfig(grid=9, horizon=2, threads=2)).decide(GOAL)
    single = make_human(opening_env, decoder, HumanConfig(grid=9, horizon=2, threads=1)).decide(GOAL)
    reset(opening_env)
    after_reset = make_human(opening_env, decoder, HumanConfig(grid=9, horizon=2)).decide(GOAL)
    for result in (again, single, after_reset):
        np.testing.assert_array_equal(result[0], first[0])
        assert result[1] == first[1]


def test_released_stick_skips_the_lookahead_until_something_moves(opening_env, decoder_factory, make_human,
                                                                  monkeypatch):
    reset(opening_env)
    human = make_human(opening_env, decoder_factory(opening_env, zero=True), HumanConfig(grid=5, horizon=1))
    calls = []
    lookahead = human.lookahead
    monkeypatch.setattr(human, "lookahead", lambda goal: calls.append(1) or lookahead(goal))
    z0, c0 = human.decide(GOAL)
    assert len(calls) == 1 and np.all(z0 == 0.0)
    z1, c1 = human.decide(GOAL)
    assert len(calls) == 1 and np.all(z1 == 0.0) and c1 == c0  # same state: same choice, no look-ahead
    human.reset()
    human.decide(GOAL)
    assert len(calls) == 2
    opening_env.step(np.full(7, 0.3))  # the state changes: look again
    human.decide(GOAL)
    assert len(calls) == 3


def test_a_new_goal_is_looked_at_afresh(opening_env, decoder_factory, make_human, monkeypatch):
    reset(opening_env)
    human = make_human(opening_env, decoder_factory(opening_env, zero=True), HumanConfig(grid=5, horizon=1))
    calls = []
    lookahead = human.lookahead
    monkeypatch.setattr(human, "lookahead", lambda goal: calls.append(goal.copy()) or lookahead(goal))
    human.decide(np.array([0.05]))
    human.decide(np.array([0.22]))
    assert len(calls) == 2


DETOUR = HumanConfig(grid=5, horizon=2, detour=4, detour_gain=1e-3)
SHUT = np.array([0.0])


def test_simulate_continues_exactly_from_the_states_it_returns(opening_env, decoder_factory, make_human):
    reset(opening_env)
    human = make_human(opening_env, decoder_factory(opening_env, seed=3, scale=3.0), DETOUR)
    z = human.strokes
    plans = np.concatenate([np.repeat(z[:, None], 3, axis=1), np.repeat(z[::-1, None], 4, axis=1)], axis=1)
    flat_costs, flat_errors, flat_end = human.simulate(GOAL, plans)
    _, _, middle = human.simulate(GOAL, plans[:, :3])
    costs, errors, end = human.simulate(GOAL, plans[:, 3:], start=middle)
    np.testing.assert_array_equal(costs, flat_costs)
    np.testing.assert_array_equal(errors, flat_errors)
    for a, b in zip(end, flat_end):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(human.simulate(GOAL, np.repeat(human.candidates[:, None], 2, axis=1))[0],
                                  human.lookahead(GOAL))


def test_a_stalled_human_carries_out_a_two_stroke_plan_that_ends_where_it_predicted(opening_env, decoder_factory,
                                                                                    make_human, monkeypatch):
    opening_env.reset(seed=0, options={"q": robot.HOME_Q, "opening": 0.1, "placement": {"x": 0.62, "y": 0.0,
                                                                                         "yaw": 0.0}})
    human = make_human(opening_env, decoder_factory(opening_env, seed=3, scale=3.0), DETOUR)
    base = opening_env.unwrapped
    searches = []
    simulate = human.simulate
    monkeypatch.setattr(human, "simulate", lambda goal, plans, **kw: searches.append(len(plans)) or
                        simulate(goal, plans, **kw))
    monkeypatch.setattr(human, "lookahead", lambda goal: np.zeros(len(human.candidates)))  # no held z helps
    start_error = abs(base.object_state()[0])
    z, planned = human.decide(SHUT)
    assert searches == [4, 20]  # z1 over the 4 non-zero inputs, then z2 over all 5 from each
    assert np.all(z != 0.0)
    inputs = [z]
    obs = base.observation()
    for step in range(2 * DETOUR.detour):
        if step % DETOUR.replan_every == 0 and step > 0:
            z, cost = human.decide(SHUT)
            assert cost == planned
            inputs.append(z)
        obs, *_ = opening_env.step(human.decoder(z[None], obs)[0])
    assert len(searches) == 2  # the plan runs without looking again
    strokes = DETOUR.detour // DETOUR.replan_every
    assert all(np.array_equal(i, inputs[0]) for i in inputs[:strokes])
    assert all(np.array_equal(i, inputs[strokes]) for i in inputs[strokes:])
    # What the plan predicted (the decoder runs in float32, batched there and one at a time here: contacts make
    # the rounding show in the last digits)
    assert human.cost(base.data, SHUT) == pytest.approx(planned, rel=1e-2)
    assert abs(base.object_state()[0]) < start_error - DETOUR.detour_gain
    human.decide(SHUT)  # the plan is done: a fresh decision
    assert len(searches) > 2


@pytest.mark.parametrize("release", [False, True])
def test_a_human_who_sees_the_goal_reached_mid_plan_lets_go_only_with_detour_release(
        opening_env, decoder_factory, make_human, monkeypatch, release):
    options = {"q": robot.HOME_Q, "placement": {"x": 0.62, "y": 0.0, "yaw": 0.0}}
    opening_env.reset(seed=0, options={**options, "opening": 0.1})
    human = make_human(opening_env, decoder_factory(opening_env, seed=3, scale=3.0),
                       dataclasses.replace(DETOUR, detour_release=release, robot_weight=0.0))  # J: the drawer alone
    lookahead = human.lookahead
    monkeypatch.setattr(human, "lookahead", lambda goal: np.zeros(len(human.candidates)))  # no held z helps
    z, planned = human.decide(SHUT)
    assert np.all(z != 0.0) and human._plan  # a two-stroke plan under way
    monkeypatch.undo()
    assert human.lookahead == lookahead
    opening_env.reset(seed=0, options={**options, "opening": 0.0})  # the drawer is shut: the goal is reached
    assert human.cost(opening_env.unwrapped.data, SHUT) < planned
    nxt, _ = human.decide(SHUT)
    if release:
        assert np.all(nxt == 0.0) and not human._plan  # lets go, the plan given up
    else:
        assert np.array_equal(nxt, z) and human._plan  # carries on past the goal


def test_a_fruitless_two_stroke_search_is_not_repeated_until_the_state_changes(opening_env, decoder_factory,
                                                                              make_human, monkeypatch):
    reset(opening_env)
    human = make_human(opening_env, decoder_factory(opening_env, zero=True), DETOUR)
    searches = []
    simulate = human.simulate
    monkeypatch.setattr(human, "simulate", lambda goal, plans, **kw: searches.append(len(plans)) or
                        simulate(goal, plans, **kw))
    monkeypatch.setattr(human, "lookahead", lambda goal: np.zeros(len(human.candidates)))
    z, _ = human.decide(GOAL)
    assert np.all(z == 0.0) and len(searches) == 2  # nothing moves the drawer: the stick stays released
    human._rest = None  # skip the released-stick shortcut, to look at the search itself
    human.decide(GOAL)
    assert len(searches) == 2
    human.reset()
    human.decide(GOAL)
    assert len(searches) == 4
    opening_env.unwrapped.data.qpos[0] += 0.01  # the arm was moved: worth another look
    human._rest = None
    human.decide(GOAL)
    assert len(searches) == 6


def test_no_two_stroke_search_within_its_gain_of_the_goal(opening_env, decoder_factory, make_human, monkeypatch):
    reset(opening_env)  # the drawer at 0.05
    human = make_human(opening_env, decoder_factory(opening_env, zero=True), DETOUR)
    monkeypatch.setattr(human, "simulate", lambda *a, **k: pytest.fail("searched"))
    monkeypatch.setattr(human, "lookahead", lambda goal: np.zeros(len(human.candidates)))
    z, _ = human.decide(np.array([0.05 + DETOUR.detour_gain / 2]))
    assert np.all(z == 0.0)


def test_decoder_for_another_env_is_refused(opening_env, decoder_factory):
    decoder = decoder_factory(opening_env)
    foreign = Decoder(decoder.net, {**decoder.meta, "env_id": "ula/Pushing-v0"})
    with pytest.raises(ArtifactError):
        SimulatedHuman(opening_env.unwrapped, foreign, HumanConfig())


def test_run_episode(opening_env, decoder_factory, make_human):
    human = make_human(opening_env, decoder_factory(opening_env, seed=2, scale=3.0), HumanConfig(grid=3, horizon=1))
    options = {"q": robot.HOME_Q, "opening": 0.0}
    result = run_episode(opening_env, human, GOAL, options, seed=0)
    assert result["final_error"] >= result["closest_error"] >= 0.0
    traj = np.array(result["trajectory"])
    assert traj.shape == (envs.EPISODE_STEPS + 1, 1)
    assert traj[0, 0] == pytest.approx(0.0)
    dist = np.abs(traj[:, 0] - GOAL[0])
    assert result["final_error"] == pytest.approx(dist[-1])
    assert result["closest_error"] == pytest.approx(dist.min())
    z = np.array(result["z"])
    assert z.shape == (envs.EPISODE_STEPS, 1)
    assert set(np.unique(z)) <= {-1.0, 0.0, 1.0}


def test_episode_effort_counts_what_the_human_did(decoder_factory):
    """Input changes are counted from a released stick; a two-stroke search that found nothing is made once while
    the state stays put (a still arm: every plan ends where it starts)."""
    env = envs.make("opening")
    still = decoder_factory(env, zero=True)
    human = SimulatedHuman(env.unwrapped, still, HumanConfig(grid=3, horizon=1, replan_every=1, detour=2))
    result = run_episode(env, human, GOAL, {"opening": 0.0}, seed=0)
    assert (result["input_changes"], result["searches"], result["detours"]) == (0, 1, 0)
    human.close()
    moving = decoder_factory(env, seed=3, scale=3.0)
    human = SimulatedHuman(env.unwrapped, moving, HumanConfig(grid=3, horizon=2))
    result = run_episode(env, human, GOAL, {"opening": 0.0}, seed=0)
    z = np.array([[0.0]] + result["z"])
    assert result["input_changes"] == int((z[1:] != z[:-1]).sum()) > 0 and result["searches"] == 0
    human.close()
    env.close()


def test_evaluate_with_a_still_arm_measures_the_start_error(decoder_factory):
    env = envs.make("opening")
    decoder = decoder_factory(env, zero=True)
    env.close()
    result = evaluate("opening", decoder, EvalConfig(n_placements=1, human=HumanConfig(grid=3, horizon=1)),
                      progress=False)
    expected = [abs(g[0] - s["opening"]) for s in OPENING.starts for g in OPENING.goals]
    assert result["n"] == len(expected) == 6
    np.testing.assert_allclose(result["final_error"], expected, atol=1e-6)
    np.testing.assert_allclose(result["closest_error"], expected, atol=1e-6)
    assert result["mean_final_error"] == pytest.approx(np.mean(expected), abs=1e-6)
    assert result["std_final_error"] == pytest.approx(np.std(expected, ddof=1), abs=1e-6)
    for episode in result["episodes"]:
        assert set(episode) >= {"placement", "start", "goal", "final_error", "closest_error", "final_state"}


def test_evaluation_on_two_workers_gives_the_same_episodes():
    """Sharing the episodes out among processes changes nothing: each is seeded by its index."""
    decoder = decoders.load(decoders.bundled("ula/Opening-v0"))
    config = EvalConfig(n_placements=1, human=HumanConfig(grid=3, horizon=2))
    one = evaluate("opening", decoder, config, progress=False)
    two = evaluate("opening", decoder, config, progress=False, workers=2)
    assert two == one
    start = [abs(g[0] - s["opening"]) for s in OPENING.starts for g in OPENING.goals]
    assert not np.allclose(one["closest_error"], start)  # the arm did move the drawer: a test of something


def test_evaluation_placements_are_seeded_and_distinct():
    a = placements("opening", 5, seed=123)
    b = placements("opening", 5, seed=123)
    c = placements("opening", 5, seed=124)
    assert a == b and a != c
    assert len({tuple(sorted(p.items())) for p in a}) == 5


def test_eval_config_validation():
    with pytest.raises(ConfigError):
        EvalConfig(n_placements=0)


def _held_inputs_module():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "held_inputs.py"
    spec = importlib.util.spec_from_file_location("held_inputs", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_held_input_search_reports_what_its_best_input_does(opening_env, decoder_factory):
    held = _held_inputs_module()
    options = {"opening": 0.1, "placement": {"x": 0.66, "y": 0.0, "yaw": 0.0}, "q": envs.robot.HOME_Q}
    goal = np.array([0.2])
    still = decoder_factory(opening_env, zero=True)
    closest, _ = held.best_held_input(opening_env, still, options, goal, grid=3, switch_steps=(5,))
    assert closest == pytest.approx(0.1, abs=1e-6)  # nothing moves: the start's distance
    decoder = decoder_factory(opening_env, seed=3, scale=3.0)
    closest, (z1, z2, t1) = held.best_held_input(opening_env, decoder, options, goal, grid=3, switch_steps=(5, 10))
    obs, _ = opening_env.reset(seed=0, options=options)
    replay = []
    for t in range(envs.EPISODE_STEPS):
        z = z1 if t < t1 else z2
        obs, *_ = opening_env.step(decoder(np.array([[z]]), obs)[0])
        replay.append(abs(obs[7] - goal[0]))
    assert closest == pytest.approx(min(replay), abs=1e-12)
