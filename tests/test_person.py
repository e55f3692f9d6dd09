"""The person-like user (ula.person): the table from synthetic holds and from a practice on a hand-built decoder,
the decision rule on a fake variable, and one real episode on Opening with the shipped decoder."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from ula import envs
from ula.decoders import bundled, load
from ula.errors import ArtifactError, ConfigError, UlaError
from ula.person import (
    HoldRecord,
    Limits,
    PersonConfig,
    PersonLikeUser,
    Practice,
    Rule,
    UserState,
    _Hand,
    decide,
    learn,
    limits,
    run_episode,
    study_participant,
)
from ula.study.participants import population
from ula.study.simulate import SimulatedStudy
from ula.teleop.devices import StickConfig
from ula.usability import inputs

EDGES = [0.0, 0.05, 0.1, 0.15, 0.2, 0.25]
DEAD = 0.0025
RULE = Rule(tolerance=0.0075, resume=0.015, progress=DEAD, lag_steps=6, patience_steps=20, period=3)
HUMAN_KEYS = {"final_error", "closest_error", "trajectory", "z", "input_changes", "searches", "detours", "off_table"}


def hold(x0: float, v: float, onset: int = 0, steps: int = 25) -> np.ndarray:
    """A drawer at ``x0`` that stands still for ``onset`` steps, then moves ``v`` per step (within its travel)."""
    t = np.maximum(np.arange(steps + 1) - onset, 0)
    return np.clip(x0 + v * t, 0.0, 0.25)[:, None]


def drawer_table(plus: float = 0.005, minus: float = -0.005, half: float = 0.5, reach: int = 5) -> Practice:
    """The table of a well-behaved drawer decoder: +1 opens at ``plus`` per step, -1 closes, halves at ``half`` of
    that, each after ``reach`` steps from a reset, everywhere."""
    speeds = [plus, minus, half * plus, half * minus]
    records = [HoldRecord(i, hold(x0, v, onset=reach if first else 0), first)
               for i, v in enumerate(speeds) for x0 in (0.0, 0.06, 0.125, 0.19) for first in (True, False)]
    return learn(records, inputs(1), EDGES, 0.25, DEAD, min_samples=5)


def test_learn_reads_rates_reach_and_regions_from_holds():
    records = [HoldRecord(0, hold(0.0, 0.004, onset=6), True), HoldRecord(0, hold(0.1, 0.004), False),
               HoldRecord(1, hold(0.2, -0.003, onset=3), True), HoldRecord(2, hold(0.02, 0.0), True),
               HoldRecord(3, hold(0.02, 0.0), False)]
    table = learn(records, inputs(1), EDGES, 0.25, DEAD, min_samples=5)
    assert table.directions == 2 and table.latent_dim == 1 and table.hold_steps == 25
    # The first step after which the drawer is away from where it was, from resets only; +0.5 never moved it.
    assert table.reach_steps[:3] == [7.0, 4.0, None]
    assert table.reach(2) == 25.0  # waited a whole hold and saw nothing
    assert table.moved == [1.0, 1.0, 0.0, 0.0] and table.holds == [2, 1, 1, 1]
    assert table.rate[0][0] == pytest.approx([0.004])  # once it moved, +1 opened at 4 mm per step
    assert table.rate[0][2] == pytest.approx([0.0])  # +0.5 stood still in the first region throughout
    assert table.speed[0] == pytest.approx(0.004) and table.speed[2] == 0.0
    assert table.rate[4][0] is None and table.samples[4][0] == 0  # +1 never got past 0.2 m
    assert table.rates(np.array([0.22]))[0] == pytest.approx(table.overall[0])  # so the overall rate stands in
    assert table.region(np.array([-1.0])) == 0 and table.region(np.array([9.0])) == 4
    back = Practice.from_dict(json.loads(json.dumps(table.to_dict())))
    assert back == table
    with pytest.raises(ArtifactError):
        Practice.from_dict({"format": "something else"})
    assert issubclass(ArtifactError, UlaError)


def test_practice_on_a_hand_built_decoder_is_a_deterministic_json_table(opening_env, decoder_factory):
    decoder = decoder_factory(opening_env)
    config = PersonConfig(practice_s=20.0, hold_s=2.5)
    table = PersonLikeUser(config).practice("opening", decoder)
    assert table.steps == 200 and table.resets == 2 and sum(table.holds) == 8 and table.holds == [2, 2, 2, 2]
    assert table.placement_seed == 1_600_000 and table.edges == pytest.approx(EDGES)
    assert len(table.rate) == 5 and all(len(row) == 4 for row in table.rate)
    assert Practice.from_dict(json.loads(json.dumps(table.to_dict()))) == table
    assert PersonLikeUser(config).practice("opening", decoder) == table  # the same seed, the same table
    assert table.env == "opening" and all(0.0 <= m <= 1.0 for m in table.moved)


def test_releases_within_tolerance_and_stays_released_until_past_resume():
    table = drawer_table()
    z, state = decide(np.array([0.135]), np.array([0.14]), table, UserState(), RULE)
    assert z.tolist() == [0.0] and state.settled
    z, state = decide(np.array([0.128]), np.array([0.14]), table, state, RULE)  # 1.2 cm off: close enough
    assert z.tolist() == [0.0] and state.settled
    z, state = decide(np.array([0.10]), np.array([0.14]), table, state, RULE)  # 4 cm off: pushes again
    assert z.tolist() == [1.0] and not state.settled


def test_picks_the_input_that_moves_toward_the_goal_at_full_deflection_far_and_half_near():
    table = drawer_table()
    assert decide(np.array([0.02]), np.array([0.22]), table, UserState(), RULE)[0].tolist() == [1.0]
    assert decide(np.array([0.22]), np.array([0.02]), table, UserState(), RULE)[0].tolist() == [-1.0]
    # 2 cm to go at 5 mm per step with a 6-step lag would pass the goal: half deflection.
    assert decide(np.array([0.12]), np.array([0.14]), table, UserState(), RULE)[0].tolist() == [0.5]
    assert decide(np.array([0.16]), np.array([0.14]), table, UserState(), RULE)[0].tolist() == [-0.5]
    # A folded decoder: the table says -1 opens in this region, and the user believes it.
    folded = drawer_table(plus=-0.005, minus=0.005)
    assert decide(np.array([0.02]), np.array([0.22]), folded, UserState(), RULE)[0].tolist() == [-1.0]


def test_reverses_on_overshoot():
    table = drawer_table()
    z, state = decide(np.array([0.02]), np.array([0.14]), table, UserState(), RULE)
    assert z.tolist() == [1.0]
    z, state = decide(np.array([0.09]), np.array([0.14]), table, state, RULE)
    assert z.tolist() == [1.0]
    z, state = decide(np.array([0.19]), np.array([0.14]), table, state, RULE)  # past the goal
    assert z.tolist() == [-1.0] and state.switches == 0 and state.choice == 1


def test_tries_the_next_best_input_when_the_chosen_one_does_not_move_the_variable():
    table = drawer_table(half=0.8)  # +0.5 opens too, a little slower than +1
    state = UserState()
    pushed = []
    for _ in range(20):  # the drawer never moves
        z, state = decide(np.array([0.02]), np.array([0.22]), table, state, RULE)
        pushed.append(z[0])
    # +1 is held through the lag (6 steps), its reach time (6) and the patience (20), then +0.5 is tried.
    assert table.reach(0) == 6.0
    first_switch = pushed.index(0.5)
    assert first_switch == math.ceil((6 + 6 + 20) / RULE.period) and set(pushed[:first_switch]) == {1.0}
    assert state.switches == 1 and state.excluded == frozenset({0})


def test_gives_up_an_input_that_takes_the_variable_the_wrong_way():
    table = drawer_table()
    z, state = decide(np.array([0.10]), np.array([0.22]), table, UserState(), RULE)
    for x in (0.10, 0.10, 0.10, 0.09, 0.07):  # the lag passes, then the drawer closes under "+1"
        z, state = decide(np.array([x]), np.array([0.22]), table, state, RULE)
    assert state.switches == 1 and state.excluded == frozenset({0}) and z.tolist() == [0.5]


def test_two_dimensional_goal_picks_the_direction_along_it():
    moves = inputs(2)
    v = {0: (0.004, 0.0), 1: (-0.004, 0.0), 2: (0.0, 0.004), 3: (0.0, -0.004)}
    records = []
    for i in range(8):
        vx, vy = np.array(v[i % 4]) * (1.0 if i < 4 else 0.5)
        t = np.arange(26)[:, None]
        records.append(HoldRecord(i, np.array([0.5, 0.0]) + t * np.array([vx, vy]), True))
    table = learn(records, moves, None, 0.5, 0.005, min_samples=5)
    assert table.rate[0][2] == pytest.approx([0.0, 0.004])
    rule = dataclasses.replace(RULE, tolerance=0.015, resume=0.03)
    z, _ = decide(np.array([0.5, 0.0]), np.array([0.52, 0.24]), table, UserState(), rule)
    assert z.tolist() == [0.0, 1.0]  # mostly +y
    z, _ = decide(np.array([0.5, 0.0]), np.array([0.30, -0.02]), table, UserState(), rule)
    assert z.tolist() == [-1.0, 0.0]


def test_the_limits_are_the_study_participants():
    study = SimulatedStudy()
    people = population(study.design.participants, study.seed)
    median = limits(PersonConfig(), 0.1)
    assert median.noise == pytest.approx(float(np.median([p.noise for p in people])))
    assert min(p.reaction_steps for p in people) <= median.reaction_steps <= max(p.reaction_steps for p in people)
    p3 = limits(PersonConfig(participant="P03"), 0.1)
    assert (p3.reaction_steps, p3.replan_steps, p3.noise) == (people[2].reaction_steps, people[2].replan_steps,
                                                             people[2].noise)
    assert limits(PersonConfig(reaction_s=0.5, replan_s=0.1, noise=0.0), 0.1) == Limits(5, 1, 0.0)
    with pytest.raises(ConfigError, match="participant"):
        study_participant("P99")
    with pytest.raises(ConfigError, match="reaction_s"):
        limits(PersonConfig(reaction_s=0.25), 0.1)
    with pytest.raises(ConfigError, match="tolerance"):
        PersonConfig(tolerance=0.0)


def test_the_hand_acts_late_holds_between_decisions_and_has_a_deadband():
    hand = _Hand(Limits(reaction_steps=2, replan_steps=3, noise=0.0), StickConfig(deadband=0.1), 1,
                 np.random.default_rng(0))
    wanted = iter([[1.0], [0.05], [-0.5]])
    read = [hand.tick(k, lambda: next(wanted)) for k in range(9)]
    # Decisions at steps 0, 3, 6 reach the stick 2 steps late; 0.05 lies within the deadband and reads as zero.
    assert [z.tolist() for z, _ in read] == [[0.0], [0.0], [1.0], [1.0], [1.0], [0.0], [0.0], [0.0], [-0.5]]
    assert [m.tolist() for _, m in read][5] == [0.05]  # what the person meant, before the deadband
    noisy = _Hand(Limits(0, 1, 0.1), StickConfig(), 2, np.random.default_rng(0))
    assert noisy.tick(0, lambda: [0.0, 0.0])[0].tolist() == [0.0, 0.0]  # a released stick has no noise
    assert noisy.tick(1, lambda: [1.0, 0.0])[0].tolist() != [1.0, 0.0]


def test_a_real_episode_on_opening_returns_the_simulated_humans_keys():
    decoder = load(bundled("ula/Opening-v0"))
    user = PersonLikeUser(PersonConfig(practice_s=30.0))
    table = user.practice("opening", decoder)
    env = envs.make("opening")
    try:
        options = {"opening": 0.125, "placement": env.unwrapped.sample_placement(np.random.default_rng(0)),
                   "q": envs.robot.HOME_Q}
        result = run_episode(env, user, np.array([0.06]), options, seed=5)
        again = run_episode(env, user, np.array([0.06]), options, seed=5)
    finally:
        env.close()
    assert HUMAN_KEYS <= set(result) and result["searches"] == result["detours"] == 0
    assert len(result["trajectory"]) == envs.EPISODE_STEPS + 1 and len(result["z"]) == envs.EPISODE_STEPS
    assert result["closest_error"] <= result["final_error"]
    assert result["trajectory"][0] == pytest.approx([0.125], abs=1e-3)
    assert result == again  # deterministic given the seed
    fresh = PersonLikeUser(PersonConfig(practice_s=30.0))
    fresh.use(Practice.from_dict(json.loads(json.dumps(table.to_dict()))), decoder)
    env = envs.make("opening")
    try:
        assert run_episode(env, fresh, np.array([0.06]), options, seed=5) == result  # a table read back drives alike
    finally:
        env.close()


def test_ula_eval_with_the_person_like_user(tmp_path, capsys):
    """``ula eval --human person``: practice, then the evaluation's episodes, written beside the planner's."""
    import json

    from ula.cli import main
    from ula.decoders import bundled

    shipped = bundled("ula/Opening-v0")
    assert main(["eval", "opening", "--decoder", str(shipped), "--preset", "quick", "--eval.n-placements", "1",
                 "--human", "person", "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / f"eval_{shipped.stem}_1000000_person.json").read_text())
    assert result["human"] == "person" and result["n"] == 6 and result["person"]["practice_s"] == 20.0
    assert result["practice"]["inputs"] and result["mean_searches"] == 0.0
    assert main(["eval", "opening", "--decoder", str(shipped), "--preset", "quick", "--eval.n-placements", "1",
                 "--human", "greedy", "--out", str(tmp_path)]) == 0
    greedy = json.loads((tmp_path / f"eval_{shipped.stem}_1000000_greedy.json").read_text())
    assert greedy["eval"]["human"]["detour"] == 0 and greedy["mean_detours"] == 0.0
