"""Household: interface, placements, the weld grasp, the subtask detectors and success."""

from __future__ import annotations

import warnings

import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from helpers import random_rollout

from ula import envs
from ula.envs import household, robot
from ula.envs.arm import ArmKinematics, rotation_error
from ula.human import HumanConfig, SimulatedHuman

OBS = {n: 7 + i for i, n in enumerate(household.HouseholdEnv.object_names)}


@pytest.fixture(scope="module")
def env():
    e = envs.make("household")
    yield e
    e.close()


def set_free(base, name: str, pos, quat=(1.0, 0.0, 0.0, 0.0)) -> None:
    adr = base.model.joint(name).qposadr[0]
    base.data.qpos[adr:adr + 7] = (*pos, *quat)
    base.data.qvel[base.model.joint(name).dofadr[0]:][:6] = 0.0


def forward_info(base) -> dict:
    mujoco.mj_forward(base.model, base.data)
    return base.info()


# ----- interface, placements -----
def test_check_env_and_registry_entry():
    env = envs.make("household")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    task = envs.TASKS["household"]
    assert env.spec.id == "ula/Household-v0" and env.unwrapped.latent_dim == 2 and task.comparison == ""
    assert "household" not in envs.registry.in_comparison("main") + envs.registry.in_comparison("followup")
    obs, info = env.reset(seed=0)
    assert set(info["subtasks"]) == set("abcde") and not any(info["subtasks"].values()) and not info["success"]
    assert obs[OBS["held"]] == 0.0 and obs[OBS["tilt"]] < 0.01 and abs(obs[OBS["cup_z"]]) < 1e-3
    env.close()


def test_seeded_reset_is_deterministic(env):
    a = random_rollout(env, seed=4, n_steps=10)
    other = envs.make("household")
    np.testing.assert_array_equal(a, random_rollout(other, seed=4, n_steps=10))
    other.close()


def test_placements_differ_between_seeds_keep_objects_apart_and_are_honoured(env):
    base = env.unwrapped
    seen = set()
    for seed in range(15):
        obs, _ = env.reset(seed=seed)
        p = base.placement
        seen.add(tuple(sorted(p.items())))
        xy = {n: np.array([p[f"{n}_x"], p[f"{n}_y"]]) for n in household.FOOTPRINT}
        for i, a in enumerate(household.FOOTPRINT):
            for b in list(household.FOOTPRINT)[i + 1:]:
                gap = household.FOOTPRINT[a] + household.FOOTPRINT[b] + household.MIN_GAP
                assert np.linalg.norm(xy[a] - xy[b]) >= gap, (seed, a, b)
        for name in ("clutter1", "clutter2", "bowl", "cup", "bin"):  # the objects stand where the placement says
            np.testing.assert_allclose(base.data.xpos[base.model.body(name).id][:2], xy[name], atol=1e-9)
    assert len(seen) == 15
    placement = dict(base.placement)
    obs, _ = env.reset(seed=99, options={"placement": placement})
    assert base.placement == placement and obs[OBS["bin_x"]] == pytest.approx(placement["bin_x"])


@pytest.mark.parametrize("options", [{}, {"cup_held": True}])
def test_random_actions_raise_no_mujoco_warning(env, options):
    base = env.unwrapped
    for seed in (0, 1):
        random_rollout(env, seed=seed, n_steps=20, options=options)
        assert base.data.warning.number.sum() == 0
        assert env.observation_space.contains(base.observation())


# ----- the grasp -----
def move_to(env, kin, target: np.ndarray, steps: int) -> dict:
    info = {}
    for _ in range(steps):
        pos, rot = kin.pose()
        twist = np.concatenate([np.clip(2.0 * (target - pos), -0.15, 0.15), 2.0 * rotation_error(kin.home_rot, rot)])
        *_, info = env.step(kin.resolved_rate(twist))
    return info


