"""Household: clear the clutter, pull the bowl over, pick up the cup, pour, drop the cup in the bin (scene:
docs/environments.md)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from ula.envs.base import PandaTaskEnv
from ula.envs.registry import TASKS
from ula.envs.robot import ASSETS
from ula.errors import EnvironmentSpecError

FREE_BODIES = ("clutter1", "clutter2", "bowl", "cup")
CLUTTER_HALF = 0.025  # m, half the clutter cubes' side
CUP_RADIUS = 0.035  # m, outer
GRASP_HEIGHT = 0.06  # m, the cup's grasp site above its base
USER_EDGE_Y = -0.55  # m, the table's edge where the user sits (beside the robot's base)
BIN_INNER = 0.09  # m, half the bin's inner side
BIN_WALL = 0.08  # m, height of the bin's walls

GRASP_RADIUS = 0.03  # m: the gripper closing grasps the cup if the fingertip centre is this near its grasp site
CLEARED = 0.10  # m a clutter cube must move from its start spot
PULLED = 0.40  # m: the bowl is pulled once its centre is this near the user's edge (y <= -0.15 m)
LIFTED = 0.05  # m the held cup's base must rise above the table
POUR_TILT = np.deg2rad(100.0)  # rad from the vertical
POUR_RADIUS = 0.05  # m, horizontal distance of the mouth from the bowl's centre while pouring
RESTING = 0.05  # m/s: the cup rests in the bin when slower than this
SHIFT = 0.13  # m a cube is pushed to clear it (a needs CLEARED): by the script, the study coach, HouseholdCupEnv
PULLED_Y = USER_EDGE_Y + PULLED - 0.04  # m: the bowl's y once pulled (b's line + 4 cm): the same three
POUR_TO = np.deg2rad(110.0)  # rad the cup is tilted to pour (past POUR_TILT): by the script and the study coach
POUR_AT = np.array([0.0, 0.0, 0.15])
"""m from the bowl's rim centre where the cup's mouth is held to pour: household-cup's reach term (from where the
bowl stood at the reset), its evaluation goal, the study coach's step d, the End-Effector script. The cup is 10 cm
tall: with the mouth lower, the upright cup's base, the hand and the wrist hit the bowl and push it away."""
DROP_AT = np.array([0.0, 0.0, 0.05])  # m from the bin's wall top centre: household-cup's reach term
SUBTASKS = {"a": "clutter cleared", "b": "bowl pulled", "c": "cup lifted", "d": "poured", "e": "cup dropped in bin"}

# p(M): start spots on the table (m, robot base frame), drawn per episode and kept apart (FOOTPRINT, MIN_GAP).
PLACEMENT_RANGE = {
    "clutter1_x": (0.35, 0.60), "clutter1_y": (-0.30, -0.10),
    "clutter2_x": (0.35, 0.60), "clutter2_y": (-0.30, -0.10),
    "bowl_x": (0.50, 0.62), "bowl_y": (-0.06, 0.06),
    "cup_x": (0.45, 0.60), "cup_y": (0.15, 0.28),
    "bin_x": (0.25, 0.40), "bin_y": (0.32, 0.40),
}
FOOTPRINT = {"clutter1": 0.036, "clutter2": 0.036, "bowl": 0.08, "cup": CUP_RADIUS, "bin": 0.142}  # m, radius
MIN_GAP = 0.02  # m between footprints
MAX_DRAWS = 10_000


