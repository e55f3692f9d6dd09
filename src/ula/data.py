"""Datasets of (state, action) pairs: rollouts of policies, stored as HDF5.

On-disk format (HDF5, one file per dataset)::

    /observations       (N, n_obs) float64   s_t, layout in attrs["state_layout"]
    /actions            (N, 7)     float64   joint velocities sent to the arm, rad/s
    /next_observations  (N, n_obs) float64   s_{t+1}
    /episode            (N,)       int32     episode index of each pair
    /off_table          (N,)       int8      objects off the table after the step (optional: files before it lack it)
    attrs: format="ula-dataset", format_version, env_id, state_layout (JSON), source (JSON: policy kind,
           files, seed), ula_version, created (ISO time)

Any HDF5 reader opens it (``h5py.File(path)["observations"][:]``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

import ula
from ula import envs, seeds
from ula.errors import ArtifactError
from ula.files import atomic_path
from ula.settings import Positive, Seed, at_most, settings

FORMAT = "ula-dataset"
FORMAT_VERSION = 1

Policy = Callable[[np.ndarray], np.ndarray]

MAX_ABS = 1e3
"""Bound on every number of a dataset: task states are joint angles and object positions and angles (within
+-10, the observation space), actions joint speeds (rad/s). A larger value is damage, and normalising it would
train a decoder of NaN."""


@settings
class RolloutConfig:
    """How a dataset is collected from a policy."""

    n_pairs: at_most(10_000_000) = 14_000
    """State-action pairs to collect (the paper's |D| for Ours is ~14k)."""
    n_snapshots: Positive = 5
    """Roll out the last this-many pre-training snapshots (equal shares): one frozen policy collapses to one
    behaviour, the policy during training does not."""
    deterministic: bool = False
    """Take SAC's mean action instead of sampling (the ``default`` and ``reproduce`` presets do; sampling
    measured better with one pre-training seed and worse with another, docs/method.md "Dataset")."""
    seed: Seed = 0
    """Seed of placements, initial states and action sampling."""


@dataclass
class Dataset:
    """An in-memory dataset; see the module docstring for the meaning of each field."""

    observations: np.ndarray
    actions: np.ndarray
    next_observations: np.ndarray
    episode: np.ndarray
    env_id: str
    layout: envs.StateLayout
    source: dict[str, Any]
    off_table: np.ndarray | None = None
    """(N,) objects off the table after each pair's step (``PandaTaskEnv.off_table``); None where not recorded."""

    def __len__(self) -> int:
        return len(self.actions)

    def episode_slices(self) -> list[slice]:
        """The pairs of each episode: slices of the runs of equal ``episode`` index, in order."""
        starts = np.flatnonzero(np.r_[True, self.episode[1:] != self.episode[:-1]]) if len(self) else np.array([], int)
        stops = np.r_[starts[1:], len(self)]
        return [slice(int(a), int(b)) for a, b in zip(starts, stops)]

    def save(self, path: Path) -> Path:
        path = Path(path)
        with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
            for name in ("observations", "actions", "next_observations"):
                f.create_dataset(name, data=getattr(self, name), compression="gzip")
            f.create_dataset("episode", data=self.episode.astype(np.int32))
            if self.off_table is not None:
                f.create_dataset("off_table", data=np.asarray(self.off_table, dtype=np.int8))
            f.attrs.update(
                format=FORMAT,
                format_version=FORMAT_VERSION,
                env_id=self.env_id,
                state_layout=json.dumps(self.layout.to_dict()),
                source=json.dumps(self.source),
                ula_version=ula.__version__,
                created=time.strftime("%Y-%m-%dT%H:%M:%S"),
            )
        return path

    @classmethod
    def load(cls, path: Path) -> Dataset:
        path = Path(path)
        if not path.exists():
            raise ArtifactError(f"dataset file {path} does not exist; run `ula rollout` first")
        try:
            with h5py.File(path, "r") as f:
                if f.attrs.get("format") != FORMAT:
                    raise ArtifactError(f"{path} is not a ula dataset (format attribute missing)")
                version = int(f.attrs.get("format_version", 0))
                if not 1 <= version <= FORMAT_VERSION:
                    raise ArtifactError(f"dataset file {path} has format version {version}; this ula reads "
                                        f"1..{FORMAT_VERSION} (upgrade ula, or collect it again)")
                dataset = cls(
                    observations=f["observations"][:],
                    actions=f["actions"][:],
                    next_observations=f["next_observations"][:],
                    episode=f["episode"][:],
                    env_id=str(f.attrs["env_id"]),
                    layout=envs.StateLayout.from_dict(json.loads(f.attrs["state_layout"])),
                    source=json.loads(f.attrs["source"]),
                    off_table=f["off_table"][:].astype(np.int64) if "off_table" in f else None,
                )
        except (OSError, KeyError, ValueError, TypeError) as exc:  # TypeError: attributes of the wrong types
            raise ArtifactError(f"dataset file {path} is corrupt or unreadable ({type(exc).__name__}: {exc})") from exc
        dataset.check(path)
        return dataset

    def check(self, path: Path | str = "dataset") -> None:
        """Refuse arrays of inconsistent shapes or with NaN/inf: they would train a decoder that commands nonsense."""
        n, dims = len(self.actions), len(self.layout.names)
        if n == 0:
            raise ArtifactError(f"dataset file {path} holds no pairs; collect the dataset again")
        for name in ("observations", "actions", "next_observations", "episode"):
            dtype = getattr(self, name).dtype
            if not (np.issubdtype(dtype, np.floating) or np.issubdtype(dtype, np.integer)):
                raise ArtifactError(f"dataset file {path}: /{name} holds {dtype} values, not real numbers")
        shapes = {"observations": (n, dims), "next_observations": (n, dims), "episode": (n,)}
        if self.off_table is not None:
            shapes["off_table"] = (n,)
        if self.actions.ndim != 2 or self.actions.shape[1] != 7:
            raise ArtifactError(f"dataset file {path}: /actions has shape {self.actions.shape}, not (N, 7)")
        for name, shape in shapes.items():
            if getattr(self, name).shape != shape:
                raise ArtifactError(f"dataset file {path}: /{name} has shape {getattr(self, name).shape}, not "
                                    f"{shape} (state layout of {dims} values)")
        for name in ("observations", "actions", "next_observations"):
            values = getattr(self, name)
            if not np.all(np.isfinite(values)):
                raise ArtifactError(f"dataset file {path}: /{name} holds NaN or inf; collect the dataset again")
            if np.abs(values).max() > MAX_ABS:
                raise ArtifactError(f"dataset file {path}: /{name} holds values up to {np.abs(values).max():.3g}, "
                                    f"beyond any task's state or joint speed (|x| <= {MAX_ABS:g}); collect the "
                                    "dataset again")


def sac_policy(path: Path, deterministic: bool, seed: int = 0) -> Policy:
    """Load a pre-training policy snapshot as an ``obs -> action`` function.

    Args:
        path: the snapshot file.
        deterministic: take SAC's mean action instead of sampling.
        seed: seed of the sampling noise; the policy keeps its own random stream, so what else uses torch's
            global generator neither changes its actions nor is changed by them.
    """
    import torch

    from ula.sac_files import load_policy

    policy = load_policy(path)
    torch.set_num_threads(1)
    stream = torch.Generator().manual_seed(seed).get_state()

    def act(obs: np.ndarray) -> np.ndarray:
        nonlocal stream
        if deterministic:
            return policy.predict(obs, deterministic=True)[0]
        with torch.random.fork_rng(devices=[]):  # SB3 samples from the global generator: lend it our stream
            torch.set_rng_state(stream)
            action, _ = policy.predict(obs, deterministic=False)
            stream = torch.get_rng_state()
        return action

    return act


def snapshot_policies(files: list[Path], deterministic: bool, seed: int) -> list[Policy]:
    """The policies of pre-training snapshots, in order, sampling with seeds of run seed ``seed``
    (:func:`ula.seeds.snapshot_sampling`)."""
    return [sac_policy(f, deterministic, seed=seeds.snapshot_sampling(seed, i)) for i, f in enumerate(files)]


def random_policy(env: Any, rng: np.random.Generator) -> Policy:
    """Uniformly random joint velocities over the action space (the ablation's policy)."""
    low, high = env.action_space.low, env.action_space.high
    return lambda obs: rng.uniform(low, high)


def error_motion(dataset: Dataset, eps: float = 1e-3) -> tuple[float, float]:
    """How much a dataset moves its error variables: (fraction of steps changing them by more than ``eps``, mean
    over episodes of the largest distance from the episode's first state)."""
    a, b = dataset.layout.error_slice
    obs, nxt = dataset.observations[:, a:b], dataset.next_observations[:, a:b]
    moving = float(np.mean(np.linalg.norm(nxt - obs, axis=1) > eps))
    reach = []
    for e in np.unique(dataset.episode):
        m = dataset.episode == e
        reach.append(float(np.max(np.linalg.norm(nxt[m] - obs[m][0], axis=1))))
    return moving, float(np.mean(reach))


def moving_share(cov: dict[str, Any]) -> float:
    """Share of a :func:`coverage`'s pairs that move the variable (either way)."""
    return (cov["increasing_steps"] + cov["decreasing_steps"]) / max(cov["pairs"], 1)


def collect(env_name: str, policies: list[Policy], n_pairs: int, seed: int, source: dict[str, Any]) -> Dataset:
    """Roll policies out (equal shares, whole episodes) until ``n_pairs`` pairs are collected.

    Args:
        env_name: task name.
        policies: one or more ``obs -> action`` functions, used in turn, one share each.
        n_pairs: number of pairs.
        seed: seed of the first episode; episode i uses seed + i.
        source: provenance stored in the file.
    """
    env = envs.make(env_name)
    obs_l, act_l, next_l, ep_l, off_l = [], [], [], [], []
    share = int(np.ceil(n_pairs / len(policies)))
    episode = 0
    for policy in policies:
        count = 0
        while count < share and len(act_l) < n_pairs:
            obs, _ = env.reset(seed=seed + episode)
            done = False
            while not done:
                action = policy(obs)
                sent = env.unwrapped.guard(action)  # record exactly what the arm receives
                nxt, _, terminated, truncated, info = env.step(sent)
                obs_l.append(obs), act_l.append(sent), next_l.append(nxt), ep_l.append(episode)
                off_l.append(info["off_table"])
                obs, done = nxt, terminated or truncated
                count += 1
            episode += 1
    env.close()
    n = min(n_pairs, len(act_l))
    return Dataset(
        observations=np.array(obs_l[:n]),
        actions=np.array(act_l[:n]),
        next_observations=np.array(next_l[:n]),
        episode=np.array(ep_l[:n]),
        env_id=env.spec.id,
        layout=env.unwrapped.layout,
        source=source,
        off_table=np.array(off_l[:n]),
    )


def coverage(dataset: Dataset, edges: np.ndarray, motion_eps: float = 1e-3) -> dict[str, Any]:
    """Histogram of the error part of s_O over the dataset, and counts of increasing / decreasing motion.

    Args:
        dataset: the dataset.
        edges: bin edges over the object's range (e.g. 5 cm over the drawer travel).
        motion_eps: change per step that counts as motion (units of the state).
    """
    col = dataset.layout.error_slice[0]
    values = np.clip(dataset.observations[:, col], edges[0], edges[-1])
    counts, _ = np.histogram(values, bins=edges)
    delta = dataset.next_observations[:, col] - dataset.observations[:, col]
    up, _ = np.histogram(values[delta > motion_eps], bins=edges)
    down, _ = np.histogram(values[delta < -motion_eps], bins=edges)
    return {
        "variable": dataset.layout.names[col],
        "bin_edges": [float(e) for e in edges],
        "counts": [int(c) for c in counts],
        "empty_bins": int(np.sum(counts == 0)),
        "increasing_steps": int(up.sum()),
        "decreasing_steps": int(down.sum()),
        "increasing_by_bin": [int(c) for c in up],
        "decreasing_by_bin": [int(c) for c in down],
        "pairs": len(dataset),
        **off_table_episodes(dataset),
    }


def off_table_episodes(dataset: Dataset) -> dict[str, int]:
    """``episodes`` in the dataset and, where recorded, ``episodes_off_table``: those with an object off the table
    at their last pair."""
    ends = [s.stop - 1 for s in dataset.episode_slices()]
    out = {"episodes": len(ends)}
    if dataset.off_table is not None:
        out["episodes_off_table"] = int(np.sum(dataset.off_table[ends] > 0))
    return out


def moves_through_every_bin(cov: dict[str, Any], min_share: float = 0.005) -> bool:
    """Whether a dataset moves the object both ways in every bin of :func:`coverage`: at least ``min_share``
    of its pairs increase the variable and as many decrease it, in each bin.

    This is the behaviour pre-training is for (for Opening: the drawer opened and closed at every opening);
    a uniformly random policy's rollouts hold ~1 % moving steps in all.
    """
    need = min_share * cov["pairs"]
    return all(c >= need for c in cov["increasing_by_bin"] + cov["decreasing_by_bin"])


def format_coverage(cov: dict[str, Any]) -> str:
    """A text histogram of :func:`coverage`."""
    lines = [f"coverage of {cov['variable']} over {cov['pairs']} pairs:"]
    peak = max(max(cov["counts"]), 1)
    edges = cov["bin_edges"]
    for lo, hi, c in zip(edges[:-1], edges[1:], cov["counts"]):
        lines.append(f"  [{lo:6.3f}, {hi:6.3f})  {c:6d}  {'#' * int(40 * c / peak)}")
    lines.append(f"  increasing steps: {cov['increasing_steps']}, decreasing steps: {cov['decreasing_steps']}")
    if "increasing_by_bin" in cov:
        lines.append("  per bin, increasing / decreasing: "
                     + "  ".join(f"{u}/{d}" for u, d in zip(cov["increasing_by_bin"], cov["decreasing_by_bin"])))
    return "\n".join(lines)
