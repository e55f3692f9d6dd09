"""SAC's policies and training state as files that carry data only.

stable-baselines3's own formats (``policy.save``, ``model.save``, ``save_replay_buffer``) pickle Python objects
(spaces, schedules, classes, the buffer itself), and loading them runs whatever a crafted file asks for. ula
writes and reads only tensors, arrays and plain values (:func:`ula.files.save_data`, loaded with torch's
weights-only unpickler); the objects are rebuilt from ula's own settings and filled with the saved numbers.

A policy snapshot (``pretrain/snapshots/policy_<steps>.pt``, ``pretrain/policy.pt``) holds the policy's state
dict, its hidden layer sizes and the bounds of its observation and action spaces.
"""

from __future__ import annotations

import pickle
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from ula.errors import ArtifactError
from ula.files import atomic_path, load_data, save_data

POLICY_FORMAT = "ula-sac-policy"
POLICY_FORMAT_VERSION = 1

LEGACY_HINT = ("was written by an older ula as a pickle, which runs code when it is read, so it is not read; "
               "pre-train again into a new --out")
"""How every file of the old pickled formats is answered."""


def refuse_unsafe(exc: Exception, what: str) -> ArtifactError | None:
    """The answer to a file the weights-only unpickler refused (an older ula's pickle, or a crafted one); None
    for other errors (a damaged file)."""
    if isinstance(exc, pickle.UnpicklingError) and "GLOBAL" in str(exc):
        return ArtifactError(f"{what} holds Python objects, not only data: it {LEGACY_HINT}")
    return None


def save_policy(policy: Any, path: Path) -> Path:
    """Write an SB3 ``SACPolicy`` as a data-only snapshot (module docstring)."""
    obs, act = policy.observation_space, policy.action_space
    return save_data(path, {
        "format": POLICY_FORMAT, "format_version": POLICY_FORMAT_VERSION, "net_arch": list(policy.net_arch),
        "observation_space": {"low": obs.low, "high": obs.high},
        "action_space": {"low": act.low, "high": act.high},
        "state_dict": dict(policy.state_dict())})


def load_policy(path: Path) -> Any:
    """The SB3 ``SACPolicy`` of a snapshot written by :func:`save_policy`. Raises :class:`ArtifactError` for a
    missing, damaged or foreign file, and for an older ula's pickled snapshot (without reading it)."""
    import gymnasium as gym
    import torch
    from stable_baselines3.sac.policies import SACPolicy

    path = Path(path)
    if not path.exists():
        raise ArtifactError(f"policy file {path} does not exist; run `ula pretrain` first")
    try:
        blob = load_data(path)
        if not isinstance(blob, dict) or blob.get("format") != POLICY_FORMAT:
            raise ArtifactError(f"{path} is not a ula policy snapshot")
        if blob.get("format_version") != POLICY_FORMAT_VERSION:
            raise ArtifactError(f"policy file {path} has format version {blob.get('format_version')}; this ula reads "
                                f"{POLICY_FORMAT_VERSION}")
        spaces = {k: gym.spaces.Box(np.asarray(blob[k]["low"]), np.asarray(blob[k]["high"]),
                                    dtype=np.asarray(blob[k]["low"]).dtype)
                  for k in ("observation_space", "action_space")}
        policy = SACPolicy(spaces["observation_space"], spaces["action_space"], lambda _: 0.0,
                           net_arch=[int(n) for n in blob["net_arch"]])
        policy.load_state_dict(blob["state_dict"])
    except ArtifactError:
        raise
    except Exception as exc:  # torch, numpy and gymnasium raise many types for a damaged file
        raise refuse_unsafe(exc, f"policy file {path}") or ArtifactError(
            f"policy file {path} is corrupt ({type(exc).__name__}: {exc})") from exc
    if not all(torch.isfinite(v).all() for v in policy.state_dict().values() if v.is_floating_point()):
        raise ArtifactError(f"policy file {path} holds NaN or inf weights; pre-train again")
    return policy.to("cpu")