def test_weld_grasp_holds_lifts_and_releases_the_cup(env):
    base = env.unwrapped
    env.reset(seed=1)
    kin = ArmKinematics(base)
    grasp = base.data.site_xpos[base.model.site("cup_grasp").id].copy()
    q = kin.ik((grasp + [0.0, 0.0, 0.08], kin.home_rot), robot.HOME_Q, np.ones(7), robot.HOME_Q, iters=100)
    env.reset(seed=1, options={"q": q})
    move_to(env, kin, grasp, 8)  # down onto the cup, gripper open: the fingers pass either side of it
    assert base.grasp_distance() < household.GRASP_RADIUS and not base.held
    base.set_gripper(False)
    obs, *_ = env.step(np.zeros(7))
    assert base.held and obs[OBS["held"]] == 1.0
    info = move_to(env, kin, grasp + [0.0, 0.0, 0.12], 10)
    obs = base.observation()
    assert obs[OBS["cup_z"]] > household.LIFTED and info["subtasks"]["c"] and not info["success"]
    assert base.grasp_distance() < household.GRASP_RADIUS  # it came along, in the hand
    base.set_gripper(True)
    env.step(np.zeros(7))
    assert not base.held
    for _ in range(10):
        obs, *_, info = env.step(np.zeros(7))
    assert abs(obs[OBS["cup_z"]]) < 2e-3 and info["subtasks"]["c"]  # back on the table; c stays latched
    assert info["warnings"] == 0


def test_cup_env_closes_the_gripper_at_the_grasp_and_its_reach_term_does_not_jump():
    """The pre-training scene of the cup's space: its gripper closes where a person would press and keeps the cup;
    the reach term runs hand -> cup -> bowl or bin, so the grasp does not change it by more than the grasp radius."""
    env = envs.make("household-cup")
    base = env.unwrapped
    assert envs.registry.drives("ula/HouseholdCup-v0", "ula/Household-v0")
    assert base.object_names == household.HouseholdEnv.object_names
    starts = set()
    for seed in range(12):  # both starts, both scenes, and the same ones again for the same seed
        env.reset(seed=seed)
        starts.add((base.held, base.data.qpos[base.model.joint("bowl").qposadr[0] + 1] == household.PULLED_Y))
        held = base.held
        env.reset(seed=seed)
        assert base.held == held
    assert len(starts) == 4
    env.reset(seed=1, options={"cup_held": False, "after_ab": True})
    bowl_y = base.data.xpos[base.model.body("bowl").id][1]
    assert not base.held and bowl_y == pytest.approx(household.PULLED_Y)
    assert all(moved == pytest.approx(household.SHIFT) for moved in base.clutter_moved().values())
    kin = ArmKinematics(base)
    grasp = base.data.site_xpos[base.model.site("cup_grasp").id].copy()
    q = kin.ik((grasp + [0.0, 0.0, 0.08], kin.home_rot), robot.HOME_Q, np.ones(7), robot.HOME_Q, iters=100)
    env.reset(seed=1, options={"q": q, "cup_held": False, "after_ab": True})
    pour_at = base.data.site_xpos[base.model.site("bowl").id] + household.POUR_AT  # the bowl as it stood
    reach = []
    for _ in range(12):  # down onto the cup: nothing pressed, the gripper closes by itself
        move_to(env, kin, grasp, 1)
        reach.append(base.ee_to_object())
        if base.held:
            break
        assert base.gripper_open and base.grasp_distance() > household.GRASP_RADIUS - 0.01
    assert base.held and not base.gripper_open
    weld = base.model.equality("grasp").id
    base.data.eq_active[weld] = 0
    free = base.ee_to_object()  # the same state, the cup not yet held: the grasp changes the term by the
    base.data.eq_active[weld] = 1  # fingertips' distance to the grasp site, within the grasp radius
    assert free - reach[-1] == pytest.approx(base.grasp_distance()) and base.grasp_distance() <= household.GRASP_RADIUS
    mouth = base.data.site_xpos[base.model.site("cup_mouth").id]
    assert not base.poured and reach[-1] == pytest.approx(np.linalg.norm(pour_at - mouth))
    info = move_to(env, kin, grasp + [0.0, 0.0, 0.12], 10)
    assert base.held and base.observation()[OBS["cup_z"]] > household.LIFTED and info["warnings"] == 0
    env.close()