class HouseholdEnv(PandaTaskEnv):
    """Panda, two clutter cubes, a bowl, a cup and a bin. s_O = (object positions, cup pose and grasp, bin).

    The observation is (q1..q7, clutter1_x, clutter1_y, clutter2_x, clutter2_y, bowl_x, bowl_y, cup_x, cup_y,
    cup_z, mouth_dx, mouth_dy, mouth_dz, tilt, held, bin_x, bin_y): positions in m (``cup_*`` the cup's base),
    ``tilt`` the angle of the cup's axis from the vertical (rad), ``held`` 1 while the grasp weld is on,
    ``mouth_d*`` the cup's mouth minus the centre of the bowl's rim (m). The entropy term uses the positions of
    everything the arm can move (clutter, bowl, cup: 9 entries, m), the reach term the clutter, the bowl and the
    cup's grasp site; the state error the bowl's y (toward the user). With the cup in both, pre-training learns to
    knock it over; left out of both, the space pulled the bowl in fewer study trials (docs/method.md, "Household").

    The cup is grasped by a weld equality (``grasp`` in ``assets/household.xml``), not by friction: when the
    gripper is commanded from open to closed with the fingertip centre within :data:`GRASP_RADIUS` of the cup's
    grasp site, the weld switches on, holding the cup in its pose relative to the hand at that moment; when the
    gripper is commanded open it switches off and the cup falls. The check runs in :meth:`apply_command`, so
    ``step`` and the teleoperation backend both pass it; :meth:`commands` (the batch look-ahead) is untouched.

    ``info()`` adds ``subtasks`` (:data:`SUBTASKS`: a..e -> bool, latched within the episode at each ``info()``)
    and ``success`` (all five).

    Reset options: ``placement`` (dict of :data:`PLACEMENT_RANGE`'s keys), ``q`` (7 joint positions),
    ``gripper_open`` (bool, default True), ``cup_held`` (bool: the cup starts upright in the closed hand with the
    weld on, its grasp site at the fingertip centre), ``after_ab`` (bool: the scene as a trial leaves it once a and
    b are done, each cube :data:`SHIFT` along x away from the bowl, the bowl's y at :data:`PULLED_Y`; the cubes'
    start spots, from which a measures, are the placement's).
    """

    scene_xml = ASSETS / "household.xml"
    object_names = ("clutter1_x", "clutter1_y", "clutter2_x", "clutter2_y", "bowl_x", "bowl_y", "cup_x", "cup_y",
                    "cup_z", "mouth_dx", "mouth_dy", "mouth_dz", "tilt", "held", "bin_x", "bin_y")
    entropy_names: tuple[str, ...] = ("clutter1_x", "clutter1_y", "clutter2_x", "clutter2_y", "bowl_x", "bowl_y",
                                      "cup_x", "cup_y", "cup_z")
    error_names = ("bowl_y",)
    contact_sites = ("clutter1", "clutter2", "bowl", "cup_grasp")
    loose_bodies = FREE_BODIES
    task = TASKS["household"]
    placement_range = PLACEMENT_RANGE
    number_options = ("cup_held", "after_ab")
    episode_attrs = ("_starts", "_done", "_last_open")

    def __init__(self, gripper: str = "open", **kwargs: Any) -> None:
        super().__init__(gripper=gripper, **kwargs)
        m = self.model
        self._qpos = {n: m.joint(n).qposadr[0] for n in FREE_BODIES}
        self._qvel = {n: m.joint(n).dofadr[0] for n in FREE_BODIES}
        self._body = {n: m.body(n).id for n in (*FREE_BODIES, "bin", "hand")}
        self._site = {n: m.site(n).id for n in ("cup_grasp", "cup_mouth", "bowl", "bin")}
        self._grasp = m.equality("grasp").id
        self._held_pose = (m.eq_data[self._grasp, 3:6].copy(), m.eq_data[self._grasp, 6:10].copy())
        self._starts: dict[str, np.ndarray] = {}
        self._done = dict.fromkeys(SUBTASKS, False)
        self._last_open = self.gripper_open

    # ----- placement and reset -----
    def sample_placement(self, rng: np.random.Generator) -> dict[str, float]:
        """Start spots from :data:`PLACEMENT_RANGE`, redrawn until every two footprints are ``MIN_GAP`` apart."""
        for _ in range(MAX_DRAWS):
            p = super().sample_placement(rng)
            xy = {n: np.array([p[f"{n}_x"], p[f"{n}_y"]]) for n in FOOTPRINT}
            names = list(FOOTPRINT)
            if all(np.linalg.norm(xy[a] - xy[b]) >= FOOTPRINT[a] + FOOTPRINT[b] + MIN_GAP
                   for i, a in enumerate(names) for b in names[i + 1:]):
                return p
        raise EnvironmentSpecError(f"no placement keeps the objects apart in {MAX_DRAWS} draws: widen PLACEMENT_RANGE")

    def apply_placement(self, placement: dict[str, float]) -> None:
        # The bin is static: move its body. The free bodies' start spots are their default poses (qpos0).
        self.model.body("bin").pos[:2] = (placement["bin_x"], placement["bin_y"])
        for name in FREE_BODIES:
            adr = self.model.joint(name).qposadr[0]
            z = CLUTTER_HALF if name.startswith("clutter") else 0.0
            self.model.qpos0[adr:adr + 7] = (placement[f"{name}_x"], placement[f"{name}_y"], z, 1.0, 0.0, 0.0, 0.0)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start a trial: objects at the placement's spots, subtasks cleared, the gripper open (or the cup held)."""
        options = dict(options or {})
        held = bool(options.get("cup_held", False))
        options.setdefault("gripper_open", not held)  # every episode starts with its own gripper command
        super().reset(seed=seed, options=options)
        if held:  # the closed fingers rest on the cup's wall
            for name in ("finger_joint1", "finger_joint2"):
                self.data.qpos[self.model.joint(name).qposadr[0]] = CUP_RADIUS
            mujoco.mj_forward(self.model, self.data)
        self._last_open = self.gripper_open
        self._done = dict.fromkeys(SUBTASKS, False)
        return self.observation(), self.info()

    def reset_objects(self, rng: np.random.Generator, options: dict[str, Any]) -> None:
        d = self.data
        for name in FREE_BODIES:
            d.qpos[self._qpos[name]:self._qpos[name] + 7] = self.model.qpos0[self._qpos[name]:self._qpos[name] + 7]
            d.qvel[self._qvel[name]:self._qvel[name] + 6] = 0.0
        self._starts = {n: d.qpos[self._qpos[n]:self._qpos[n] + 2].copy() for n in ("clutter1", "clutter2")}
        if options.get("after_ab", False):  # the cubes pushed aside, the bowl pulled (their start spots stay)
            bowl = self._qpos["bowl"]
            for cube in ("clutter1", "clutter2"):
                adr = self._qpos[cube]
                d.qpos[adr] += self.away_from_bowl(d.qpos[adr], d.qpos[bowl]) * SHIFT
            d.qpos[bowl + 1] = PULLED_Y
        d.eq_active[self._grasp] = 0
        if options.get("cup_held", False):
            self.model.eq_data[self._grasp, 3:6], self.model.eq_data[self._grasp, 6:10] = self._held_pose
            mujoco.mj_kinematics(self.model, d)
            pos, quat = np.zeros(3), np.zeros(4)
            hand = self._body["hand"]
            mujoco.mju_mulPose(pos, quat, d.xpos[hand], d.xquat[hand], *self._held_pose)
            d.qpos[self._qpos["cup"]:self._qpos["cup"] + 7] = (*pos, *quat)
            d.eq_active[self._grasp] = 1

    # ----- the grasp -----
    def apply_command(self, action: np.ndarray, safe: bool = False) -> np.ndarray:
        qd = super().apply_command(action, safe)
        self.update_grasp()
        return qd

    def update_grasp(self) -> None:
        """Switch the grasp weld for the current gripper command: on when the command has just turned closed with
        the cup's grasp site between the fingers, off whenever the gripper is commanded open."""
        d, g = self.data, self._grasp
        if self.gripper_open:
            d.eq_active[g] = 0
        elif self._last_open and not d.eq_active[g] and self.grasp_distance() <= GRASP_RADIUS:
            # Weld the cup where it is now: the relative pose hand -> cup of this moment, so nothing jumps.
            hand, cup = self._body["hand"], self._body["cup"]
            inv_pos, inv_quat = np.zeros(3), np.zeros(4)
            mujoco.mju_negPose(inv_pos, inv_quat, d.xpos[hand], d.xquat[hand])
            pos, quat = np.zeros(3), np.zeros(4)
            mujoco.mju_mulPose(pos, quat, inv_pos, inv_quat, d.xpos[cup], d.xquat[cup])
            self.model.eq_data[g, 3:6], self.model.eq_data[g, 6:10] = pos, quat
            d.eq_active[g] = 1
        self._last_open = self.gripper_open

    def grasp_distance(self) -> float:
        """Distance from the fingertip centre to the cup's grasp site, m."""
        return float(np.linalg.norm(self.data.site_xpos[self._site["cup_grasp"]] - self.ee_position()))

    @property
    def held(self) -> bool:
        """Whether the grasp weld holds the cup."""
        return bool(self.data.eq_active[self._grasp])

    # ----- state and subtasks -----
    def object_state(self, data: mujoco.MjData | None = None) -> np.ndarray:
        data = self.data if data is None else data
        xy = [data.xpos[self._body[n]][:2] for n in ("clutter1", "clutter2", "bowl")]
        cup = data.xpos[self._body["cup"]]
        axis_z = float(np.clip(data.xmat[self._body["cup"]][8], -1.0, 1.0))  # z of the cup's axis in the world
        mouth = data.site_xpos[self._site["cup_mouth"]] - data.site_xpos[self._site["bowl"]]
        return np.array([*np.concatenate(xy), *cup, *mouth, np.arccos(axis_z), float(data.eq_active[self._grasp]),
                         *data.xpos[self._body["bin"]][:2]])

    @staticmethod
    def away_from_bowl(cube_x: float, bowl_x: float) -> float:
        """The direction along x (+1 or -1) a cube at ``cube_x`` is pushed to clear it: away from the bowl."""
        return 1.0 if cube_x >= bowl_x else -1.0

    @property
    def clutter_starts(self) -> dict[str, np.ndarray]:
        """Each clutter cube's start spot of this episode (x, y, m)."""
        return {n: start.copy() for n, start in self._starts.items()}

    def clutter_moved(self) -> dict[str, float]:
        """How far each clutter cube is from its start spot of this episode (horizontally, m)."""
        d = self.data
        return {n: float(np.linalg.norm(d.xpos[self._body[n]][:2] - start)) for n, start in self._starts.items()}

    def cup_over_bin(self) -> bool:
        """Whether the cup's base is over the bin's inner square (at any height)."""
        d = self.data
        return bool(np.all(np.abs(d.xpos[self._body["cup"]][:2] - d.xpos[self._body["bin"]][:2]) <= BIN_INNER))

    def named_state(self) -> dict[str, float]:
        """The current object state by name (:attr:`object_names`)."""
        return dict(zip(self.object_names, self.object_state(), strict=True))

    def bowl_pulled(self, s: dict[str, float] | None = None) -> bool:
        """Whether the bowl is in the user's zone now (subtask b; d needs it too). ``s``: :meth:`named_state`, if at hand."""
        s = self.named_state() if s is None else s
        return bool(s["bowl_y"] - USER_EDGE_Y <= PULLED)

    def pouring(self, s: dict[str, float] | None = None) -> bool:
        """Whether the held cup pours now: tilted at least :data:`POUR_TILT`, its mouth within :data:`POUR_RADIUS` of
        the bowl's centre horizontally and above its rim (subtask d, less d's bowl pulled). ``s``: :meth:`named_state`, if
        at hand."""
        s = self.named_state() if s is None else s
        return bool(self.held and s["tilt"] >= POUR_TILT and np.hypot(s["mouth_dx"], s["mouth_dy"]) <= POUR_RADIUS
                    and s["mouth_dz"] >= 0.0)

    def subtasks_now(self, s: dict[str, float] | None = None) -> dict[str, bool]:
        """Which subtasks the current state shows (before latching); d needs the bowl pulled now, e needs d done.
        ``s``: :meth:`named_state`, if at hand."""
        d = self.data
        s = self.named_state() if s is None else s
        cleared = all(moved >= CLEARED for moved in self.clutter_moved().values())
        pulled = self.bowl_pulled(s)
        held = self.held
        poured = pulled and self.pouring(s)
        cup = d.xpos[self._body["cup"]] - d.xpos[self._body["bin"]]
        speed = float(np.linalg.norm(d.qvel[self._qvel["cup"]:self._qvel["cup"] + 3]))
        dropped = self._done["d"] and not held and self.cup_over_bin() and cup[2] <= BIN_WALL and speed <= RESTING
        return {"a": cleared, "b": pulled, "c": held and s["cup_z"] >= LIFTED, "d": poured, "e": dropped}

    def info(self) -> dict[str, Any]:
        return self._latched_info(self.named_state())

    def _latched_info(self, s: dict[str, float]) -> dict[str, Any]:
        """:meth:`info` for the named state ``s``, latching the subtasks it shows."""
        for key, now in self.subtasks_now(s).items():
            self._done[key] = self._done[key] or bool(now)
        return {**super().info(), "subtasks": dict(self._done), "success": all(self._done.values())}


