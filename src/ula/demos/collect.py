"""Collect demonstration datasets: participants x task scripts -> :class:`DemoDataset` (the ula dataset format).

Episodes cycle through the participants (episode i: participant i mod n); each is reset with seed
``seeds.demo_episodes(seed) + i`` (placement, start state) and runs its script to the end or to the env's time limit.
Actions are the joint velocities sent to the arm (after the command guard). Gaussian noise of std ``sigma``
rad/s is then added to the *recorded* actions and clipped to the action space, as the paper added noise to the
demonstrated actions; the states stay those of the executed demonstration (``noise_in_execution=True`` sends
the noisy command instead, so the states follow it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ula import envs, seeds
from ula.data import Dataset
from ula.demos.participants import kinesthetic_participants, teleop_participants
from ula.demos.tasks import SCRIPTS, PhaseFollower
from ula.envs.arm import ArmKinematics
from ula.errors import ArtifactError, ConfigError

KINDS = ("teleop", "kinesthetic")
DEFAULT_PAIRS = {"kinesthetic": 23_500, "teleop": 16_300}  # the paper's average |D| per method
N_PARTICIPANTS = 7  # as in the paper's study
EPISODE_STEPS = 150  # 15 s at 10 Hz: a demonstration may take longer than a pre-training episode (10 s)


@dataclass
class DemoDataset(Dataset):
    """A :class:`ula.data.Dataset` that also keeps, per pair, the end-effector's distance to the nearest object
    after the step (m): the reach term of the intrinsic reward, needed to seed pre-training's replay buffer.
    Saved as the extra HDF5 array ``/ee_to_object`` (N,), which readers of the plain format ignore."""

    ee_to_object: np.ndarray | None = None

    @classmethod
    def load(cls, path: Path) -> DemoDataset:
        """A dataset file with its ``/ee_to_object`` where it has one (None where not: a rollout dataset)."""
        dataset = super().load(path)
        with h5py.File(path, "r") as f:
            if "ee_to_object" in f:
                dataset.ee_to_object = f["ee_to_object"][:]
        if dataset.ee_to_object is not None and dataset.ee_to_object.shape != (len(dataset),):
            raise ArtifactError(f"dataset file {path}: /ee_to_object has shape {dataset.ee_to_object.shape}, not "
                                f"({len(dataset)},)")
        return dataset

    def save(self, path: Path) -> Path:
        path = super().save(path)
        if self.ee_to_object is not None:
            with h5py.File(path, "a") as f:
                f.create_dataset("ee_to_object", data=np.asarray(self.ee_to_object, dtype=np.float64))
        return path


def run_episode(env: envs.PandaTaskEnv, participant: Any, script_rng: np.random.Generator, seed: int,
                max_steps: int = EPISODE_STEPS) -> tuple[dict[str, list], list[Any]]:
    """One demonstration (of any task with a script, :data:`ula.demos.tasks.SCRIPTS`); returns the recorded lists
    (obs, act, next, dist) and the script's goals. A phase's gripper command is given before its steps."""
    kin = ArmKinematics(env)
    if env.task.name not in SCRIPTS:
        raise ConfigError(f"no task script for '{env.task.name}'; scripts exist for {', '.join(SCRIPTS)}")
    script = SCRIPTS[env.task.name](env, kin)
    obs, _ = env.reset(seed=seed, options=script.start_options(script_rng))
    rec: dict[str, list] = {"obs": [], "act": [], "next": [], "dist": []}
    follower = PhaseFollower(script.phases(script_rng), kin, getattr(participant, "free_yaw", False))
    while len(rec["act"]) < max_steps and (now := follower.next()) is not None:
        phase, target = now
        if phase.gripper is not None:
            env.set_gripper(phase.gripper)
        command = np.zeros(7) if target is None else participant.command(kin, target, phase, follower.memory)
        sent = env.apply_command(command)
        nxt, _, _, _, info = env.step(sent)
        rec["obs"].append(obs), rec["act"].append(sent), rec["next"].append(nxt)
        rec["dist"].append(info["ee_to_object"])
        obs = nxt
    return rec, script.goals


def _task_name(env: envs.PandaTaskEnv) -> str:
    if not env.task.demonstrator:
        demonstrators = [name for name, task in envs.TASKS.items() if task.demonstrator]
        raise ConfigError(f"no demonstrator for '{env.task.name}'; demonstrators exist for {', '.join(demonstrators)}")
    return env.task.name


def collect_demos(env_name: str, kind: str, n_pairs: int, seed: int, sigma: float = 0.0,
                  noise_in_execution: bool = False) -> DemoDataset:
    """Scripted demonstrations of a task, as a dataset of ``n_pairs`` (s, a) pairs.

    Args:
        env_name: task name (opening, pouring, pushing, reaching, scooping).
        kind: "teleop" (joystick end-effector control) or "kinesthetic" (guided joint motions).
        n_pairs: pairs to collect (whole episodes, the last one cut); the paper's sizes are
            :data:`DEFAULT_PAIRS`.
        seed: seed of participants, placements, start states, goals and noise.
        sigma: std of the zero-mean Gaussian noise added to the actions, rad/s (the paper: 0, 0.01, 0.1).
        noise_in_execution: send the noisy command to the arm (states follow it) instead of adding the noise
            to the recorded actions only.

    Returns:
        the dataset; ``source`` holds kind, participants (ids and settings), the participant of each
        episode, sigma, seed and each episode's goals.
    """
    if kind not in KINDS:
        raise ConfigError(f"demonstration kind must be one of {', '.join(KINDS)}, got '{kind}'")
    if n_pairs < 1 or not sigma >= 0:
        raise ConfigError(f"n_pairs must be >= 1 and sigma >= 0, got {n_pairs} and {sigma}")
    make = teleop_participants if kind == "teleop" else kinesthetic_participants
    participants = make(N_PARTICIPANTS, seed)
    wrapped = envs.make(env_name)
    env = wrapped.unwrapped
    _task_name(env)  # no demonstrator for this env: one clear error before any work
    noise_rng = np.random.default_rng([seed, 3])
    obs_l, act_l, next_l, ep_l, dist_l, who, goals = [], [], [], [], [], [], []
    episode = 0
    while len(act_l) < n_pairs:
        participant = participants[episode % len(participants)]
        script_rng = np.random.default_rng([seed, 4, episode])
        if noise_in_execution and sigma > 0:
            participant = _Noisy(participant, sigma, noise_rng)
        rec, ep_goals = run_episode(env, participant, script_rng, seed=seeds.demo_episodes(seed) + episode)
        obs_l += rec["obs"]
        act_l += rec["act"]
        next_l += rec["next"]
        dist_l += rec["dist"]
        ep_l += [episode] * len(rec["act"])
        who.append(participants[episode % len(participants)].pid)
        goals.append(ep_goals)
        episode += 1
    actions = np.array(act_l[:n_pairs])
    if sigma > 0 and not noise_in_execution:
        actions = np.clip(actions + noise_rng.normal(0.0, sigma, actions.shape), -env.qd_limit, env.qd_limit)
    wrapped.close()
    source = _jsonable({"kind": f"{kind}-demos", "demonstrator": kind, "participants": [p.to_dict() for p in participants],
              "participant_ids": [p.pid for p in participants], "episode_participant": who[: ep_l[n_pairs - 1] + 1],
              "sigma": float(sigma), "noise_in_execution": noise_in_execution, "seed": seed,
              "episode_goals": goals[: ep_l[n_pairs - 1] + 1]})
    return DemoDataset(observations=np.array(obs_l[:n_pairs]), actions=actions,
                       next_observations=np.array(next_l[:n_pairs]), episode=np.array(ep_l[:n_pairs], dtype=np.int32),
                       env_id=envs.env_id(env_name), layout=env.layout, source=source,
                       ee_to_object=np.array(dist_l[:n_pairs]))


class _Noisy:
    """A participant whose commands carry Gaussian noise (rad/s)."""

    def __init__(self, inner: Any, sigma: float, rng: np.random.Generator) -> None:
        self.inner, self.sigma, self.rng = inner, sigma, rng

    def command(self, *args: Any) -> np.ndarray:
        return self.inner.command(*args) + self.rng.normal(0.0, self.sigma, 7)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return [float(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


def dataset_name(kind: str, sigma: float = 0.0) -> str:
    """File name of a demonstration dataset: ``teleop.h5``, ``teleop_0.01.h5``, ``kinesthetic.h5``."""
    return f"{kind}.h5" if sigma == 0 else f"{kind}_{sigma:g}.h5"
