"""Shared fixtures: environments, hand-made decoders and datasets, one tiny pre-training run, one quick CLI run.

Expensive artifacts are made once per session; tests that change them work on a copy.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

# gymnasium's check_env renders a frame: headless Linux test machines render offscreen with EGL (set before MuJoCo
# is imported, which fixes its backend then; ula itself leaves the variable to the user).
if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
    os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest
import torch

from ula import envs
from ula.data import Dataset
from ula.latent import FORMAT as DECODER_FORMAT
from ula.latent import Decoder, LatentConfig, _DecoderNet, train
from ula.pretrain import PretrainConfig, Pretrainer, SACConfig

# The tests share two cores with other work: one torch thread keeps timings steady.
torch.set_num_threads(1)

# Small nets, an early start to learning: a few hundred steps exercise every part of pre-training.
TINY_SAC = SACConfig(hidden=(16, 16), batch_size=32, learning_starts=100)
TINY_STEPS = 300
TINY_EVERY = 100


@pytest.fixture
def opening_env():
    """The Opening env as ``ula.envs.make`` returns it (inside its time limit)."""
    env = envs.make("opening")
    yield env
    env.close()


@pytest.fixture
def bare_opening_env():
    """The Opening env with its envelope off: commands pass the joint guard and the servo alone (what a command
    that teleoperation's safety layer already made safe meets, ``apply_command(safe=True)``)."""
    env = envs.make("opening", envelope=False)
    yield env
    env.close()


@pytest.fixture
def decoder_factory() -> Callable[..., Decoder]:
    """Build a decoder for an env by hand: random weights (or all-zero output), identity normalisation.

    Keyword arguments: ``latent_dim``, ``hidden``, ``seed``, ``deadband``, ``zero`` (every output 0),
    ``scale`` (multiplies every weight, to provoke huge outputs), ``qd_limit``.
    """

    def make(env, latent_dim: int = 1, hidden: tuple[int, ...] = (16, 16), seed: int = 0, deadband: float = 0.1,
             zero: bool = False, scale: float = 1.0, qd_limit: np.ndarray | None = None) -> Decoder:
        base = env.unwrapped
        n_obs = len(base.layout.names)
        torch.manual_seed(seed)
        net = _DecoderNet(n_obs, 7, latent_dim, hidden)
        with torch.no_grad():
            for p in net.parameters():
                p.mul_(scale)
            if zero:
                last = net.decoder[-1]
                last.weight.zero_()
                last.bias.zero_()
        limit = base.qd_limit if qd_limit is None else np.asarray(qd_limit)
        meta = {
            "format": DECODER_FORMAT,
            "format_version": 1,
            "env_id": base.spec.id,
            "layout": base.layout.to_dict(),
            "latent_dim": latent_dim,
            "hidden": list(hidden),
            "deadband": deadband,
            "qd_limit": [float(x) for x in limit],
            "s_mean": [0.0] * n_obs,
            "s_std": [1.0] * n_obs,
            "a_mean": [0.0] * 7,
            "a_std": [1.0] * 7,
        }
        return Decoder(net, meta)

    return make


def synthetic_pairs(n: int, seed: int = 0) -> Dataset:
    """A dataset whose actions lie on a 1-D manifold per state: a = u * v(s), u in [-1, 1].

    States are Opening observations near home with random drawer openings; v(s) depends on the opening, so a
    state-conditioned 1-D autoencoder can reconstruct the actions well.
    """
    env = envs.make("opening")
    base = env.unwrapped
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    s = np.repeat(obs[None], n, axis=0)
    s[:, :7] += rng.normal(0.0, 0.05, (n, 7))
    s[:, 7] = rng.uniform(0.0, 0.25, n)
    u = rng.uniform(-1.0, 1.0, n)
    direction = np.stack([np.cos(4 * s[:, 7] + j) for j in range(7)], axis=1)
    a = 0.8 * u[:, None] * direction
    dataset = Dataset(
        observations=s,
        actions=a,
        next_observations=s + 0.1 * np.pad(a, ((0, 0), (0, s.shape[1] - 7))),
        episode=np.arange(n) // 100,
        env_id=env.spec.id,
        layout=base.layout,
        source={"policy": "synthetic", "seed": seed},
    )
    env.close()
    return dataset


@pytest.fixture(scope="session")
def synthetic_dataset() -> Dataset:
    return synthetic_pairs(600)


@pytest.fixture(scope="session")
def trained_decoder(synthetic_dataset) -> Decoder:
    """A decoder trained for a few epochs on the synthetic dataset (Opening, 1-D latent)."""
    decoder, _ = train(synthetic_dataset, LatentConfig(epochs=5, hidden=(16, 16), batch_size=64), np.full(7, 1.0))
    return decoder


@pytest.fixture(scope="session")
def decoder_file(tmp_path_factory, trained_decoder) -> Path:
    return trained_decoder.save(tmp_path_factory.mktemp("decoder") / "opening.pt")


@pytest.fixture(scope="session")
def pretrain_dir(tmp_path_factory) -> Path:
    """A finished tiny pre-training run: 300 steps, a checkpoint every 100. Copy it before changing it."""
    out = tmp_path_factory.mktemp("pretrain") / "pretrain"
    config = PretrainConfig(total_steps=TINY_STEPS, checkpoint_every=TINY_EVERY, progress=False, sac=TINY_SAC)
    Pretrainer(config, out).run()
    return out


@pytest.fixture
def tiny_preset(tmp_path) -> Path:
    """A preset file with the settings of ``pretrain_dir``'s run, so a command on a copy of it resumes it."""
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps({"base": "quick", "pretrain": {
        "total_steps": TINY_STEPS, "checkpoint_every": TINY_EVERY,
        "sac": {"hidden": list(TINY_SAC.hidden), "batch_size": TINY_SAC.batch_size,
                "learning_starts": TINY_SAC.learning_starts}}}))
    return path


def run_cli(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    """``python -m ula.cli ARGS`` in a fresh interpreter, like a user's shell."""
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    return subprocess.run([sys.executable, "-m", "ula.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env, check=False)


@pytest.fixture(scope="session")
def cli():
    """The CLI runner (a fixture, so test modules need not import conftest)."""
    return run_cli


@pytest.fixture(scope="session")
def quick_run(tmp_path_factory) -> Path:
    """``ula run opening --preset quick --out DIR``, once per session; returns DIR."""
    root = tmp_path_factory.mktemp("quick")
    out = root / "run"
    proc = run_cli("run", "opening", "--preset", "quick", "--out", str(out), cwd=root)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out
