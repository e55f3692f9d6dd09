"""The simulated human of the paper's evaluation, and its metrics.

At each control step the simulated human picks ``z = argmin_{z in Z} J(z)`` over a grid Z of [-1, 1]^d that
contains z = 0 (the released stick), with the simulator as the transition model T (DESIGN section 1):

    J(z) = ||s*_O - s_O(T^H(s, phi(z, s)))||^2 + robot_weight * d(ee, nearest object)^2 (after the same H steps)

* Look-ahead: the decoded action a = phi(z, s) is held for ``horizon`` control steps (H) and simulated with
  ``mujoco.rollout`` from the exact current physics state, all candidates at once.
* Robot part of the goal: s* over object state alone is flat until the arm touches the object (no z changes
  s_O), so the goal's robot part is "end-effector at the object" (the same shaping as the pre-training
  reward), weighted so that object error dominates once the object moves. The same objective serves every
  method, so the comparison stays fair.
* Stopping: the human keeps the stick released (z = 0, which the decoder maps to zero velocity) unless some
  z lowers J by more than ``tolerance`` -- as a person lets go of the stick when no push helps.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout

from ula.envs.base import PandaTaskEnv
from ula.errors import ConfigError
from ula.latent import Decoder


@dataclass(frozen=True)
class HumanConfig:
    """Settings of the simulated human."""

    grid: int = 21
    """Candidate values per latent dimension (odd, so z = 0 is one of them)."""
    horizon: int = 2
    """Control steps each candidate is held for in the look-ahead."""
    robot_weight: float = 0.1
    """Weight of the squared end-effector-to-object distance in J."""
    tolerance: float = 1e-5
    """Least decrease of J (m^2) worth pushing the stick for; otherwise z = 0."""
    threads: int = 2
    """Threads of ``mujoco.rollout``."""

    def __post_init__(self) -> None:
        if self.grid < 3 or self.grid % 2 == 0:
            raise ConfigError(f"human.grid must be odd and >= 3 (z = 0 must be a choice), got {self.grid}")
        if self.horizon < 1:
            raise ConfigError(f"human.horizon must be >= 1, got {self.horizon}")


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
        self.candidates = latent_grid(config.grid, decoder.latent_dim)
        self._scratch = [mujoco.MjData(env.model) for _ in range(config.threads)]
        self._probe = mujoco.MjData(env.model)
        self._err = slice(env.layout.error_slice[0] - 7, env.layout.error_slice[1] - 7)

    def cost(self, data: mujoco.MjData, goal: np.ndarray) -> float:
        """J for the state held in ``data`` (kinematics must be current)."""
        err = self.env.object_state(data)[self._err] - goal
        return float(err @ err + self.config.robot_weight * self.env.ee_to_object(data) ** 2)

    def decide(self, goal: np.ndarray) -> tuple[np.ndarray, float]:
        """Pick z for the current state; returns (z, J of the chosen z)."""
        env, cfg = self.env, self.config
        obs = env.observation()
        actions = self.decoder(self.candidates, obs)
        actions = np.array([env.guard(a) for a in actions])
        n = len(actions)
        ctrl = np.repeat(env.data.ctrl[None], n, axis=0)
        ctrl[:, env.arm_ctrl] = actions
        nstep = cfg.horizon * env.n_substeps
        control = np.repeat(ctrl[:, None, :], nstep, axis=1)
        state0 = env.physics_state()
        states, _ = rollout.rollout(env.model, self._scratch, np.repeat(state0[None], n, axis=0), control,
                                    nstep=nstep)
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        costs = np.empty(n)
        for i in range(n):
            mujoco.mj_setState(env.model, self._probe, states[i, -1], spec)
            mujoco.mj_kinematics(env.model, self._probe)
            costs[i] = self.cost(self._probe, goal)
        best = int(np.argmin(costs))
        if costs[0] - costs[best] <= cfg.tolerance:  # candidates[0] is z = 0
            best = 0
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
    err = slice(*base.layout.error_slice)
    trajectory = [obs[err].copy()]
    inputs = []
    done = False
    while not done:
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