class HouseholdCarryEnv(HouseholdEnv):
    """Household with the cup in the hand at every reset (``cup_held`` defaults to True): the scene of its second
    latent space, pre-trained on carrying, tilting and setting down the held cup.

    The entropy term uses the cup's base and mouth (cup_x .. mouth_dz, 6 entries in m: where the cup is and which
    way it points, in metres, as Pouring's lip height is); the state error the mouth relative to the bowl's rim.
    The reach term is the hand's distance to the nearer of the bowl and the bin, the two places the held cup is
    for: without it every sweep of the hand is novelty and the rollouts carry the cup anywhere but there (as
    Pouring's did at reach weight 1). Decoders made here drive ``ula/Household-v0`` too (same state layout; the
    registry's ``drives``).
    """

    contact_sites = ("bowl", "bin")
    entropy_names = ("cup_x", "cup_y", "cup_z", "mouth_dx", "mouth_dy", "mouth_dz")
    error_names = ("mouth_dx", "mouth_dy", "mouth_dz")
    task = TASKS["household-carry"]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        return super().reset(seed=seed, options={"cup_held": True, **(options or {})})


class HouseholdCupEnv(HouseholdEnv):
    """Household's cup from table to bin: the scene of a latent space for everything done with the cup, grasping
    it included (split by object: the first space keeps the clutter and the bowl).

    The gripper is not in the latent action: a person presses it. Pre-trained with the gripper always open, a
    hand-free space pushes the cup about but never puts its fingers around it, since nothing in its reward tells a
    grasp from a push (docs/method.md, "Household"). Here the gripper stands in for the press a person makes once
    the fingers are astride the cup: it closes by itself as soon as the fingertip centre is within
    :data:`GRASP_RADIUS` of the cup's grasp site (the same weld as a pressed button) and stays closed for the
    episode. Half of the resets start with the cup in the hand (:class:`HouseholdCarryEnv`'s start), half with it
    on the table; half of them with the clutter and the bowl where a trial has them once subtasks a and b are done
    (each cube :data:`SHIFT` along x away from the bowl, the bowl's y at :data:`PULLED_Y`), so that the space knows
    the scenes it is used in.

    The entropy term is :class:`HouseholdCarryEnv`'s (where the cup's base and mouth are, m) plus the cup's tilt
    (rad): without it the held cup was seldom tilted far enough to pour. The state error is the carry space's (the
    mouth relative to the bowl's rim). The reach term is the distance along the task's chain hand -> cup -> bowl
    -> bin: the fingertip centre's distance to the cup's grasp site while the cup is not held (so the grasp changes
    the term by at most the grasp radius), plus the cup's mouth's distance to :data:`POUR_AT` over the bowl's
    rim where the bowl stood at the reset (15 cm over it, the task's goal) until the held cup has poured in this
    episode (:meth:`HouseholdEnv.pouring`, latched at each ``info()``), and from then on the cup's base's distance
    to :data:`DROP_AT` (5 cm over the bin's walls). With the mouth held near a fixed point over the bowl, what is
    left to vary is the cup's base about it: the tilt. A goal that is the nearer of the bowl and the bin let the
    policy carry the cup to the bin and never over the bowl, and a point over the bowl where it is now let it push
    the bowl along under the cup (docs/method.md, "Household"). Decoders made here drive ``ula/Household-v0`` (the
    registry's ``drives``).
    """

    entropy_names = (*HouseholdCarryEnv.entropy_names, "tilt")
    error_names = HouseholdCarryEnv.error_names
    task = TASKS["household-cup"]
    episode_attrs = (*HouseholdEnv.episode_attrs, "poured", "_pour_at")
    poured = False
    """Whether the held cup has poured in this episode (latched at each ``info()``): the reach term's goal is then
    the bin instead of the bowl."""

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        gym.Env.reset(self, seed=seed)  # seeds self.np_random for the draws below
        options = dict(options or {})
        options.setdefault("cup_held", bool(self.np_random.random() < 0.5))
        options.setdefault("after_ab", bool(self.np_random.random() < 0.5))
        self.poured = False
        return super().reset(options=options)

    def reset_objects(self, rng: np.random.Generator, options: dict[str, Any]) -> None:
        super().reset_objects(rng, options)
        d = self.data
        bowl = self._qpos["bowl"]
        # The bowl stands upright at a reset: its rim centre is its position plus the site's offset.
        self._pour_at = d.qpos[bowl:bowl + 3] + self.model.site_pos[self._site["bowl"]] + POUR_AT

    def apply_command(self, action: np.ndarray, safe: bool = False) -> np.ndarray:
        if self.gripper_open and self.grasp_distance() <= GRASP_RADIUS:
            self.set_gripper(False)  # the press a person makes here; the weld takes in update_grasp
        return super().apply_command(action, safe)

    def info(self) -> dict[str, Any]:
        s = self.named_state()
        self.poured = self.poured or self.pouring(s)
        return self._latched_info(s)

    def ee_to_object(self, data: mujoco.MjData | None = None) -> float:
        """The reach term's distance for ``data`` (default: the env's own), its last leg chosen by this episode's
        :attr:`poured`."""
        data = self.data if data is None else data
        site = self._site
        if self.poured:
            leg = np.linalg.norm(data.xpos[self._body["cup"]] - (data.site_xpos[site["bin"]] + DROP_AT))
        else:
            leg = np.linalg.norm(data.site_xpos[site["cup_mouth"]] - self._pour_at)
        if not data.eq_active[self._grasp]:
            leg += np.linalg.norm(data.site_xpos[site["cup_grasp"]] - data.site_xpos[self._ee])
        return float(leg)
