"""Step 1 of the method: Soft Actor-Critic on the intrinsic reward, with checkpoints that resume.

Layout of a pre-training directory::

    pretrain/
      checkpoint/sac.pt, replay.npz, envs.pt, progress.json        latest resumable state
      checkpoint.next/, checkpoint.old/                            only while a checkpoint is being swapped in
      snapshots/policy_<steps>.pt                                   policies kept for rollouts
      tb/                                                           TensorBoard logs
      policy.pt                                                     final policy

A checkpoint (:mod:`ula.checkpoint`) holds everything the rest of the run depends on: SAC (networks, optimisers,
counters), its replay buffer, the envs mid-episode (physics, time limits, the shared kNN buffer of the intrinsic
reward) and every random generator (Python, numpy, torch, the action space). It is written between two SAC
iterations, after the update that follows its step, so a run killed anywhere and resumed from it makes the same
updates on the same data as one that was never stopped.
"""

from __future__ import annotations

import functools
from dataclasses import field
from pathlib import Path
from typing import Annotated, Any

import gymnasium as gym
import numpy as np
from pydantic import Field
from tqdm import tqdm

from ula import envs
from ula.checkpoint import Checkpoint
from ula.errors import ArtifactError, ConfigError
from ula.reward import IntrinsicReward, RewardConfig
from ula.sac_files import save_policy
from ula.settings import NonNegative, Positive, PositiveFloat, Seed, at_most, settings


@settings
class SACConfig:
    """Soft Actor-Critic settings (stable-baselines3)."""

    hidden: tuple[at_most(4096), ...] = (128, 128)
    """Hidden layer sizes of actor and critics."""
    learning_rate: PositiveFloat = 3e-4
    """Adam learning rate."""
    batch_size: Positive = 256
    """Minibatch size."""
    buffer_size: at_most(10_000_000) = 100_000
    """Replay buffer capacity (transitions); ~11 MB per 100k in checkpoints."""
    learning_starts: NonNegative = 1_000
    """Random-action steps before the first update."""
    train_freq: Positive = 1
    """Steps of the vectorised env (``n_envs`` environment steps each) between updates."""
    gradient_steps: Positive = 1
    """Gradient steps per update. Updates per environment step: ``gradient_steps / (train_freq * n_envs)``."""
    gamma: Annotated[float, Field(gt=0, lt=1)] = 0.95
    """Discount; short horizons suit a reward that changes as the buffer fills."""
    n_steps: Positive = 1
    """Steps of the n-step return in the critic's target (1: plain one-step TD; the ``default`` preset uses 3)."""
    ent_coef: str = "auto"
    """Entropy coefficient ('auto', 'auto_0.1' or a number as text)."""
    target_entropy: float | None = None
    """Target entropy for 'auto' (None: -action_dim). Higher keeps the policy more stochastic."""
    fused_adam: bool = False
    """Actor and critic Adam as torch's fused CPU kernel: the same update in fewer operations (faster:
    ``benchmarks/bench_sac.py``), rounded differently, so a run differs from one without it."""


