"""The simulated human's exact shortcuts: the same decisions and results, bit for bit, as the reference path.

The reference path (``shortcuts=False``) is today's look-ahead, every row of every step rolled out; the exact one
reuses rows and whole look-aheads only where every input bit is the same. Checked on the committed Opening (1-D
latent) and Pushing (2-D) decoders with a small human that still searches and follows two-stroke plans.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest
from mujoco import rollout

from ula import decoders, envs
from ula.envs import robot
from ula.errors import ConfigError
from ula.evaluate import EvalConfig, _cases, evaluate, evaluate_humans
from ula.human import CONTROL_SPEC, HumanConfig, LookaheadCache, SimulatedHuman, run_episode

COMMITTED = Path(__file__).resolve().parent.parent / "docs" / "results" / "default"
TWO_STROKE = HumanConfig(grid=5, horizon=2, detour=4, threads=1)
GREEDY = dataclasses.replace(TWO_STROKE, detour=0)
CONFIG = EvalConfig(n_placements=1, human=TWO_STROKE)
ENVS = ("opening", "pushing")


def committed_decoder(env: str):
    return decoders.load(COMMITTED / f"{env}_s0" / "ours.pt", env_id=envs.env_id(env))


@pytest.fixture(scope="module")
def reference() -> dict[str, tuple[dict, dict]]:
    """The reference evaluation of each env's committed decoder: (two-stroke, greedy)."""
    out = {}
    for env in ENVS:
        decoder = committed_decoder(env)
        out[env] = tuple(evaluate(env, decoder, dataclasses.replace(CONFIG, human=h), progress=False,
                                  shortcuts=False) for h in (TWO_STROKE, GREEDY))
    return out


def bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a).tobytes()


def test_a_rollout_row_does_not_depend_on_the_other_rows():
    """What the row reuse rests on: ``mujoco.rollout`` runs each row from its own state with the warm-start zeroed,
    so a row's end is the same, bit for bit, alone, among others, or in another order."""
    env = envs.make("opening").unwrapped
    env.reset(seed=0, options={"q": robot.HOME_Q, "opening": 0.05, "placement": {"x": 0.62, "y": 0.0, "yaw": 0.0}})
    rng = np.random.default_rng(1)
    n, steps = 12, env.n_substeps
    states = np.repeat(env.physics_state()[None], n, axis=0)
    states[:, 1:8] += rng.normal(0.0, 0.05, (n, 7))
    ctrl = np.repeat(env.data.ctrl[None], n, axis=0)
    ctrl[:, env.arm_ctrl] = rng.uniform(-0.5, 0.5, (n, 7))
    eq = np.broadcast_to(env.data.eq_active.astype(np.float64), (n, steps, env.model.neq))
    control = np.concatenate([np.repeat(ctrl[:, None], steps, axis=1), eq], axis=2)
    pool = rollout.Rollout(nthread=2)
    scratch = [mujoco.MjData(env.model) for _ in range(2)]
    try:
        full, _ = pool.rollout(env.model, scratch, states, control, nstep=steps, control_spec=CONTROL_SPEC)
        for rows in ([3], [7, 2], list(range(0, n, 3)), list(range(n))[::-1]):
            part, _ = pool.rollout(env.model, scratch, states[rows], control[rows], nstep=steps,
                                   control_spec=CONTROL_SPEC)
            assert bits(part) == bits(full[rows])
    finally:
        pool.close()


def _reset(env) -> None:
    env.reset(seed=0, options={"q": robot.HOME_Q, "opening": 0.05, "placement": {"x": 0.62, "y": 0.0, "yaw": 0.0}})


def _same(a: tuple, b: tuple) -> None:
    costs_a, errors_a, ends_a = a
    costs_b, errors_b, ends_b = b
    assert bits(costs_a) == bits(costs_b) and bits(errors_a) == bits(errors_b)
    assert all(bits(x) == bits(y) for x, y in zip(ends_a, ends_b))


def test_exact_simulate_equals_the_reference_and_reuses_rows_run_from_the_same_state():
    env = envs.make("opening")
    decoder = committed_decoder("opening")
    _reset(env)
    reference = SimulatedHuman(env.unwrapped, decoder, TWO_STROKE, shortcuts=False)
    exact = SimulatedHuman(env.unwrapped, decoder, TWO_STROKE)
    rows = []
    pool = exact._pool.rollout
    exact._pool.rollout = lambda model, data, states, *a, **k: rows.append(len(states)) or pool(model, data, states,
                                                                                                    *a, **k)
    goal = np.array([0.14])
    try:
        z = exact.candidates
        short, long = np.repeat(z[:, None], 3, axis=1), np.repeat(z[:, None], 5, axis=1)
        _same(exact.simulate(goal, short), reference.simulate(goal, short))
        assert rows == [len(z)] * 3
        rows.clear()
        _same(exact.simulate(goal, long), reference.simulate(goal, long))
        assert rows == [len(z)] * 2  # the first 3 steps were run from this state with these very inputs
        _, _, ends = reference.simulate(goal, long)
        start = tuple(np.repeat(x, 2, axis=0) for x in ends)
        again = np.repeat(np.tile(z, (2, 1))[:, None], 3, axis=1)
        _same(exact.simulate(goal, again, start=start), reference.simulate(goal, again, start=start))
        _same(exact.simulate(goal, long), reference.simulate(goal, long))
        env.step(np.full(7, 0.2))  # another state: nothing to reuse, still the same results
        rows.clear()
        _same(exact.simulate(goal, short), reference.simulate(goal, short))
        assert rows == [len(z)] * 3
        for _ in range(3):
            assert all(np.array_equal(a, b) for a, b in zip(exact.decide(goal), reference.decide(goal)))
    finally:
        reference.close()
        exact.close()
        env.close()


