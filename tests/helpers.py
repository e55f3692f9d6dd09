"""Plain helpers shared by test modules (fixtures live in conftest.py)."""

from __future__ import annotations

import subprocess

import numpy as np


def random_rollout(env, seed: int, n_steps: int, options: dict | None = None) -> np.ndarray:
    """Observations (n_steps + 1, n_obs) of an episode of seeded uniformly random actions."""
    obs, _ = env.reset(seed=seed, options=options)
    rng = np.random.default_rng(seed)
    out = [obs]
    for _ in range(n_steps):
        obs, *_ = env.step(rng.uniform(env.action_space.low, env.action_space.high))
        out.append(obs)
    return np.array(out)


def assert_one_line_error(proc: subprocess.CompletedProcess, *fragments: str) -> str:
    """Assert a finished ``ula`` process answered with one ``ula: error:`` line holding ``fragments``, status 2."""
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ula: error: "), proc.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]
