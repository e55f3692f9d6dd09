"""Shared machinery of every Panda task: physics stepping, the command guard, observations, placements.

A task environment is a reward-free MDP: the observation is s = (s_R, s_O) with s_R the 7 joint positions and
s_O the task's object state; the action is a 7-D joint-velocity command in rad/s, held for one control period.
The reward returned by :meth:`step` is always 0; pre-training adds the intrinsic reward (``ula.reward``).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np

from ula.envs import robot
from ula.envs.envelope import Envelope, EnvelopeConfig
from ula.envs.registry import MAX_JOINT_SPEED, TaskInfo
from ula.errors import RenderError

CONTROL_HZ = 10
"""Decision rate of every task, Hz: one action is held for ``1 / CONTROL_HZ`` s."""
EPISODE_STEPS = 100
"""Control steps of an episode (10 s at 10 Hz): the time limit every task is registered with."""

OFF_TABLE_DEPTH = 0.05
"""m below the table top (z = 0) at which a loose body counts as off the table."""
MUTABLE_MODEL_FIELDS = ("body_pos", "body_quat", "qpos0", "eq_data")
"""The model arrays a task writes after it is built (placements move bodies and start poses, a grasp sets its
weld's pose): :meth:`PandaTaskEnv.episode_state` holds them."""
DERIVED_FIELDS = ("xpos", "xquat", "xmat", "xipos", "ximat", "geom_xpos", "geom_xmat", "site_xpos", "site_xmat")
"""Positions MuJoCo derives from the state in each step's forward pass, from the state *before* that step's last
integration. A task may read them between steps (the household's grasp does), so an episode's state holds them
as they are instead of recomputing them."""


@dataclass(frozen=True)
class StateLayout:
    """Names the entries of an observation, so that artifacts can check they were made for the same state.

    Attributes:
        names: one name per observation entry, in order.
        object_slice: (start, stop) of s_O inside the observation.
        entropy_slice: (start, stop) of the object entries the entropy term is computed on.
        error_slice: (start, stop) of the object entries the state error is measured on.
    """

    names: tuple[str, ...]
    object_slice: tuple[int, int]
    entropy_slice: tuple[int, int]
    error_slice: tuple[int, int]

    def to_dict(self) -> dict[str, Any]:
        return {
            "names": list(self.names),
            "object_slice": list(self.object_slice),
            "entropy_slice": list(self.entropy_slice),
            "error_slice": list(self.error_slice),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StateLayout:
        """The layout of :meth:`to_dict`'s dict; raises ``ValueError`` for one of the wrong shape or types (a file's
        damaged or foreign record)."""
        if not isinstance(d, dict) or not isinstance(d.get("names"), list) or not all(
                isinstance(n, str) for n in d["names"]):
            raise ValueError(f"a state layout has a list of names, got {d!r:.80}")
        n = len(d["names"])
        slices = {}
        for key in ("object_slice", "entropy_slice", "error_slice"):
            value = d.get(key)
            if not (isinstance(value, list) and len(value) == 2 and all(type(i) is int for i in value)
                    and 0 <= value[0] <= value[1] <= n):
                raise ValueError(f"state layout's {key} must be [start, stop] within its {n} names, got {value!r:.80}")
            slices[key] = (value[0], value[1])
        return cls(names=tuple(d["names"]), **slices)


class PandaTaskEnv(gym.Env):
    """Base class of the Panda tasks. Subclasses describe the scene and the objects.

    Subclasses set :attr:`task` (their entry of :mod:`ula.envs.registry`: latent size, goals, evaluation starts,
    coverage bins, reach weight), :attr:`scene_xml`, :attr:`object_names`, :attr:`entropy_names`, :attr:`error_names`,
    :attr:`contact_sites`, :attr:`placement_range`, :attr:`placement_body` and implement :meth:`reset_objects`
    and :meth:`object_state` (and :meth:`apply_placement` where a placement is more than one body's pose).

    Args:
        control_hz: decision rate; physics runs ``1 / (control_hz * timestep)`` steps in between.
        max_joint_speed: bound of the action space per joint, rad/s (clipped to the Panda's limits).
        home_noise: half-width of the uniform noise added to the home pose at reset, rad.
        gripper: initial gripper command, "open" or "closed".
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}

    scene_xml: Path
    object_names: tuple[str, ...] = ()
    entropy_names: tuple[str, ...] = ()
    error_names: tuple[str, ...] = ()
    contact_sites: tuple[str, ...] = ()
    task: TaskInfo
    placement_range: ClassVar[dict[str, tuple[float, float]]] = {}
    """p(M): uniform range per placement key ('x', 'y' in m, 'yaw' in rad), drawn per episode."""
    placement_body: str | None = None
    """The static body the default :meth:`apply_placement` moves (None: nothing to move)."""
    loose_bodies: tuple[str, ...] = ()
    """Bodies that can leave the table (a free ball, cup, box): :meth:`off_table` counts those that did."""

    number_options: ClassVar[tuple[str, ...]] = ()
    """The task's reset options that take a number (e.g. Opening's ``opening``, m), besides ``gripper_open``:
    what ``ula teleop --reset KEY=VALUE`` accepts (:meth:`reset_number_keys`)."""
    episode_attrs: ClassVar[tuple[str, ...]] = ()
    """A subclass's attributes that change during an episode (subtasks done, a latch): plain data that
    :meth:`episode_state` holds beside the physics."""

    def __init__(
        self,
        control_hz: float = CONTROL_HZ,
        max_joint_speed: float = MAX_JOINT_SPEED,
        home_noise: float = 0.05,
        gripper: str = "closed",
        render_mode: str | None = None,
        envelope: bool = True,
    ) -> None:
        self.model = self.load_model()
        self.data = mujoco.MjData(self.model)
        self.control_dt = 1.0 / control_hz
        self.n_substeps = max(1, round(self.control_dt / self.model.opt.timestep))
        self.qd_limit = robot.velocity_limit(max_joint_speed)
        self.envelope = Envelope(EnvelopeConfig(max_joint_speed=max_joint_speed)) if envelope else None
        """The safety envelope every command this env steps passes (:mod:`ula.envs.envelope`: teleoperation's
        limits, the workspace box included), so that pre-training, rollouts, demonstrations, evaluation and the
        look-ahead move the arm as a person's commands can. ``envelope=False`` (measuring its cost and what it keeps
        out, or the table's rigidity) leaves the command guard alone (speed and joint range,
        :func:`ula.envs.robot.guard_velocities`)."""
        self._made_safe = False
        self.home_noise = home_noise
        self.gripper_open = gripper == "open"
        self.render_mode = render_mode
        self._renderer: mujoco.Renderer | None = None
        self._arm_qpos = np.array([self.model.joint(n).qposadr[0] for n in robot.JOINT_NAMES])
        self._arm_act = np.array([self.model.actuator(n).actadr[0] for n in robot.JOINT_NAMES])
        self._arm_dof = np.array([self.model.joint(n).dofadr[0] for n in robot.JOINT_NAMES])
        self.arm_ctrl = np.array([self.model.actuator(n).id for n in robot.JOINT_NAMES])
        self.servo = robot.Servo.of(self.model, self.arm_ctrl)
        """The arm's joint servos (their set-point rules, :class:`ula.envs.robot.Servo`)."""
        self._gripper_ctrl = self.model.actuator("gripper").id
        self._ee = self.model.site("ee").id
        self._kin_data = mujoco.MjData(self.model)  # scratch state of hand_kinematics
        self._jac_rows = np.zeros((3, self.model.nv))
        self._contact_sites = [self.model.site(n).id for n in self.contact_sites]
        self._loose = [self.model.body(n).id for n in self.loose_bodies]
        self.placement = self.sample_placement(np.random.default_rng(0))
        self.apply_placement(self.placement)

        n_obj = len(self.object_names)
        names = tuple(f"q{i}" for i in range(1, 8)) + self.object_names
        self.layout = StateLayout(
            names=names,
            object_slice=(7, 7 + n_obj),
            entropy_slice=self._slice_of(self.entropy_names),
            error_slice=self._slice_of(self.error_names),
        )
        # Object entries are positions (m) or angles (rad) of things on a table: +-10 bounds them all.
        # Joints settle slightly past their limits under contact (soft constraints): 0.05 rad of slack.
        low = np.concatenate([robot.Q_MIN - 0.05, np.full(n_obj, -10.0)])
        high = np.concatenate([robot.Q_MAX + 0.05, np.full(n_obj, 10.0)])
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float64)
        self.action_space = gym.spaces.Box(-self.qd_limit, self.qd_limit, dtype=np.float64)

    # ----- what subclasses describe -----
    def sample_placement(self, rng: np.random.Generator) -> dict[str, float]:
        """Draw the static placement of the objects (one sample of p(M)) from :attr:`placement_range`."""
        return {k: float(rng.uniform(*r)) for k, r in self.placement_range.items()}

    def apply_placement(self, placement: dict[str, float]) -> None:
        """Move :attr:`placement_body` to ``placement`` (x, y on the table, yaw about the vertical) in :attr:`model`."""
        if self.placement_body is None:
            return
        body = self.model.body(self.placement_body)
        if "x" in placement:
            body.pos[0] = placement["x"]
        if "y" in placement:
            body.pos[1] = placement["y"]
        if "yaw" in placement:
            half = 0.5 * placement["yaw"]
            body.quat[:] = (np.cos(half), 0.0, 0.0, np.sin(half))

    def reset_objects(self, rng: np.random.Generator, options: dict[str, Any]) -> None:
        """Set the objects' joint positions for a new episode."""
        raise NotImplementedError

    def object_state(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """s_O, in the order of :attr:`object_names`, of ``data`` (default: the env's own)."""
        raise NotImplementedError

    @property
    def latent_dim(self) -> int:
        return self.task.latent_dim

    @property
    def reach_weight(self) -> float:
        return self.task.reach_weight

    def goals(self) -> list[np.ndarray]:
        """Goal object states (over :attr:`error_names`) used for evaluation."""
        return [np.array(g) for g in self.task.goals]

    def start_options(self) -> list[dict[str, Any]]:
        """Reset options of the initial object states used for evaluation."""
        return [dict(s) for s in self.task.starts]

    def reset_number_keys(self) -> set[str]:
        """The reset options that take a number: ``gripper_open`` and :attr:`number_options`."""
        return {"gripper_open", *self.number_options}

    def coverage_edges(self) -> np.ndarray:
        """Histogram bins of the first error entry (dataset coverage)."""
        return np.array(self.task.coverage_edges)

    # ----- gymnasium API -----
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._made_safe = False  # a batch's safe action is for the step it was made for, not a new episode's
        options = dict(options or {})
        self.placement = options.get("placement") or self.sample_placement(self.np_random)
        self.apply_placement(self.placement)
        mujoco.mj_resetData(self.model, self.data)
        q = np.asarray(options.get("q", robot.HOME_Q), dtype=np.float64)
        if "q" not in options:
            q = q + self.np_random.uniform(-self.home_noise, self.home_noise, robot.N_JOINTS)
        q = np.clip(q, robot.Q_MIN, robot.Q_MAX)
        self.data.qpos[self._arm_qpos] = q
        self.data.act[self._arm_act] = q
        self.gripper_open = bool(options.get("gripper_open", self.gripper_open))
        self.reset_objects(self.np_random, options)
        self.data.ctrl[:] = 0.0
        self.data.ctrl[self._gripper_ctrl] = robot.GRIPPER_OPEN if self.gripper_open else robot.GRIPPER_CLOSED
        fingers = robot.GRIPPER_OPEN if self.gripper_open else robot.GRIPPER_CLOSED
        for name in ("finger_joint1", "finger_joint2"):
            self.data.qpos[self.model.joint(name).qposadr[0]] = fingers
        mujoco.mj_forward(self.model, self.data)
        return self.observation(), self.info()

    def step(self, action: np.ndarray):
        self.apply_command(action, safe=self._made_safe)
        self._made_safe = False
        mujoco.mj_step(self.model, self.data, self.n_substeps)  # one call: no Python round trip per substep
        obs = self.observation()
        return obs, 0.0, False, False, self.info()

    # ----- helpers -----
    def arm_state(self) -> tuple[np.ndarray, ...]:
        """What :meth:`commands` needs of this env's arm: joint positions, servo set-points, previous command and
        joint velocities ((7,) each)."""
        d = self.data
        return (self.joint_positions(), d.act[self._arm_act].copy(), d.ctrl[self.arm_ctrl].copy(),
                d.qvel[self._arm_dof].copy())

    def next_action_is_safe(self) -> None:
        """The action of the next :meth:`step` already passed this env's envelope, made safe with the others of a
        batch in one call (pre-training's vector env, :func:`ula.pretrain.make_training_vec_env`): the step sends it as teleoperation's commands are
        sent, through the joint guard alone."""
        self._made_safe = True

    def guard(self, action: np.ndarray) -> np.ndarray:
        """The joint-velocity command (rad/s) that would be sent for ``action`` in the current state
        (:meth:`commands`)."""
        return self.commands([action], *(x[None] for x in self.arm_state()))[0][0]

    def commands(self, actions: Any, q: np.ndarray, setpoints: np.ndarray, previous: np.ndarray,
                 moving: np.ndarray | None = None, safe: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """What a command does to the arm, for a batch of n arm states: the joint velocities sent (n, 7) and the
        servo set-points (n, 7) to step from, given each state's joint positions, set-points, previous command and
        joint velocities (:meth:`apply_command` for one state; the simulated human's look-ahead for many copies).

        The commands pass :attr:`envelope` (without one, or with ``safe``: a command that already passed an
        envelope, as teleoperation's safety layer sends, the joint guard alone). The servo set-point follows
        :meth:`ula.envs.robot.Servo.setpoint`: no wind-up against contacts, and a command turning zero stops the
        arm where it is.
        """
        actions = np.asarray(actions, dtype=np.float64).reshape(len(q), -1)
        if self.envelope is not None and not safe:
            ee, jac = self.hand_kinematics(q)
            qd = self.envelope.filter(actions, q, previous, self.control_dt, ee, jac, moving)[0]
        else:
            qd = robot.guard_velocities(actions, q, self.control_dt, self.qd_limit)
        return qd, self.servo.setpoint(setpoints, q, qd, previous)

    def hand_kinematics(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fingertip centres (site "ee", (n, 3), m) and their position Jacobians ((n, 3, 7), m/rad) of n arm poses
        ((n, 7) joint positions, rad), computed by MuJoCo row by row on a scratch copy of the state (the arm's chain
        does not depend on the other joints), so that a row is the same in any batch."""
        q = np.nan_to_num(np.asarray(q, dtype=np.float64))
        m, d = self.model, self._kin_data
        ee, jac = np.empty((len(q), 3)), np.empty((len(q), 3, robot.N_JOINTS))
        for i, row in enumerate(q):
            d.qpos[self._arm_qpos] = row
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_jacSite(m, d, self._jac_rows, None, self._ee)
            ee[i], jac[i] = d.site_xpos[self._ee], self._jac_rows[:, self._arm_dof]
        return ee, jac

    def load_model(self) -> mujoco.MjModel:
        """The scene of :attr:`scene_xml`."""
        return mujoco.MjModel.from_xml_path(str(self.scene_xml))

    def apply_command(self, action: np.ndarray, safe: bool = False) -> np.ndarray:
        """Make a joint-velocity command safe and write it to the actuators (:meth:`commands`, ``safe`` there too);
        returns what was sent (rad/s)."""
        d = self.data
        qd, setpoint = self.commands([action], *(x[None] for x in self.arm_state()), safe=safe)
        qd = qd[0]
        d.act[self._arm_act] = setpoint[0]
        d.ctrl[self.arm_ctrl] = qd
        d.ctrl[self._gripper_ctrl] = robot.GRIPPER_OPEN if self.gripper_open else robot.GRIPPER_CLOSED
        return qd

    def set_gripper(self, open_: bool) -> None:
        """Command the gripper open (True) or closed (False) from the next step on."""
        self.gripper_open = bool(open_)

    def joint_positions(self, data: mujoco.MjData | None = None) -> np.ndarray:
        data = self.data if data is None else data
        return data.qpos[self._arm_qpos].copy()

    def ee_position(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """The end-effector's (site "ee") position in ``data`` (default: the env's own), m."""
        return (self.data if data is None else data).site_xpos[self._ee].copy()

    def ee_to_object(self, data: mujoco.MjData | None = None) -> float:
        """Distance from the end-effector to the nearest object contact site of ``data``, m."""
        data = self.data if data is None else data
        if not self._contact_sites:
            return 0.0
        ee = data.site_xpos[self._ee]
        return float(min(np.linalg.norm(data.site_xpos[s] - ee) for s in self._contact_sites))

    def observation(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """s = (q, s_O) of ``data`` (default: the env's own)."""
        return np.concatenate([self.joint_positions(data), self.object_state(data)])

    def off_table(self, data: mujoco.MjData | None = None) -> int:
        """How many :attr:`loose_bodies` of ``data`` are off the table: more than :data:`OFF_TABLE_DEPTH` below its
        top (fallen; every scene's floor is 1 m down). The affordance the paper's method lacked: it learned to push
        things off the table."""
        data = self.data if data is None else data
        return sum(int(data.xpos[b][2] < -OFF_TABLE_DEPTH) for b in self._loose)

    def info(self) -> dict[str, Any]:
        return {"ee_to_object": self.ee_to_object(), "warnings": int(self.data.warning.number.sum()),
                "off_table": self.off_table()}

    def physics_state(self) -> np.ndarray:
        """Full physics state (for look-ahead with ``mujoco.rollout``)."""
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        return state

    def physics_state_indices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where the arm's 7 joint positions, its 7 servo set-points and its 7 joint velocities sit in a
        :meth:`physics_state` vector (time, qpos, qvel, act, ...), for code that steps copies of the state without
        an env."""
        return (1 + self._arm_qpos, 1 + self.model.nq + self.model.nv + self._arm_act,
                1 + self.model.nq + self._arm_dof)

    def episode_state(self) -> dict[str, Any]:
        """The episode in progress as plain data (arrays, numbers, strings, dicts), for a checkpoint to hold
        without pickling the env: MuJoCo's integration state (all that ``mj_step`` needs to go on bit for bit),
        the positions of :data:`DERIVED_FIELDS`, the model arrays of :data:`MUTABLE_MODEL_FIELDS`, the
        placement, the gripper command, the episode random generator and :attr:`episode_attrs`.
        :meth:`set_episode_state` puts an env of the same task into it."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        physics = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, physics, spec)
        rng = self._np_random
        return {"physics": physics,
                "derived": {f: getattr(self.data, f).copy() for f in DERIVED_FIELDS},
                "warnings": self.data.warning.number.copy(),
                "model": {f: getattr(self.model, f).copy() for f in MUTABLE_MODEL_FIELDS},
                "placement": dict(self.placement), "gripper_open": bool(self.gripper_open),
                "np_random": None if rng is None else rng.bit_generator.state,
                "np_random_seed": self._np_random_seed,
                "attrs": {a: getattr(self, a) for a in self.episode_attrs}}

    def set_episode_state(self, state: dict[str, Any]) -> None:
        """Continue the episode that :meth:`episode_state` saved (from an env of this task). Raises ``ValueError``
        for a state whose arrays do not fit this env's model (another scene, or a damaged file)."""
        def fit(name: str, value: Any, like: np.ndarray) -> np.ndarray:
            value = np.asarray(value)
            if value.shape != like.shape or not np.all(np.isfinite(value)):
                raise ValueError(f"{name}: shape {value.shape} (model: {like.shape}) or not finite")
            return value

        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        physics = fit("physics", state["physics"], np.empty(mujoco.mj_stateSize(self.model, spec)))
        model = {f: fit(f, state["model"][f], getattr(self.model, f)) for f in MUTABLE_MODEL_FIELDS}
        derived = {f: fit(f, state["derived"][f], getattr(self.data, f)) for f in DERIVED_FIELDS}
        warnings = fit("warnings", state["warnings"], self.data.warning.number)
        if set(state["attrs"]) != set(self.episode_attrs):
            raise ValueError(f"episode attributes {sorted(state['attrs'])}, not {sorted(self.episode_attrs)}")
        rng = None
        if state["np_random"] is not None:
            rng = np.random.Generator(np.random.PCG64())
            rng.bit_generator.state = state["np_random"]  # raises ValueError for another generator's state
        for f, value in model.items():
            getattr(self.model, f)[:] = value
        self.placement = {str(k): float(v) for k, v in state["placement"].items()}
        self.gripper_open = bool(state["gripper_open"])
        self._np_random, self._np_random_seed = rng, state["np_random_seed"]
        mujoco.mj_setState(self.model, self.data, physics, spec)
        for f, value in derived.items():
            getattr(self.data, f)[:] = value
        self.data.warning.number[:] = warnings
        for a, value in state["attrs"].items():
            setattr(self, a, value)

    def render(self):
        """An RGB frame of the overview camera. MuJoCo fixes its OpenGL backend when it is imported, from
        ``MUJOCO_GL``; ula leaves that variable to the user, and says so where the default cannot work."""
        if self._renderer is None:
            if (sys.platform.startswith("linux") and "MUJOCO_GL" not in os.environ
                    and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))):
                raise RenderError("rendering without a display needs an offscreen OpenGL backend: start Python "
                                  "with MUJOCO_GL=egl (or osmesa) set")
            self._renderer = mujoco.Renderer(self.model, 360, 480)
        self._renderer.update_scene(self.data, camera="overview")
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _slice_of(self, names: tuple[str, ...]) -> tuple[int, int]:
        idx = [7 + self.object_names.index(n) for n in names]
        if idx != list(range(idx[0], idx[0] + len(idx))):
            raise ValueError(f"{names} must be contiguous in object_names")
        return (idx[0], idx[-1] + 1)