def test_cup_env_reach_term_turns_to_the_bin_once_the_cup_has_poured():
    """Mouth -> over the bowl until the held cup pours (the bowl need not be pulled), base -> over the bin from then
    on in the episode, upright again or let go (then with the hand -> cup leg again); a new episode starts over."""
    env = envs.make("household-cup")
    base = env.unwrapped
    env.reset(seed=4, options={"cup_held": True, "after_ab": False})
    site = {n: base.model.site(n).id for n in ("bowl", "bin", "cup_grasp", "cup_mouth")}
    at = lambda name: base.data.site_xpos[site[name]].copy()
    start = at("bowl") + household.POUR_AT  # where the bowl stood at the reset: pushing it moves no target
    over_bowl = lambda: np.linalg.norm(start - at("cup_mouth"))
    cup = base.model.body("cup").id
    over_bin = lambda: np.linalg.norm(at("bin") + household.DROP_AT - base.data.xpos[cup])
    hand = lambda: np.linalg.norm(at("cup_grasp") - base.ee_position())
    assert base.held and not base.poured
    for tilt, offset in ((95, (0.01, 0.0, 0.04)), (115, (0.07, 0.0, 0.05))):  # not yet a pour
        set_free(base, "cup", *pour_pose(base, np.deg2rad(tilt), offset))
        forward_info(base)
        assert not base.poured and base.ee_to_object() == pytest.approx(over_bowl()) and over_bowl() > 0.01
    set_free(base, "bowl", (base.placement["bowl_x"] - 0.1, base.placement["bowl_y"], 0.0))
    forward_info(base)
    assert base.ee_to_object() == pytest.approx(over_bowl())  # the bowl pushed away: the point stays
    set_free(base, "bowl", (base.placement["bowl_x"], base.placement["bowl_y"], 0.0))
    set_free(base, "cup", *pour_pose(base, np.deg2rad(115), (0.02, 0.0, 0.03)))
    forward_info(base)
    assert base.poured and not base.info()["subtasks"]["d"]  # the bowl is not pulled: no d, but a pour
    set_free(base, "cup", (0.5, 0.0, 0.2))  # upright again, then let go: the bin stays the goal
    forward_info(base)
    assert base.ee_to_object() == pytest.approx(over_bin())
    base.data.eq_active[base.model.equality("grasp").id] = 0
    forward_info(base)
    assert base.poured and base.ee_to_object() == pytest.approx(over_bin() + hand()) and hand() > 0.01
    env.reset(seed=4, options={"cup_held": False, "after_ab": False})  # the same placement, the cup on the table
    assert not base.poured and base.ee_to_object() == pytest.approx(over_bowl() + hand())
    env.close()


def cup_touches_bowl(base) -> bool:
    mujoco.mj_forward(base.model, base.data)
    pair = {base.model.body("cup").id, base.model.body("bowl").id}
    body = base.model.geom_bodyid
    return any({body[c.geom1], body[c.geom2]} == pair for c in base.data.contact[:base.data.ncon])


def test_the_pour_point_keeps_the_cup_clear_of_the_bowl_upright_and_tilted(env):
    """With the mouth at the pour point, anywhere within the pour's radius, the cup touches nothing of the bowl
    from upright to past the pour's tilt (lower, the upright cup stands in the bowl's wall); the evaluation goals
    of the cup's spaces are that point."""
    base = env.unwrapped
    env.reset(seed=0)
    assert not cup_touches_bowl(base)
    for dx in (-0.04, 0.0, 0.04):
        for tilt in np.deg2rad([0.0, 30.0, 60.0, 90.0, 110.0]):
            set_free(base, "cup", *pour_pose(base, tilt, household.POUR_AT + [dx, 0.0, 0.0]))
            assert not cup_touches_bowl(base), (dx, np.rad2deg(tilt))
    set_free(base, "cup", *pour_pose(base, 0.0, household.POUR_AT - [0.0, 0.0, 0.10]))  # the check can fail
    assert cup_touches_bowl(base)
    for name in ("household-carry", "household-cup"):
        assert envs.TASKS[name].goals == (tuple(household.POUR_AT),)


def test_closing_away_from_the_cup_then_touching_it_does_not_grasp(env):
    base = env.unwrapped
    env.reset(seed=1, options={"gripper_open": False})
    assert not base.gripper_open and not base.held
    kin = ArmKinematics(base)
    grasp = base.data.site_xpos[base.model.site("cup_grasp").id].copy()
    q = kin.ik((grasp, kin.home_rot), robot.HOME_Q, np.ones(7), robot.HOME_Q, iters=100)
    env.reset(seed=1, options={"q": q, "gripper_open": False})  # closed fingers at the cup: no closing command
    env.step(np.zeros(7))
    assert not base.held


