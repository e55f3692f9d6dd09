"""A pre-training's resumable state on disk, replaced whole so that a kill at any moment leaves one to resume.

``checkpoint/`` holds SAC (``sac.pt``: networks, optimisers, counters, the last observations), its replay buffer
(``replay.npz``), the envs mid-episode with the shared kNN buffer of the intrinsic reward and every random
generator (``envs.pt``), and ``progress.json`` (steps and the settings it was made with), written last. Every file
carries data only (:mod:`ula.sac_files`): a checkpoint from another person or machine cannot run code. A new
checkpoint is written to ``checkpoint.next/`` and swapped in only once whole; ``checkpoint.old/`` exists only
during the swap.
"""

from __future__ import annotations

import json
import random
import shutil
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ula.errors import ArtifactError
from ula.files import load_data, save_data, write_text_atomic
from ula.provenance import changed_settings
from ula.sac_files import LEGACY_HINT, load_replay, model_state, refuse_unsafe, save_replay, set_model_state

if TYPE_CHECKING:  # pretrain imports this module
    from collections.abc import Callable

    from ula.pretrain import PretrainConfig

RESUMABLE_CHANGES = ("total_steps", "progress", "torch_threads")
"""Pre-training settings a resumed run may change: a longer budget continues the same run, and the other two do
not touch what is learned."""

LEGACY_FILES = ("model.zip", "replay.pkl", "state.pkl")
"""An older ula's checkpoint files: pickles, never read."""

WRAPPER_ATTRS = {
    "Monitor": ("t_start", "rewards", "needs_reset", "episode_returns", "episode_lengths", "episode_times",
                "total_steps", "current_reset_info"),
    "IntrinsicRewardWrapper": ("_start", "_moved"),
    "TimeLimit": ("_elapsed_steps",),
    "OrderEnforcing": ("_has_reset",),
    "PassiveEnvChecker": ("checked_reset", "checked_step", "checked_render", "checked_data_reuse"),
}
"""What each wrapper of a training env counts or remembers within an episode (the env itself says its own:
:meth:`ula.envs.base.PandaTaskEnv.episode_state`)."""


def env_state(env: Any) -> dict[str, Any]:
    """One training env (its wrappers and the task env inside them) mid-episode, as plain data."""
    layers = []
    while hasattr(env, "env"):
        name = type(env).__name__
        layers.append({"wrapper": name, "attrs": {a: getattr(env, a) for a in WRAPPER_ATTRS[name] if hasattr(env, a)}})
        env = env.env
    return {"wrappers": layers, "env": env.episode_state()}


def set_env_state(env: Any, state: dict[str, Any]) -> None:
    """Put a fresh training env of the same task and wrappers into :func:`env_state`'s ``state``."""
    for layer in state["wrappers"]:
        name = type(env).__name__
        if layer["wrapper"] != name or not set(layer["attrs"]) <= set(WRAPPER_ATTRS[name]):
            raise ValueError(f"wrapper {layer['wrapper']} with {sorted(layer['attrs'])}, not {name}")
        for a, value in layer["attrs"].items():
            setattr(env, a, value)
        env = env.env
    env.set_episode_state(state["env"])