def test_the_cache_hands_back_a_lookahead_only_for_the_very_same_inputs():
    env = envs.make("pushing")
    decoder = committed_decoder("pushing")
    base = env.unwrapped
    env.reset(seed=0, options={"q": robot.HOME_Q})
    cache = LookaheadCache(base, decoder)
    first = SimulatedHuman(base, decoder, TWO_STROKE, cache=cache)
    second = SimulatedHuman(base, decoder, GREEDY, cache=cache)
    reference = SimulatedHuman(base, decoder, TWO_STROKE, shortcuts=False)
    far, left = np.array([0.68, 0.0]), np.array([0.52, 0.24])
    try:
        first.lookahead(far)
        assert (cache.hits, cache.misses, len(cache)) == (0, 1, 1)
        # Another human, another goal, the same state: handed back, and J is that goal's
        assert bits(second.lookahead(left)) == bits(reference.lookahead(left))
        assert (cache.hits, cache.misses) == (1, 1)
        base.data.qvel[0] = np.nextafter(base.data.qvel[0], 1.0)  # one bit of one velocity
        assert bits(second.lookahead(left)) == bits(reference.lookahead(left))
        assert (cache.hits, cache.misses) == (1, 2)
        base.model.body_pos[1, 0] += 1e-12  # the model a placement changes
        second.lookahead(left)
        assert cache.misses == 3
        cache.clear()
        assert len(cache) == 0
        with pytest.raises(ConfigError):
            SimulatedHuman(base, committed_decoder("pushing"), GREEDY, cache=cache)  # another decoder object
    finally:
        for human in (first, second, reference):
            human.close()
        env.close()


@pytest.mark.parametrize("env_name", ENVS)
def test_each_shortcut_on_its_own_gives_the_reference_episodes(env_name):
    """Whole episodes (every step's object state and input): the shortcuts within one human (no cache), and with a
    cache shared by the goals of the placement and start, against the reference human."""
    decoder = committed_decoder(env_name)
    env = envs.make(env_name, max_episode_steps=40)
    base = env.unwrapped
    cases = _cases(env_name, CONFIG)[:3]  # one placement and start, three goals
    cache = LookaheadCache(base, decoder)
    humans = {"reference": SimulatedHuman(base, decoder, TWO_STROKE, shortcuts=False),
              "rows": SimulatedHuman(base, decoder, TWO_STROKE),
              "cache": SimulatedHuman(base, decoder, TWO_STROKE, cache=cache)}
    try:
        runs = {name: [run_episode(env, human, goal, {**start, "placement": placement, "q": robot.HOME_Q}, seed=i)
                       for i, (placement, start, goal) in enumerate(cases)] for name, human in humans.items()}
    finally:
        for human in humans.values():
            human.close()
        env.close()
    assert runs["rows"] == runs["reference"]
    assert runs["cache"] == runs["reference"]
    assert cache.hits > 0  # the goals' first look-aheads at least
    assert sum(r["searches"] for r in runs["reference"]) > 0  # two-stroke searches were made: checked too


@pytest.mark.parametrize("env_name", ENVS)
@pytest.mark.parametrize("human", [TWO_STROKE, GREEDY], ids=["two-stroke", "greedy"])
def test_exact_evaluation_is_the_reference_bit_for_bit(reference, env_name, human):
    result = evaluate(env_name, committed_decoder(env_name), dataclasses.replace(CONFIG, human=human),
                      progress=False)
    assert result == reference[env_name][human is GREEDY]


@pytest.mark.parametrize("env_name", ENVS)
def test_both_humans_in_one_pass_give_what_separate_runs_give(reference, env_name):
    two, greedy = reference[env_name]
    assert evaluate_humans(env_name, committed_decoder(env_name), CONFIG, [TWO_STROKE, GREEDY],
                           progress=False) == [two, greedy]
    # Not trivially so: the two-stroke human did follow plans where the greedy one did not.
    assert sum(e["detours"] for e in two["episodes"]) > 0
    assert any(a["final_state"] != b["final_state"] for a, b in zip(two["episodes"], greedy["episodes"]))


def test_evaluate_humans_needs_a_human():
    with pytest.raises(ConfigError):
        evaluate_humans("opening", committed_decoder("opening"), CONFIG, [], progress=False)
