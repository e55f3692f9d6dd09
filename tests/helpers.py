"""Plain helpers shared by test modules (fixtures live in conftest.py)."""

from __future__ import annotations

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
