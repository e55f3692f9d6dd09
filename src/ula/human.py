"""The simulated human of the paper's evaluation, and its metrics.

At each control step the simulated human picks ``z = argmin_{z in Z} J(z)`` over a grid Z of [-1, 1]^d that
contains z = 0 (the released stick), with the simulator as the transition model T (DESIGN section 1):

    J(z) = ||s*_O - s_O(T^H(s, phi(z, s)))||^2 + robot_weight * d(ee, nearest object)^2 (after the same H steps)

* Look-ahead: each candidate z is held for ``horizon`` control steps (H), as a person holds the stick; the
  action is re-decoded from the simulated state at every step (a_h = phi(z, s_h)), and the physics is run
  with ``mujoco.rollout`` from the exact current physics state, all candidates at once.
* Robot part of the goal: s* over object state alone is flat until the arm touches the object (no z changes
  s_O), so the goal's robot part is "end-effector at the object" (the same shaping as the pre-training
  reward), weighted so that object error dominates once the object moves. The same objective serves every
  method, so the comparison stays fair.
* Stopping: the human keeps the stick released (z = 0, which the decoder maps to zero velocity) unless some
  z lowers J by more than ``tolerance`` -- as a person lets go of the stick when no push helps. Once the
  stick is released and nothing moves, the human stays put (the same state gives the same choice).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout

from ula.envs import robot
from ula.envs.base import PandaTaskEnv
from ula.errors import ConfigError
from ula.latent import Decoder


@dataclass(frozen=True)
class HumanConfig:
    """Settings of the simulated human."""

    grid: int = 11
    """Candidate values per latent dimension (odd, so z = 0 is one of them)."""
    horizon: int = 8
    """Control steps each candidate is held for in the look-ahead (0.8 s at 10 Hz)."""
    robot_weight: float = 0.1
    """Weight of the squared end-effector-to-object distance in J."""
    tolerance: float = 1e-5
    """Least decrease of J (m^2) worth pushing the stick for; otherwise z = 0."""
    replan_every: int = 2
    """Control steps between decisions; z is held in between (0.2 s, a person's reaction time)."""
    threads: int = 2
    """Threads of ``mujoco.rollout``."""
    rest_tolerance: float = 1e-6
    """Largest change of the state (rad, m) that counts as "nothing moved" after releasing the stick."""
    max_candidates: int | None = None
    """Cap on the number of candidates grid^d per decision (None: no cap): the grid shrinks to the largest odd
    size within it, e.g. 25 keeps 11 values for a 1-D latent and 5 x 5 for a 2-D one. The look-ahead's cost is
    proportional to the candidates."""

    def grid_size(self, latent_dim: int) -> int:
        """Candidate values per dimension for a ``latent_dim``-D latent (``grid`` within ``max_candidates``)."""
        g = self.grid
        while self.max_candidates is not None and g > 3 and g ** latent_dim > self.max_candidates:
            g -= 2
        return g

    def __post_init__(self) -> None:
        if self.grid < 3 or self.grid % 2 == 0:
            raise ConfigError(f"human.grid must be odd and >= 3 (z = 0 must be a choice), got {self.grid}")
        if self.horizon < 1:
            raise ConfigError(f"human.horizon must be >= 1, got {self.horizon}")
        if self.replan_every < 1:
            raise ConfigError(f"human.replan_every must be >= 1, got {self.replan_every}")
        if self.max_candidates is not None and self.max_candidates < 3:
            raise ConfigError(f"human.max_candidates must be >= 3, got {self.max_candidates}")


def latent_grid(grid: int, latent_dim: int) -> np.ndarray:
    """(grid^d, d) candidate inputs over [-1, 1]^d, z = 0 first."""
    axis = np.linspace(-1.0, 1.0, grid)
    z = np.array(list(itertools.product(axis, repeat=latent_dim)))
    order = np.argsort(np.linalg.norm(z, axis=1), kind="stable")
    return z[order]


class SimulatedHuman:
    """Greedy goal-directed user of a decoder in one environment.

    Args:
        env: the (unwrapped) task environment being driven.
        decoder: the latent-action decoder.
        config: settings.
    """

    def __init__(self, env: PandaTaskEnv, decoder: Decoder, config: HumanConfig) -> None:
        decoder.check_env(env.spec.id if env.spec else decoder.env_id, env.layout)
        self.env = env
        self.decoder = decoder
        self.config = config
        self.candidates = latent_grid(config.grid_size(decoder.latent_dim), decoder.latent_dim)
        self._pool = rollout.Rollout(nthread=config.threads)
        self._scratch = [mujoco.MjData(env.model) for _ in range(config.threads)]
        self._probe = mujoco.MjData(env.model)
        self._err = slice(env.layout.error_slice[0] - 7, env.layout.error_slice[1] - 7)
        # Full-physics state vectors are (time, qpos, qvel, act, ...): where the arm's joints and set-points are.
        self._state_q = 1 + env._arm_qpos
        self._state_act = 1 + env.model.nq + env.model.nv + env._arm_act

    def close(self) -> None:
        """Stop the look-ahead thread pool."""
        self._pool.close()

    def cost(self, data: mujoco.MjData, goal: np.ndarray) -> float:
        """J for the state held in ``data`` (kinematics must be current)."""
        err = self.env.object_state(data)[self._err] - goal
        return float(err @ err + self.config.robot_weight * self.env.ee_to_object(data) ** 2)

    def lookahead(self, goal: np.ndarray) -> np.ndarray:
        """J of every candidate z held for ``horizon`` control steps, re-decoded at every step."""
        env, cfg = self.env, self.config
        n = len(self.candidates)
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        states = np.repeat(env.physics_state()[None], n, axis=0)
        obs = np.repeat(env.observation()[None], n, axis=0)
        ctrl = np.repeat(env.data.ctrl[None], n, axis=0)
        costs = np.empty(n)
        for _ in range(cfg.horizon):
            actions = self.decoder(self.candidates, obs)
            previous = ctrl[:, env.arm_ctrl].copy()
            for i in range(n):
                ctrl[i, env.arm_ctrl] = robot.guard_velocity(actions[i], obs[i, :7], env.control_dt, env.qd_limit)
            # As env.apply_command: the servo set-point rules (no wind-up, brake on release).
            states[:, self._state_act] = env.servo.setpoint(
                states[:, self._state_act], states[:, self._state_q], ctrl[:, env.arm_ctrl], previous)
            control = np.repeat(ctrl[:, None, :], env.n_substeps, axis=1)
            traj, _ = self._pool.rollout(env.model, self._scratch, states, control, nstep=env.n_substeps)
            states = traj[:, -1]
            for i in range(n):
                mujoco.mj_setState(env.model, self._probe, states[i], spec)
                mujoco.mj_kinematics(env.model, self._probe)
                obs[i] = env.observation(self._probe)
                costs[i] = self.cost(self._probe, goal)
        return costs

    def reset(self) -> None:
        """Forget the previous decision (call at the start of an episode)."""
        self._rest: tuple[np.ndarray, np.ndarray, float] | None = None

    def decide(self, goal: np.ndarray) -> tuple[np.ndarray, float]:
        """Pick z for the current state; returns (z, J of the chosen z).

        A human who let go of the stick while nothing moves keeps it released: if the last choice was z = 0
        and the state has not changed since (within ``rest_tolerance``), the look-ahead would see the same
        state again, so it is skipped.
        """
        obs = self.env.observation()
        rest = getattr(self, "_rest", None)
        if (rest is not None and np.array_equal(goal, rest[1])
                and np.max(np.abs(obs - rest[0])) <= self.config.rest_tolerance):
            return self.candidates[0], rest[2]
        costs = self.lookahead(goal)
        best = int(np.argmin(costs))
        if costs[0] - costs[best] <= self.config.tolerance:  # candidates[0] is z = 0
            best = 0
        self._rest = (obs, np.array(goal, copy=True), float(costs[0])) if best == 0 else None
        return self.candidates[best], float(costs[best])


def run_episode(env: Any, human: SimulatedHuman, goal: np.ndarray, options: dict[str, Any], seed: int
                ) -> dict[str, Any]:
    """Drive one episode toward ``goal`` and measure it.

    Returns:
        dict with 'final_error' (distance between goal and final object state), 'closest_error' (the paper's
        metric: distance to the closest object state reached), 'trajectory' (object error part per step)
        and 'z' (inputs chosen).
    """
    base: PandaTaskEnv = env.unwrapped
    obs, _ = env.reset(seed=seed, options=options)
    human.reset()
    err = slice(*base.layout.error_slice)
    trajectory = [obs[err].copy()]
    inputs = []
    done = False
    while not done:
        if len(inputs) % human.config.replan_every == 0:
            z, _ = human.decide(goal)
        action = human.decoder(z[None], obs)[0]
        obs, _, terminated, truncated, _ = env.step(action)
        trajectory.append(obs[err].copy())
        inputs.append(z)
        done = terminated or truncated
    traj = np.array(trajectory)
    dist = np.linalg.norm(traj - goal, axis=1)
    return {
        "final_error": float(dist[-1]),
        "closest_error": float(dist.min()),
        "trajectory": traj.tolist(),
        "z": np.array(inputs).tolist(),
    }