@settings
class PretrainConfig:
    """Pre-training settings."""

    env: str = "opening"
    """Task name."""
    total_steps: Positive = 40_000
    """Environment steps (10 Hz decisions)."""
    seed: Seed = 0
    """Seed of SAC, the environment and placements."""
    n_envs: Positive = 1
    """Environments stepped side by side (one process), sharing one intrinsic-reward buffer. Each SAC update
    then comes after ``n_envs`` environment steps: fewer updates per step of experience, which makes
    pre-training cheaper where an update costs far more than an environment step (docs/method.md)."""
    checkpoint_every: Positive = 5_000
    """Steps between resumable checkpoints (also kept as rollout snapshots)."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    """Intrinsic reward settings."""
    sac: SACConfig = field(default_factory=SACConfig)
    """SAC settings."""
    progress: bool = True
    """Show a progress bar with the reward terms."""
    torch_threads: Positive = 1
    """Torch intra-op threads. Networks this small train fastest on one thread, and far slower when threads
    contend with other processes (docs/results/summary.md, "Benchmarks")."""
    envelope: bool = True
    """Step the task envs inside the safety envelope (``ula.envs.envelope``: teleoperation's speed, acceleration,
    workspace and position limits, as every stage does), so that the policy explores only where a person's commands
    can take the arm. Off only to measure what it costs (``benchmarks/bench_envelope.py``)."""
    seed_dataset: str | None = None
    """Path of a demonstration dataset (HDF5 from ``ula demos``) whose transitions fill SAC's replay buffer
    before training ("Ours + Teleop"), scored by the intrinsic reward in order; None: no seeding."""

    def __post_init__(self) -> None:
        if self.checkpoint_every % self.n_envs:
            raise ConfigError(f"pretrain.checkpoint_every ({self.checkpoint_every}) must be a multiple of "
                              f"pretrain.n_envs ({self.n_envs})")


class IntrinsicRewardWrapper(gym.Wrapper):
    """Replaces the (zero) task reward by the intrinsic reward; logs the terms in ``info``."""

    def __init__(self, env: gym.Env, config: RewardConfig, reward_fn: IntrinsicReward | None = None) -> None:
        super().__init__(env)
        self._penalty = config.off_table_penalty
        layout = env.unwrapped.layout
        self._slice = slice(*layout.entropy_slice)
        self.reward_fn = reward_fn or IntrinsicReward(config, layout.entropy_slice[1] - layout.entropy_slice[0])

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._start = obs[self._slice].copy()
        self._moved = 0.0
        return obs, info

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        reward, terms = self.reward_fn(obs[self._slice], info["ee_to_object"])
        if self._penalty:
            reward -= self._penalty * info["off_table"]
        self._moved = max(self._moved, float(np.linalg.norm(obs[self._slice] - self._start)))
        info = {**info, **terms, "object_moved": self._moved}
        return obs, reward, terminated, truncated, info


def make_training_env(config: PretrainConfig, reward_fn: IntrinsicReward | None = None) -> IntrinsicRewardWrapper:
    """The task env, in its time limit, with the intrinsic reward (``reward_fn``: a shared one)."""
    return IntrinsicRewardWrapper(envs.make(config.env, envelope=config.envelope), config.reward, reward_fn)


def make_training_vec_env(config: PretrainConfig):
    """``config.n_envs`` training envs in one SB3 ``DummyVecEnv`` (:class:`EnvelopeVecEnv`), sharing one intrinsic
    reward (kNN buffer).

    The envs are stepped in order, so each object state is scored against every state visited before it,
    the other envs' included, as one env's would be.
    """
    from stable_baselines3.common.monitor import Monitor

    first = make_training_env(config)
    rest = [make_training_env(config, first.reward_fn) for _ in range(config.n_envs - 1)]
    # Monitor, as SB3 adds it to a single env it is given (episode returns and lengths in TensorBoard).
    return _vec_env_class()([lambda e=e: Monitor(e) for e in [first, *rest]])


@functools.cache
def _vec_env_class():
    from stable_baselines3.common.vec_env import DummyVecEnv

    class EnvelopeVecEnv(DummyVecEnv):
        """SB3's ``DummyVecEnv`` that makes the n envs' actions safe in one call of the safety envelope (the envs
        hold the same arm, so one env's :meth:`ula.envs.PandaTaskEnv.commands` serves every row, and a row is the
        same in any batch), then steps each env with its own: the commands and trajectories of n separate steps,
        at the envelope's cost for one."""

        def step_async(self, actions: np.ndarray) -> None:
            bases = [env.unwrapped for env in self.envs]
            if bases[0].envelope is not None:
                q, setpoints, previous, moving = (np.stack(x) for x in zip(*(b.arm_state() for b in bases)))
                actions = bases[0].commands(actions, q, setpoints, previous, moving)[0]
                for base in bases:
                    base.next_action_is_safe()
            super().step_async(actions)

    return EnvelopeVecEnv


