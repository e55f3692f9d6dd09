"""A pre-training's resumable state on disk, replaced whole so that a kill at any moment leaves one to resume.

``checkpoint/`` holds SAC (``model.zip``: networks, optimisers, counters), its replay buffer (``replay.pkl``), the
envs mid-episode with the shared kNN buffer of the intrinsic reward and every random generator (``state.pkl``),
and ``progress.json`` (steps and the settings it was made with), written last. A new checkpoint is written to
``checkpoint.next/`` and swapped in only once whole; ``checkpoint.old/`` exists only during the swap.
"""

from __future__ import annotations

import json
import pickle
import random
import shutil
import warnings
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ula.errors import ArtifactError
from ula.files import atomic_path, write_text_atomic
from ula.provenance import changed_settings

if TYPE_CHECKING:  # pretrain imports this module
    from ula.pretrain import PretrainConfig

RESUMABLE_CHANGES = ("total_steps", "progress", "torch_threads")
"""Pre-training settings a resumed run may change: a longer budget continues the same run, and the other two do
not touch what is learned."""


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
        model.save(nxt / "model.zip")
        model.save_replay_buffer(nxt / "replay.pkl")
        state = {"envs": vec_env.envs, "last_obs": model._last_obs, "last_original_obs": model._last_original_obs,
                 "episode_num": model._episode_num,
                 "rng": {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state(),
                         "action_space": model.action_space.np_random.bit_generator.state}}
        with atomic_path(nxt / "state.pkl") as tmp:
            tmp.write_bytes(pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL))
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

    def load(self, vec_env):
        """The SAC model of the latest checkpoint, its envs put into ``vec_env`` and every random generator
        restored; None if there is no checkpoint. Raises :class:`ArtifactError` for one that is damaged or was
        made with other settings (those in :data:`RESUMABLE_CHANGES` aside)."""
        import torch
        from stable_baselines3 import SAC

        self.settle()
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
        try:
            with warnings.catch_warnings():
                # The saved model names its n-step buffer class, so SB3 warns that ``n_steps`` is ignored; the
                # buffer class and its kwargs (n_steps, gamma) come back from the file all the same.
                warnings.filterwarnings("ignore", message="`n_steps=.*` is ignored", category=UserWarning)
                model = SAC.load(self.folder / "model.zip", env=vec_env, device="cpu")
            model.load_replay_buffer(self.folder / "replay.pkl")
            state = pickle.loads((self.folder / "state.pkl").read_bytes())
            vec_env.envs[:] = state["envs"]
            model._last_obs, model._last_original_obs = state["last_obs"], state["last_original_obs"]
            model._episode_num = state["episode_num"]
            rng = state["rng"]
        except Exception as exc:  # SB3, pickle, numpy and json raise many types for a damaged checkpoint
            raise self._corrupt(exc) from exc
        if model.num_timesteps != steps:
            raise ArtifactError(f"checkpoint in {self.folder} is corrupt (progress.json says {steps} steps, the "
                                f"model {model.num_timesteps}); delete the folder to start over")
        # Last, so that nothing done while loading draws from them.
        random.setstate(rng["python"])
        np.random.set_state(rng["numpy"])
        torch.set_rng_state(rng["torch"])
        model.action_space.np_random.bit_generator.state = rng["action_space"]
        return model

    def _corrupt(self, exc: Exception) -> ArtifactError:
        return ArtifactError(f"checkpoint in {self.folder} is corrupt ({type(exc).__name__}: {exc}); delete the "
                             "folder to start over")