def test_cup_held_start_keeps_the_cup_in_the_hand_and_the_lookahead_agrees(env, decoder_factory):
    base = env.unwrapped
    obs, _ = env.reset(seed=2, options={"cup_held": True, "q": robot.HOME_Q})
    assert base.held and not base.gripper_open and base.grasp_distance() < 1e-6
    assert obs[OBS["tilt"]] < 0.01  # upright in the hand pointing down
    human = SimulatedHuman(base, decoder_factory(env, latent_dim=2, zero=True), HumanConfig(grid=3, horizon=2))
    try:
        _, _, (_, ahead, _) = human.simulate(np.zeros(1), np.zeros((1, 20, 2)))
    finally:
        human.close()
    z0 = obs[OBS["cup_z"]]
    for _ in range(20):
        obs, *_ = env.step(np.zeros(7))
    assert base.held and abs(obs[OBS["cup_z"]] - z0) < 1e-3  # 2 s: the weld holds it
    # The look-ahead ran with the weld on too (its physics state does not carry it): the same 2 s.
    assert abs(ahead[0, OBS["cup_z"]] - obs[OBS["cup_z"]]) < 1e-4


# ----- the subtask detectors, on constructed states -----
def pour_pose(base, tilt: float, offset=(0.0, 0.0, 0.05)) -> tuple[np.ndarray, np.ndarray]:
    """The cup's base pose with its axis tilted by ``tilt`` about x and its mouth ``offset`` from the bowl's rim."""
    mujoco.mj_kinematics(base.model, base.data)
    quat = np.array([np.cos(tilt / 2), np.sin(tilt / 2), 0.0, 0.0])
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    mouth = base.data.site_xpos[base.model.site("bowl").id] + offset
    return mouth - mat.reshape(3, 3)[:, 2] * 0.10, quat


def pulled_bowl(base, margin: float = 0.02) -> None:
    """Slide the bowl ``margin`` m into the user's zone (negative: short of it)."""
    set_free(base, "bowl", (base.placement["bowl_x"], household.USER_EDGE_Y + household.PULLED - margin, 0.0))


def test_each_subtask_detector_and_success_only_with_all_five(env):
    base = env.unwrapped
    env.reset(seed=3)
    d, p = base.data, base.placement
    grasp = base.model.equality("grasp").id
    set_free(base, "clutter1", (p["clutter1_x"] + 0.12, p["clutter1_y"], 0.025))
    assert not forward_info(base)["subtasks"]["a"]  # one cube cleared is not enough
    set_free(base, "clutter2", (p["clutter2_x"], p["clutter2_y"] - 0.11, 0.025))
    assert forward_info(base)["subtasks"]["a"]
    set_free(base, "clutter2", (p["clutter2_x"], p["clutter2_y"], 0.025))
    assert forward_info(base)["subtasks"]["a"]  # latched
    pulled_bowl(base, margin=-0.01)
    assert not forward_info(base)["subtasks"]["b"]  # 1 cm short of the user's zone
    pulled_bowl(base)
    assert forward_info(base)["subtasks"]["b"]
    set_free(base, "cup", (p["cup_x"], p["cup_y"], household.LIFTED + 0.01))
    assert not forward_info(base)["subtasks"]["c"]  # up, but not held
    d.eq_active[grasp] = 1
    set_free(base, "cup", (p["cup_x"], p["cup_y"], household.LIFTED - 0.01))
    assert not forward_info(base)["subtasks"]["c"]  # held, not lifted enough
    set_free(base, "cup", (p["cup_x"], p["cup_y"], household.LIFTED + 0.01))
    assert forward_info(base)["subtasks"]["c"]
    for tilt, offset, ok in ((95, (0, 0, 0.05), False), (115, (0.06, 0, 0.05), False), (115, (0, 0, -0.01), False),
                             (115, (0.03, 0.03, 0.05), True)):
        set_free(base, "cup", *pour_pose(base, np.deg2rad(tilt), offset))
        assert forward_info(base)["subtasks"]["d"] == ok, (tilt, offset)
    assert not forward_info(base)["success"]
    # e: released, resting inside the bin.
    bin_ = d.xpos[base.model.body("bin").id]
    set_free(base, "cup", (bin_[0] + 0.03, bin_[1] - 0.02, 0.008))
    assert not forward_info(base)["subtasks"]["e"]  # still held
    d.eq_active[grasp] = 0
    d.qvel[base.model.joint("cup").dofadr[0]] = 0.2
    assert not forward_info(base)["subtasks"]["e"]  # still moving
    d.qvel[base.model.joint("cup").dofadr[0]] = 0.0
    info = forward_info(base)
    assert info["subtasks"] == dict.fromkeys("abcde", True) and info["success"]
    env.reset(seed=3)
    assert not base.info()["success"]  # a new episode starts over