_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def model_state(model: Any) -> dict[str, Any]:
    """What an SB3 SAC model learned and counted, as plain data: networks, optimisers, the entropy coefficient,
    the step counters, the last observations and the episode statistics."""
    ent_opt = model.ent_coef_optimizer
    return {
        "policy": dict(model.policy.state_dict()),
        "actor_optimizer": model.actor.optimizer.state_dict(),
        "critic_optimizer": model.critic.optimizer.state_dict(),
        "ent_coef_optimizer": None if ent_opt is None else ent_opt.state_dict(),
        "log_ent_coef": None if ent_opt is None else model.log_ent_coef.detach().clone(),
        "num_timesteps": int(model.num_timesteps), "n_updates": int(model._n_updates),
        "episode_num": int(model._episode_num), "progress_remaining": float(model._current_progress_remaining),
        "last_obs": model._last_obs, "last_episode_starts": model._last_episode_starts,
        "ep_info_buffer": [dict(e) for e in model.ep_info_buffer or ()],
        "ep_success_buffer": list(model.ep_success_buffer or ()),
    }


def set_model_state(model: Any, state: dict[str, Any]) -> None:
    """Put a fresh SAC model, built with the settings ``state`` was saved with, into that state."""
    import torch

    model.policy.load_state_dict(state["policy"])
    model.actor.optimizer.load_state_dict(state["actor_optimizer"])
    model.critic.optimizer.load_state_dict(state["critic_optimizer"])
    if (model.ent_coef_optimizer is None) != (state["ent_coef_optimizer"] is None):
        raise ValueError("the entropy coefficient is learned in one and fixed in the other")
    if model.ent_coef_optimizer is not None:
        with torch.no_grad():  # in place: the optimiser holds this tensor
            model.log_ent_coef.copy_(state["log_ent_coef"])
        model.ent_coef_optimizer.load_state_dict(state["ent_coef_optimizer"])
    model.num_timesteps, model._n_updates = int(state["num_timesteps"]), int(state["n_updates"])
    model._episode_num = int(state["episode_num"])
    model._current_progress_remaining = float(state["progress_remaining"])
    model._last_obs = None if state["last_obs"] is None else np.asarray(state["last_obs"], dtype=np.float64)
    model._last_episode_starts = state["last_episode_starts"]
    model.ep_info_buffer = deque(state["ep_info_buffer"], maxlen=model._stats_window_size)
    model.ep_success_buffer = deque(state["ep_success_buffer"], maxlen=model._stats_window_size)


def save_replay(buffer: Any, path: Path) -> Path:
    """Write the filled rows of an SB3 replay buffer (plain or n-step) as an ``.npz`` of arrays, atomically."""
    rows = buffer.buffer_size if buffer.full else buffer.pos
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, pos=np.int64(buffer.pos), full=np.bool_(buffer.full),
                 **{name: getattr(buffer, name)[:rows] for name in _BUFFER_ARRAYS})
    return Path(path)


def load_replay(buffer: Any, path: Path) -> None:
    """Fill a fresh replay buffer of the same capacity and spaces from :func:`save_replay`'s file (read without
    pickles). Raises ``ValueError`` for arrays that do not fit it."""
    with np.load(path, allow_pickle=False) as f:
        pos, full = int(f["pos"]), bool(f["full"])
        rows = buffer.buffer_size if full else pos
        if not 0 <= pos < buffer.buffer_size:
            raise ValueError(f"position {pos} outside a buffer of {buffer.buffer_size}")
        for name in _BUFFER_ARRAYS:
            target, saved = getattr(buffer, name), f[name]
            if saved.shape != (rows, *target.shape[1:]) or saved.dtype != target.dtype:
                raise ValueError(f"/{name} has shape {saved.shape} {saved.dtype}, not {(rows, *target.shape[1:])} "
                                 f"{target.dtype}")
            target[:rows] = saved
    buffer.pos, buffer.full = pos, full
