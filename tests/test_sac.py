"""LeanSAC's update step against stable-baselines3's own: the same numbers, bit for bit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from stable_baselines3 import SAC

from ula.config import load_preset
from ula.errors import TrainingError
from ula.pretrain import PretrainConfig, Pretrainer
from ula.sac import LeanSAC

DEFAULT_SAC = load_preset("default", "opening", 0).pretrain.sac


def _filled(algorithm, sac, tmp_path, steps: int = 240):
    """A model of ``algorithm`` whose replay buffer holds ``steps`` env steps and that has made no update yet
    (two env steps side by side, as the default preset steps eight)."""
    config = PretrainConfig(total_steps=steps, n_envs=2, checkpoint_every=steps, progress=False,
                            sac=dataclasses.replace(sac, learning_starts=steps + 1, hidden=(32, 32), batch_size=64))
    model = Pretrainer(config, tmp_path / algorithm.__name__)._new_model(algorithm)
    model.learn(steps)
    return model


def _updated(model, updates: int, calls: int = 3) -> dict[str, float]:
    """Make ``updates`` updates in ``calls`` calls of train() from one random state; returns the logged values."""
    torch.manual_seed(7)
    np.random.seed(7)
    for _ in range(calls):
        model.train(updates // calls, batch_size=model.batch_size)
        logged = dict(model.logger.name_to_value)
    return logged


def _tensors(model) -> dict[str, torch.Tensor]:
    out = {f"policy.{k}": v.clone() for k, v in model.policy.state_dict().items()}
    for name in ("actor", "critic"):
        for i, group in enumerate(getattr(model, name).optimizer.state_dict()["state"].values()):
            out.update({f"{name}.adam.{i}.{k}": v.clone() for k, v in group.items() if torch.is_tensor(v)})
    if model.log_ent_coef is not None:
        out["log_ent_coef"] = model.log_ent_coef.detach().clone()
    return out


@pytest.mark.parametrize("sac", [
    DEFAULT_SAC,  # fused Adam, 3-step returns, automatic entropy coefficient
    dataclasses.replace(DEFAULT_SAC, fused_adam=False, n_steps=1, ent_coef="0.05"),  # fixed coefficient
], ids=["default", "fixed-entropy"])
def test_lean_updates_equal_sb3s_bit_for_bit(sac, tmp_path):
    stock, lean = _filled(SAC, sac, tmp_path), _filled(LeanSAC, sac, tmp_path)
    before = _tensors(stock)
    assert all(torch.equal(before[k], v) for k, v in _tensors(lean).items())  # the same start
    logged_stock, logged_lean = _updated(stock, 30), _updated(lean, 30)
    after_stock, after_lean = _tensors(stock), _tensors(lean)
    assert after_stock.keys() == after_lean.keys()
    changed = [k for k in before if not torch.equal(before[k], after_stock[k])]  # Adam's state is new after
    assert any(k.startswith("policy.critic_target.") for k in changed)
    assert any(k.startswith("policy.actor.") for k in changed) and any(k.startswith("actor.adam") for k in after_stock)
    assert [k for k in after_stock if not torch.equal(after_stock[k], after_lean[k])] == []
    assert logged_stock == logged_lean
    assert lean._n_updates == stock._n_updates == 30


def test_lean_policy_acts_as_sb3s(tmp_path):
    stock, lean = _filled(SAC, DEFAULT_SAC, tmp_path), _filled(LeanSAC, DEFAULT_SAC, tmp_path)
    obs = stock._last_obs
    for deterministic in (True, False):
        torch.manual_seed(3)
        a = stock.predict(obs, deterministic=deterministic)[0]
        torch.manual_seed(3)
        b = lean.predict(obs, deterministic=deterministic)[0]
        assert np.array_equal(a, b)


def test_a_diverged_critic_stops_training_with_an_error(tmp_path):
    lean = _filled(LeanSAC, DEFAULT_SAC, tmp_path)
    lean.replay_buffer.rewards[:] = np.nan
    with pytest.raises(TrainingError, match="SAC diverged: the critic loss is nan at update 0"):
        lean.train(1, batch_size=lean.batch_size)