def test_pour_needs_the_bowl_pulled_and_drop_needs_the_pour_and_the_bin(env):
    base = env.unwrapped
    env.reset(seed=5)
    grasp = base.model.equality("grasp").id
    bin_ = base.data.xpos[base.model.body("bin").id].copy()
    set_free(base, "cup", (bin_[0], bin_[1], 0.008))
    assert not forward_info(base)["subtasks"]["e"]  # in the bin, released, but nothing was poured
    base.data.eq_active[grasp] = 1
    set_free(base, "cup", *pour_pose(base, np.deg2rad(115)))
    assert not forward_info(base)["subtasks"]["d"]  # over the bowl where it stands: not pulled yet
    pulled_bowl(base)
    set_free(base, "cup", *pour_pose(base, np.deg2rad(115)))
    assert forward_info(base)["subtasks"]["d"]
    base.data.eq_active[grasp] = 0
    set_free(base, "cup", (bin_[0] + household.BIN_INNER + 0.03, bin_[1], 0.0))
    assert not forward_info(base)["subtasks"]["e"]  # released beside the bin
    set_free(base, "cup", (bin_[0], bin_[1], 0.008))
    assert forward_info(base)["subtasks"]["e"]


@pytest.mark.parametrize("kind", ["kinesthetic", "teleop"])
def test_the_task_script_does_every_subtask_in_order_through_physics(env, kind):
    """The household script (ula.demos.tasks.HouseholdScript), carried out by a demonstrator through the
    simulator: clutter cleared, bowl pulled, cup grasped by closing the gripper, poured over the bowl and dropped
    in the bin by opening it; the subtasks latch in the order a..e and nothing leaves the table."""
    from ula.demos.collect import run_episode
    from ula.demos.participants import kinesthetic_participants, teleop_participants

    participant = (kinesthetic_participants if kind == "kinesthetic" else teleop_participants)(7, 0)[0]
    base = env.unwrapped
    order: list[str] = []
    step = base.step

    def recording_step(action):
        out = step(action)
        order.extend(k for k, done in out[4]["subtasks"].items() if done and k not in order)
        return out

    base.step = recording_step
    rec, goals = run_episode(base, participant, np.random.default_rng(0), 100, max_steps=1200)
    info = base.info()
    assert info["success"] and order == list(household.SUBTASKS) and goals == list(household.SUBTASKS)
    assert base.off_table() == 0 and len(rec["act"]) < 1200
    assert all(np.all(np.abs(a) <= base.qd_limit + 1e-12) for a in rec["act"])  # every command within the limits


@pytest.mark.parametrize("name", ["household", "pushing"])
def test_the_table_is_rigid_under_a_hand_pressed_into_it(name):
    """Pressed down at 0.3 m/s with no envelope to stop it, the arm's contacts with the table go at most 3 mm into it
    (the scenes' rigid contacts, class ``surface``: with MuJoCo's default soft ones the fingers sank 2.5 cm)."""
    env = envs.make(name, envelope=False)
    env.reset(seed=0)
    m, d = env.unwrapped.model, env.unwrapped.data
    table = m.geom("table").id
    arm = {b for b in range(m.nbody) if m.body(b).name.startswith(("link", "hand", "left_finger", "right_finger"))}
    deepest, kin = 0.0, ArmKinematics(env.unwrapped)
    for _ in range(20):
        env.step(np.clip(kin.resolved_rate(np.r_[0.0, -0.05, -0.3, 0.0, 0.0, 0.0]), -1.0, 1.0))
        for c in d.contact[:d.ncon]:
            other = c.geom2 if c.geom1 == table else c.geom1 if c.geom2 == table else None
            if other is not None and m.geom_bodyid[other] in arm:
                deepest = min(deepest, c.dist)
    assert env.unwrapped.ee_position()[2] < 0.03  # it did press into the table
    assert -0.003 <= deepest < 0.0
    env.close()