class _Progress:
    """SB3 callback: progress bar with reward terms, TensorBoard scalars, periodic checkpoints."""

    def __init__(self, run: Pretrainer) -> None:
        from stable_baselines3.common.callbacks import BaseCallback

        outer = self

        class Callback(BaseCallback):
            def _on_step(self) -> bool:
                return outer.on_step(self)

            def _on_rollout_start(self) -> None:
                # The update that follows the checkpoint step is done: the state is the one to resume from.
                if outer.pending:
                    outer.pending = False
                    run.checkpoint.save(self.model, run.env)

            def _on_training_end(self) -> None:
                if outer.bar is not None:
                    outer.bar.close()

        self.callback = Callback()
        self.run = run
        self.bar = None
        self.terms = {"entropy": 0.0, "distance": 0.0}
        self.episode_objects: list[float] = []
        self.episode_moved: list[float] = []
        self.pending = False

    def on_step(self, cb) -> bool:
        run = self.run
        n_envs = run.config.n_envs
        if self.bar is None and run.config.progress:
            self.bar = tqdm(total=run.config.total_steps, initial=cb.model.num_timesteps - n_envs, desc="pretrain",
                            unit="step", dynamic_ncols=True, mininterval=1.0)
        infos, dones = cb.locals["infos"], cb.locals["dones"]
        for key in self.terms:
            value = float(np.mean([info[key] for info in infos]))
            self.terms[key] = 0.99 * self.terms[key] + 0.01 * value
            cb.logger.record(f"intrinsic/{key}", value)
        for info, done in zip(infos, dones):
            if not done:
                continue
            final = float(info["terminal_observation"][run.layout.error_slice[0]])
            self.episode_objects.append(final)
            self.episode_moved.append(info["object_moved"])
            cb.logger.record("intrinsic/final_object_state", final)
            cb.logger.record("intrinsic/object_moved", info["object_moved"])
            if self.bar is not None and len(self.episode_moved) % 20 == 0:
                recent = np.array(self.episode_moved[-20:])
                self.bar.write(f"step {cb.model.num_timesteps}: object moved (max |s_O - s_O(0)|) in the last 20 "
                               f"episodes: mean {recent.mean():.3f}, max {recent.max():.3f}")
        if self.bar is not None:
            self.bar.update(n_envs)
            if cb.n_calls % 50 == 0:
                log_ent = getattr(cb.model, "log_ent_coef", None)
                ent = log_ent.exp().item() if log_ent is not None else float(cb.model.ent_coef_tensor)
                self.bar.set_postfix(entropy=f"{self.terms['entropy']:.2f}", dist=f"{self.terms['distance']:.3f}",
                                     alpha=f"{ent:.3f}")
        # checkpoint_every is a multiple of n_envs (PretrainConfig checks), so the step count meets it exactly.
        # The snapshot is the policy that acted up to this step; the checkpoint follows after the next update.
        if cb.model.num_timesteps % run.config.checkpoint_every == 0:
            run.save_snapshot(cb.model)
            self.pending = True
        return True


