"""stable-baselines3's SAC with a leaner update step: the same arithmetic, in the same order, with less around it.

The networks here are small (2x128), so an SB3 update on this CPU costs more in per-call overhead than in
arithmetic. :class:`LeanSAC` keeps SB3's networks, optimisers, replay buffer, loop, saving and loading, and
replaces only :meth:`SAC.train` (and the policy's mode switch) by a version that leaves out work whose result is
never used:

* switching the networks between training and evaluation mode at every update and every action (they have no
  dropout or batch norm, so the mode changes nothing);
* torch's argument checks of the action distributions (replaced by one check that the losses are finite, which
  also catches a diverged actor);
* the critics' parameter gradients of the actor's loss (SB3 computes them and clears them, unused, before the
  critics' next step);
* the target networks' Polyak average as one fused operation per term instead of one per tensor.

Every parameter, optimiser state and logged value comes out bit for bit as with SB3's ``SAC.train``
(``tests/test_sac.py``); only the time differs (``benchmarks/bench_pretrain.py``).
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from typing import ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from stable_baselines3 import SAC
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.sac.policies import MlpPolicy

from ula.errors import TrainingError


class LeanMlpPolicy(MlpPolicy):
    """SB3's SAC ``MlpPolicy`` that skips a mode switch to the mode it is already in."""

    def set_training_mode(self, mode: bool) -> None:
        if mode != self.training:
            super().set_training_mode(mode)


@contextmanager
def _unchecked_distributions():
    """torch.distributions without argument validation, restored on exit."""
    before = torch.distributions.Distribution._validate_args
    torch.distributions.Distribution.set_default_validate_args(False)
    try:
        yield
    finally:
        torch.distributions.Distribution.set_default_validate_args(before)


def _finite(value: float, what: str, update: int) -> float:
    if not math.isfinite(value):
        raise TrainingError(f"SAC diverged: the {what} is {value} at update {update} (a reward or learning rate "
                            "too large for this scene?); the last checkpoint is kept")
    return value


class LeanSAC(SAC):
    """SB3's SAC whose update step does only the work that changes its result (module docstring)."""

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {**SAC.policy_aliases, "MlpPolicy": LeanMlpPolicy}

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """``gradient_steps`` SAC updates, as SB3's ``SAC.train`` makes them."""
        actor, critic, target = self.actor, self.critic, self.critic_target
        critic_params, target_params = list(critic.parameters()), list(target.parameters())
        optimizers = [actor.optimizer, critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        ent_coef_losses, ent_coefs, actor_losses, critic_losses = [], [], [], []
        with _unchecked_distributions():
            for gradient_step in range(gradient_steps):
                update = self._n_updates + gradient_step
                data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
                discounts = data.discounts if data.discounts is not None else self.gamma
                if self.use_sde:
                    actor.reset_noise()
                actions_pi, log_prob = actor.action_log_prob(data.observations)
                log_prob = log_prob.reshape(-1, 1)

                if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                    ent_coef = torch.exp(self.log_ent_coef.detach())
                    ent_coef_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
                    ent_coef_losses.append(_finite(ent_coef_loss.item(), "entropy coefficient's loss", update))
                    ent_coefs.append(ent_coef.item())
                    self.ent_coef_optimizer.zero_grad()
                    ent_coef_loss.backward()
                    self.ent_coef_optimizer.step()
                else:
                    ent_coef = self.ent_coef_tensor
                    ent_coefs.append(ent_coef.item())

                with torch.no_grad():
                    next_actions, next_log_prob = actor.action_log_prob(data.next_observations)
                    next_q = torch.cat(target(data.next_observations, next_actions), dim=1)
                    next_q, _ = torch.min(next_q, dim=1, keepdim=True)
                    next_q = next_q - ent_coef * next_log_prob.reshape(-1, 1)
                    target_q = data.rewards + (1 - data.dones) * discounts * next_q

                current_q = critic(data.observations, data.actions)
                critic_loss = 0.5 * sum(F.mse_loss(q, target_q) for q in current_q)
                critic_losses.append(_finite(critic_loss.item(), "critic loss", update))
                critic.optimizer.zero_grad()
                critic_loss.backward()
                critic.optimizer.step()

                # The actor's loss through the critics: only the actor's gradients are wanted.
                for p in critic_params:
                    p.requires_grad_(False)
                try:
                    q_pi = torch.cat(critic(data.observations, actions_pi), dim=1)
                    min_q_pi, _ = torch.min(q_pi, dim=1, keepdim=True)
                    actor_loss = (ent_coef * log_prob - min_q_pi).mean()
                    actor_losses.append(_finite(actor_loss.item(), "actor loss", update))
                    actor.optimizer.zero_grad()
                    actor_loss.backward()
                    actor.optimizer.step()
                finally:
                    for p in critic_params:
                        p.requires_grad_(True)

                if gradient_step % self.target_update_interval == 0:
                    with torch.no_grad():
                        torch._foreach_mul_(target_params, 1 - self.tau)
                        torch._foreach_add_(target_params, critic_params, alpha=self.tau)
                    if self.batch_norm_stats:  # none in these networks
                        polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", np.mean(ent_coefs))
        self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
        if ent_coef_losses:
            self.logger.record("train/ent_coef_loss", np.mean(ent_coef_losses))
