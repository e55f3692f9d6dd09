"""Cost of one environment control step against the raw physics it runs, and of the intrinsic reward.

    python benchmarks/bench_env.py [--rounds 30]

Each round times a block of calls of every contender in turn (the order rotates), so slow spells of a shared
machine hit all of them alike; the figures are medians of per-call times and their ratios.

* raw: ``mujoco.mj_step`` for ``n_substeps`` steps (one call, as ``env.step`` makes it) with the command
  written to ``data.ctrl`` -- the physics of one control step and nothing else.
* env.step: ``OpeningEnv.step`` (guard, stepping, observation, info), unwrapped and inside ``gym.make``'s
  wrappers (time limit, order enforcing).
* reward: ``IntrinsicReward`` (kNN over a full FIFO of object states; 10k is the default size) alone, and the
  pre-training env (``IntrinsicRewardWrapper`` around the env, default reward settings) per step;
* the kNN search alone for Reaching's 3-D and Household's 9-D object states, with ula's distances
  (``ula.reward.distances``, squares summed one coordinate at a time) and with numpy's norm over each pair (as
  before), side by side.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import mujoco
import numpy as np
from timing import interleaved

from ula import envs
from ula import reward as reward_module
from ula.pretrain import PretrainConfig, make_training_env
from ula.reward import IntrinsicReward, RewardConfig


def stepper(env, rng: np.random.Generator, horizon: int) -> Callable[[], None]:
    """One step of ``env`` with a random action; resets (untimed cost is small) every ``horizon`` steps."""
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, (4096, 7))
    state = {"i": 0}
    env.reset(seed=0)

    def step() -> None:
        i = state["i"]
        env.step(actions[i % len(actions)])
        state["i"] = i + 1
        if state["i"] % horizon == 0:
            env.reset()

    return step


def raw_stepper(base, rng: np.random.Generator) -> Callable[[], None]:
    model = base.model
    data = mujoco.MjData(model)
    mujoco.mj_copyData(data, model, base.data)
    arm = base.arm_ctrl
    n = base.n_substeps
    actions = rng.uniform(-base.qd_limit, base.qd_limit, (4096, 7))
    state = {"i": 0}
    start = mujoco.MjData(model)
    mujoco.mj_copyData(start, model, base.data)

    def step() -> None:
        i = state["i"]
        data.ctrl[arm] = actions[i % len(actions)]
        mujoco.mj_step(model, data, n)
        state["i"] = i + 1
        if state["i"] % 100 == 0:
            mujoco.mj_copyData(data, model, start)

    return step


def reward_caller(buffer_size: int, rng: np.random.Generator) -> Callable[[], None]:
    """One call of the reward on a full FIFO of ``buffer_size`` openings (each call replaces the oldest)."""
    reward = IntrinsicReward(RewardConfig(buffer_size=buffer_size), state_dim=1)
    for x in rng.uniform(0.0, 0.25, buffer_size):
        reward(np.array([x]), 0.1)
    queries = rng.uniform(0.0, 0.25, (4096, 1))
    state = {"i": 0}

    def call() -> None:
        i = state["i"]
        reward(queries[i % len(queries)], 0.1)
        state["i"] = i + 1

    return call


def norm_distances(query: np.ndarray, points: np.ndarray) -> np.ndarray:
    """The kNN distances as ula computed them before ``ula.reward.distances``: numpy's norm over each pair."""
    return np.linalg.norm(query[:, None, :] - points[None, :, :], axis=-1)


def knn_caller(dim: int, rng: np.random.Generator, formula=None) -> Callable[[], None]:
    """One kNN query of a ``dim``-D object state against a full 10k buffer, with ``formula`` for the distances
    (default: ula's own)."""
    points, queries = rng.uniform(0.0, 0.25, (10_000, dim)), rng.uniform(0.0, 0.25, (4096, 1, dim))
    state = {"i": 0}

    def call() -> None:
        own = reward_module.distances
        reward_module.distances = formula or own
        try:
            reward_module.knn_distance(queries[state["i"] % len(queries)], points, 5)
        finally:
            reward_module.distances = own
        state["i"] += 1

    return call


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=30, help="blocks per contender")
    parser.add_argument("--per-round", type=int, default=50, help="calls per block")
    args = parser.parse_args()
    rng = np.random.default_rng(0)

    wrapped = envs.make("opening")
    base = envs.make("opening").unwrapped
    base.reset(seed=0)
    training = make_training_env(PretrainConfig())
    size = training.reward_fn.config.buffer_size  # steady state of a long run: the FIFO is full
    training.reward_fn.load_state_dict({"buffer": rng.uniform(0.0, 0.25, (size, 1)), "count": size})
    contenders = {
        "raw mj_step x n_substeps": raw_stepper(base, rng),
        "env.step (unwrapped)": stepper(base, rng, horizon=100),
        "env.step (gym.make)": stepper(wrapped, rng, horizon=100),
        "pre-training env.step (10k buffer)": stepper(training, rng, horizon=100),
        "IntrinsicReward, 1k-state buffer": reward_caller(1_000, rng),
        "IntrinsicReward, 10k-state buffer": reward_caller(10_000, rng),
        "kNN 10k x 3-D (Reaching), ula": knn_caller(3, rng),
        "kNN 10k x 3-D, np.linalg.norm": knn_caller(3, rng, norm_distances),
        "kNN 10k x 9-D (Household), ula": knn_caller(9, rng),
        "kNN 10k x 9-D, np.linalg.norm": knn_caller(9, rng, norm_distances),
    }
    for fn in contenders.values():  # warm up caches and lazy allocations
        for _ in range(20):
            fn()
    start = time.time()
    times = interleaved(contenders, args.rounds, args.per_round)
    wall = time.time() - start

    raw = float(np.median(times["raw mj_step x n_substeps"]))
    env_step = float(np.median(times["env.step (unwrapped)"]))
    print(f"Opening: {base.n_substeps} physics steps of {base.model.opt.timestep * 1e3:.0f} ms per "
          f"{base.control_dt * 1e3:.0f} ms control step; mujoco {mujoco.__version__}; "
          f"{args.rounds} x {args.per_round} calls each, {wall:.1f} s")
    print(f"{'contender':38s} {'median us':>10s} {'p90 us':>9s} {'/ raw':>7s} {'/ env.step':>10s}")
    for name, t in times.items():
        med = float(np.median(t))
        print(f"{name:38s} {med * 1e6:10.1f} {np.percentile(t, 90) * 1e6:9.1f} {med / raw:7.3f} "
              f"{med / env_step:10.3f}")
    print(f"raw physics: {base.n_substeps / raw:,.0f} mj_step/s; env: {1 / env_step:,.0f} control steps/s")


if __name__ == "__main__":
    main()