class Pretrainer:
    """Runs (or resumes) pre-training in a directory.

    Args:
        config: pre-training settings.
        out: the pre-training directory (created).
    """

    def __init__(self, config: PretrainConfig, out: Path) -> None:
        self.config = config
        self.out = Path(out)
        self.checkpoint = Checkpoint(self.out, config)
        self.snapshots = self.out / "snapshots"
        self.env = make_training_vec_env(config)
        self.reward_fn: IntrinsicReward = self.env.get_attr("reward_fn", [0])[0]
        self.layout = self.env.envs[0].unwrapped.layout

    def _new_model(self):
        from stable_baselines3 import SAC

        cfg = self.config.sac
        ent_coef: Any = cfg.ent_coef
        try:
            ent_coef = float(ent_coef)
        except ValueError:
            pass
        return SAC(
            "MlpPolicy",
            self.env,
            learning_rate=cfg.learning_rate,
            buffer_size=cfg.buffer_size,
            learning_starts=cfg.learning_starts,
            batch_size=cfg.batch_size,
            gamma=cfg.gamma,
            train_freq=cfg.train_freq,
            gradient_steps=cfg.gradient_steps,
            n_steps=cfg.n_steps,
            ent_coef=ent_coef,
            target_entropy=cfg.target_entropy if cfg.target_entropy is not None else "auto",
            policy_kwargs={"net_arch": list(cfg.hidden),
                           "optimizer_kwargs": {"fused": True} if cfg.fused_adam else {}},
            tensorboard_log=str(self.out / "tb"),
            seed=self.config.seed,
            device="cpu",
            verbose=0,
        )

    def save_snapshot(self, model) -> None:
        """Keep the current policy for the rollouts, as ``snapshots/policy_<steps>.pt``."""
        save_policy(model.policy, self.snapshots / f"policy_{int(model.num_timesteps):08d}.pt")

    def resume(self):
        """The SAC model of the latest checkpoint, with the envs, the shared reward and every random generator as
        they were (:class:`ula.checkpoint.Checkpoint`); None if there is no checkpoint."""
        model = self.checkpoint.load(self.env, self._new_model)
        if model is not None:
            self.reward_fn = self.env.get_attr("reward_fn", [0])[0]
        return model

    def seed_replay(self, model, path: Path) -> int:
        """Fill the replay buffer with a demonstration dataset's transitions ("Ours + Teleop").

        Rewards come from this run's intrinsic reward over the dataset's next states in order (which also fills
        its kNN buffer); the reach term uses the dataset's ``/ee_to_object``. Actions are clipped to the action
        space and scaled as SAC stores them; each demonstration's last step is marked as a time-limit end.

        With ``n_envs`` > 1 the buffer has one column per env, each a stream of its own (n-step returns run down
        a column). The transitions, in order, are cut into ``n_envs`` contiguous runs of equal length, one per
        column, each run's last step also marked as a time-limit end, so that no return crosses from one run
        into the next; the last column, where the count does not divide, is made up with the first transitions
        again (fewer than ``n_envs`` of them stored twice). With one env this is the dataset in order. Returns
        the number of transitions in the dataset.
        """
        import h5py

        from ula.data import Dataset

        demos = Dataset.load(path)
        if demos.env_id != envs.env_id(self.config.env) or demos.layout != self.layout:
            raise ArtifactError(f"seed dataset {path} is for '{demos.env_id}', not '{envs.env_id(self.config.env)}' "
                                "(or has another state layout); make one with `ula demos` for this env")
        with h5py.File(path, "r") as f:
            if "ee_to_object" not in f:
                raise ArtifactError(f"seed dataset {path} has no /ee_to_object (reach term); make it with `ula demos`")
            dist = f["ee_to_object"][:]
        n, k = len(demos), self.config.n_envs
        sl = slice(*self.layout.entropy_slice)
        rewards = np.array([self.reward_fn(demos.next_observations[i, sl], float(dist[i]))[0] for i in range(n)])
        space = self.env.action_space
        actions = model.policy.scale_action(np.clip(demos.actions, space.low, space.high))
        rows = -(-n // k)
        index = (np.arange(rows * k) % n).reshape(k, rows).T  # (rows, k): column j holds run j
        ends = np.append(demos.episode[1:] != demos.episode[:-1], True)[index]
        ends[:-1] |= index[1:] != index[:-1] + 1  # where a column wraps to the first transitions
        ends[-1] = True
        for r in range(rows):
            i = index[r]
            # A demonstration's last step ends its episode as a time limit does: the critic still bootstraps
            # from it, and an n-step return never runs on into the next demonstration.
            model.replay_buffer.add(demos.observations[i], demos.next_observations[i], actions[i], rewards[i],
                                    ends[r], [{"TimeLimit.truncated": bool(e)} for e in ends[r]])
        return n

    def run(self) -> Path:
        """Train to ``total_steps`` (resuming from the latest checkpoint); returns the final policy path."""
        import torch

        torch.set_num_threads(self.config.torch_threads)
        final = self.out / "policy.pt"
        model = self.resume()
        if model is None:
            model = self._new_model()
            if self.config.seed_dataset is not None:
                self.seed_replay(model, Path(self.config.seed_dataset))
        remaining = self.config.total_steps - int(model.num_timesteps)
        if remaining > 0:
            cb = _Progress(self)
            model.learn(remaining, callback=cb.callback, reset_num_timesteps=False, tb_log_name="sac")
            self.save_snapshot(model)  # the final policy, after its last update
            self.checkpoint.save(model, self.env)
            self.episode_objects = cb.episode_objects
        save_policy(model.policy, final)
        return final
