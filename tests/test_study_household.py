"""The household study trial: subtask goals, the coach of a latent-action participant, the toggle and gripper
presses, and an End-Effector participant doing the whole task through the teleop loop."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from ula import envs
from ula.envs import household, robot
from ula.errors import ConfigError
from ula.human import HumanConfig, Objective, SimulatedHuman
from ula.study import analyze
from ula.study.design import StudyDesign, schedule
from ula.study.household import CARRY, FIRST, PULL_GOAL, HouseholdCoach, grasp_space
from ula.study.participants import Aim, LatentParticipant, SubtaskSequence, population
from ula.study.simulate import SimulatedStudy, run_trial, trial_scene, trial_task
from ula.teleop.devices import Action, StickConfig
from ula.teleop.session_log import read_log


@pytest.fixture()
def env():
    e = envs.make("household").unwrapped
    yield e
    e.close()


def move(base, name: str, xy) -> None:
    adr = base.model.joint(name).qposadr[0]
    base.data.qpos[adr:adr + 2] = xy
    mujoco.mj_forward(base.model, base.data)


def test_subtasks_count_only_in_order():
    goals = SubtaskSequence("abc")
    done = {"a": False, "b": True, "c": False}
    assert not goals.update(np.zeros(3), {"subtasks": done}) and goals.current == "a"  # b before a does not count
    done["a"] = True
    assert not goals.update(np.zeros(3), {"subtasks": done}) and goals.current == "c" and goals.reached == 2
    assert not goals.update(np.zeros(3), {})  # a backend that sees no objects reports nothing
    done["c"] = True
    assert goals.update(np.zeros(3), {"subtasks": done}) and goals.current is None


def test_household_trial_is_the_five_subtasks_with_the_placement_of_its_seed(env):
    task = trial_task("household")
    options, goals = trial_scene(env, task, placement_seed=7)
    assert isinstance(goals, SubtaskSequence) and goals.goals == list(household.SUBTASKS) and task.spaces == 2
    assert options["placement"] == env.sample_placement(np.random.default_rng(7))
    with pytest.raises(ConfigError, match="2 --decoder"):
        SimulatedStudy(env="household", decoders=("one.pt",))


def test_coach_walks_the_steps_of_the_task(env):
    env.reset(seed=3, options={"placement": env.sample_placement(np.random.default_rng(3))})
    coach, goals = HouseholdCoach(env), SubtaskSequence(household.SUBTASKS)
    p = env.placement
    aim = coach(goals)
    assert aim.label == "a clutter1" and aim.space == FIRST and aim.objective.site == "clutter1"
    away = 1.0 if p["clutter1_x"] >= p["bowl_x"] else -1.0
    np.testing.assert_allclose(aim.goal, [p["clutter1_x"] + away * 0.13, p["clutter1_y"]])
    move(env, "clutter1", (p["clutter1_x"] + 0.12 * away, p["clutter1_y"]))  # cleared: on to the second cube
    assert coach(goals).label == "a clutter2"
    goals.reached = 1
    aim = coach(goals)
    assert aim.objective == Objective(("bowl_y",), site="bowl") and aim.goal[0] == PULL_GOAL
    goals.reached = 2  # c, the cup on the table: the fingertips to its grasp site, nothing pressed while open
    aim = coach(goals)
    assert aim.label == "grasp" and aim.objective.site == "cup_grasp" and aim.press == () and aim.space == FIRST
    env.set_gripper(False)
    assert coach(goals).press == (Action.GRIPPER,)  # closed away from the cup: opened first


def test_coach_grasps_when_near_then_carries_in_the_second_space(env):
    env.reset(seed=3, options={"cup_held": True, "q": robot.HOME_Q})
    coach, goals = HouseholdCoach(env), SubtaskSequence(household.SUBTASKS)
    goals.reached = 2
    aim = coach(goals)
    assert env.held and aim.label == "lift" and aim.space == CARRY and aim.objective.entries == ("cup_z",)
    goals.reached = 3
    assert coach(goals).label in ("over bowl", "pour") and coach(goals).space == CARRY
    goals.reached = 4
    aim = coach(goals)
    assert aim.label == "over bin" and aim.press == ()  # far from the bin: carry, do not let go
    env.data.eq_active[env.model.equality("grasp").id] = 0  # the cup slips out at the grasp site
    env.set_gripper(True)
    assert not env.held and env.grasp_distance() < household.GRASP_RADIUS
    aim = coach(goals)
    assert aim.label == "grasp" and aim.press == (Action.GRIPPER,) and aim.space == FIRST  # grasp again


def test_the_grasp_is_reached_in_the_cup_space_where_there_is_one(env, decoder_factory):
    first = decoder_factory(envs.make("household").unwrapped, latent_dim=2)
    carry = decoder_factory(envs.make("household-carry").unwrapped, latent_dim=2)
    cup = decoder_factory(envs.make("household-cup").unwrapped, latent_dim=2)
    assert grasp_space([first, carry]) == FIRST and grasp_space([first, cup]) == CARRY
    assert grasp_space([cup, first]) == FIRST  # the toggle order decides: the cup space is the second
    env.reset(seed=3)
    goals = SubtaskSequence(household.SUBTASKS)
    goals.reached = 2
    aim = HouseholdCoach(env, grasp_space([first, cup]))(goals)
    assert aim.label == "grasp" and aim.space == CARRY and aim.objective.site == "cup_grasp"


def test_human_objective_measures_the_hand_at_a_site_and_defaults_to_the_env_error(env, decoder_factory):
    env.reset(seed=3)
    human = SimulatedHuman(env, decoder_factory(env, latent_dim=2), HumanConfig(grid=3, horizon=1))
    try:
        data, goal = env.data, np.array([-0.2])
        bowl_y = env.object_state()[env.object_names.index("bowl_y")]
        assert human.cost(data, goal) == pytest.approx((bowl_y + 0.2) ** 2 + 0.1 * env.ee_to_object() ** 2)
        human.aim(Objective((), site="cup_grasp", offset=(0.0, 0.0, 0.02), reach_weight=1.0))
        site = data.site_xpos[env.model.site("cup_grasp").id] + [0.0, 0.0, 0.02]
        reach = np.linalg.norm(site - env.ee_position())
        assert human.cost(data, np.zeros(0)) == pytest.approx(reach ** 2)
        assert human.distance(data, np.zeros(0)) == pytest.approx(reach)  # no object entries: the hand's distance
    finally:
        human.close()


def test_latent_participant_presses_what_its_coach_says_then_toggles_to_its_space(env, decoder_factory):
    env.reset(seed=3)
    decoders = [decoder_factory(env, latent_dim=2, seed=s) for s in (0, 1)]
    aims = [Aim(np.zeros(0), press=(Action.GRIPPER,)), Aim(np.array([-0.2]), space=1), Aim(np.array([-0.2]), space=1)]
    person = LatentParticipant(population(1)[0], env, SubtaskSequence("ab"), StickConfig(), 0, decoders,
                               HumanConfig(grid=3, horizon=1), coach=lambda goals: aims.pop(0))
    try:
        stick, presses = person.decide()
        assert presses == (Action.GRIPPER,) and not np.any(stick) and person.space == 0
        stick, presses = person.decide()
        assert presses == (Action.TOGGLE,) and person.space == 1 and not np.any(stick)
        stick, presses = person.decide()  # now it drives the second decoder
        assert presses == () and person.humans[1].objective == Objective() and stick.shape == (2,)
    finally:
        person.close()


def test_an_end_effector_participant_does_the_household_task(tmp_path):
    study = SimulatedStudy(env="household", design=StudyDesign(participants=1, trials=1, trial_s=300))
    trial = next(t for t in schedule(study.design, 0) if t.condition == "end-effector")
    path = run_trial(study, population(1)[0], 0, trial, tmp_path / "trial.jsonl")
    header, steps, end = read_log(path)
    assert end["reason"] == "completed", f"not finished in {len(steps)} steps: {steps[-1]['info']['subtasks']}"
    assert header["subtasks"] == list(household.SUBTASKS)
    presses = [t for s in steps for t in s["toggles"]]
    assert presses.count("gripper") >= 3 and presses.count("toggle") >= 2  # close, open, grasp (and let go)
    latched = [sum(s["info"]["subtasks"].values()) for s in steps]
    assert latched == sorted(latched) and latched[-1] >= 4  # the last, e, completes the trial
    result = analyze.trial_results([path])[0]
    assert result.completed and result.subtasks == 5 and result.off_table == 0