class Checkpoint:
    """The latest resumable state of the pre-training in ``out``.

    Args:
        out: the pre-training directory.
        config: the run's settings; a checkpoint made with others is refused.
    """

    def __init__(self, out: Path, config: PretrainConfig) -> None:
        self.folder = Path(out) / "checkpoint"
        self.next, self.old = Path(out) / "checkpoint.next", Path(out) / "checkpoint.old"
        self.config = config

    def save(self, model, vec_env) -> None:
        """Write ``model`` and the envs of ``vec_env`` (an SB3 ``DummyVecEnv``) so that a kill at any moment leaves
        one whole checkpoint: the files go to ``checkpoint.next/``, ``progress.json`` last, and only then is that
        folder swapped in for ``checkpoint/``. Until the swap the previous checkpoint stays whole."""
        import torch

        nxt = self.next
        shutil.rmtree(nxt, ignore_errors=True)  # a half-written one from a killed run
        nxt.mkdir(parents=True)
        reward_fn = vec_env.envs[0].get_wrapper_attr("reward_fn")
        py_version, py_state, py_gauss = random.getstate()
        np_state = np.random.get_state()
        save_data(nxt / "sac.pt", model_state(model))
        save_replay(model.replay_buffer, nxt / "replay.npz")
        save_data(nxt / "envs.pt", {
            "envs": [env_state(e) for e in vec_env.envs], "reward": reward_fn.state_dict(),
            "rng": {"python": [py_version, list(py_state), py_gauss],
                    "numpy": [np_state[0], np_state[1], *(x.item() if hasattr(x, "item") else x for x in np_state[2:])],
                    "torch": torch.get_rng_state(),
                    "action_space": model.action_space.np_random.bit_generator.state}})
        write_text_atomic(nxt / "progress.json", json.dumps(
            {"steps": int(model.num_timesteps), "config": asdict(self.config)}, indent=2, default=str))
        self.settle()

    def settle(self) -> None:
        """Put the newest whole checkpoint in ``checkpoint/`` and remove the folders aside.

        ``checkpoint.next/`` is whole once it holds ``progress.json`` (written last, atomically); only then is
        ``checkpoint/`` moved aside to ``checkpoint.old/``, so a kill between the two renames still leaves the
        whole new one to take up.
        """
        nxt, old = self.next, self.old
        if (nxt / "progress.json").exists():
            if self.folder.exists():
                shutil.rmtree(old, ignore_errors=True)
                self.folder.rename(old)
            nxt.rename(self.folder)
        for aside in (nxt, old):
            shutil.rmtree(aside, ignore_errors=True)

    def check(self) -> int | None:
        """The steps of the latest checkpoint, None if there is none; raises :class:`ArtifactError` for one this run
        may not resume (another env or other settings, a damaged ``progress.json``, an older ula's pickles). Reads
        only ``progress.json``, so a run can be refused before it writes anything."""
        self.settle()
        legacy = [n for n in LEGACY_FILES if (self.folder / n).exists()]
        if legacy:
            raise ArtifactError(f"checkpoint in {self.folder} ({', '.join(legacy)}) {LEGACY_HINT} (or delete the "
                                "folder to start over)")
        progress = self.folder / "progress.json"
        if not progress.exists():
            return None
        try:
            saved = json.loads(progress.read_text())
            made_with, steps = dict(saved["config"]), int(saved["steps"])
        except Exception as exc:  # a damaged progress file
            raise self._corrupt(exc) from exc
        if made_with.get("env") != self.config.env:
            raise ArtifactError(f"checkpoint in {self.folder} is for env '{made_with.get('env')}', not "
                                f"'{self.config.env}'; use another --out")
        changed = changed_settings(made_with, json.loads(json.dumps(asdict(self.config), default=str)),
                                   ignore=RESUMABLE_CHANGES)
        if changed:
            raise ArtifactError(f"checkpoint in {self.folder} was made with other settings ({', '.join(changed)}); "
                                "resuming would mix them in one run: use another --out, or the settings it was made "
                                "with")
        return steps

    def load(self, vec_env, new_model: Callable[[], Any]):
        """The SAC model of the latest checkpoint (a fresh one from ``new_model``, filled with the saved state), its
        envs' states put into ``vec_env`` and every random generator restored; None if there is no checkpoint.
        Raises :class:`ArtifactError` for one that is damaged, was made with other settings (those in
        :data:`RESUMABLE_CHANGES` aside), or is an older ula's pickled checkpoint (never read)."""
        import torch

        steps = self.check()
        if steps is None:
            return None
        try:
            sac, envs = load_data(self.folder / "sac.pt"), load_data(self.folder / "envs.pt")
            model = new_model()
            set_model_state(model, sac)
            load_replay(model.replay_buffer, self.folder / "replay.npz")
            if len(envs["envs"]) != len(vec_env.envs):
                raise ValueError(f"{len(envs['envs'])} envs, not {len(vec_env.envs)}")
            for env, state in zip(vec_env.envs, envs["envs"]):
                set_env_state(env, state)
            vec_env.envs[0].get_wrapper_attr("reward_fn").load_state_dict(envs["reward"])
            rng = envs["rng"]
            py_version, py_state, py_gauss = rng["python"]
            np_state = (rng["numpy"][0], np.asarray(rng["numpy"][1], dtype=np.uint32), *rng["numpy"][2:])
        except Exception as exc:  # torch, numpy and the states' checks raise many types for a damaged checkpoint
            raise refuse_unsafe(exc, f"checkpoint in {self.folder}") or self._corrupt(exc) from exc
        if model.num_timesteps != steps:
            raise ArtifactError(f"checkpoint in {self.folder} is corrupt (progress.json says {steps} steps, the "
                                f"model {model.num_timesteps}); delete the folder to start over")
        # Last, so that nothing done while loading draws from them.
        random.setstate((py_version, tuple(py_state), py_gauss))
        np.random.set_state(np_state)
        torch.set_rng_state(rng["torch"])
        model.action_space.np_random.bit_generator.state = rng["action_space"]
        return model

    def _corrupt(self, exc: Exception) -> ArtifactError:
        return ArtifactError(f"checkpoint in {self.folder} is corrupt ({type(exc).__name__}: {exc}); delete the "
                             "folder to start over")
