"""Pre-training time to behaviour: seconds of SAC until its policy moves the object through every coverage bin.

    python benchmarks/bench_pretrain.py [--env opening] [--seeds 0 1 2] [--budget 600] [--only NAME ...]

Contenders, trained one after another in this run on the same env and machine:

- ``serial (previous default)``: the ``serial`` preset's pre-training (1 env, one update per step), the anchor;
- ``SB3 defaults``: stable-baselines3's SAC with its own defaults (2x256 networks, lr 3e-4, gamma 0.99, ...);
- ``sbx x8``: sbx (SB3's JAX sibling) with the serial settings, 8 jit-compiled updates per call
  (``train_freq = gradient_steps = 8``), if ``sbx-rl`` is installed;
- ``default (8 envs, UTD 1/8)`` and ``N envs, UTD 1/N``: the ``default`` preset's settings, N environments
  stepped side by side and one update per N environment steps (``pretrain.n_envs``);
- ``default, batch B``: the ``default`` preset with minibatches of B instead of 256 (cheaper updates, if more of
  them).

Every ``--check-every`` environment steps the clock stops and the current policy (mean actions) is rolled out
for ``--check-pairs`` steps on the dataset rollouts' episode distribution; the behaviour exists once that
rollout moves the object both ways in every coverage bin (``ula.data.moves_through_every_bin``). A contender
stops there, or at ``--budget`` seconds of training. Reported: env steps/s while training, seconds and env steps
to the behaviour, and the ratios of those seconds to the anchor's and to SB3 defaults', all from this run.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

from ula import data, seeds
from ula.config import load_preset
from ula.pipeline import coverage_edges
from ula.pretrain import PretrainConfig, Pretrainer, SACConfig, make_training_vec_env

ANCHOR = "serial (previous default)"
SB3_DEFAULTS = SACConfig(hidden=(256, 256), learning_rate=3e-4, batch_size=256, buffer_size=1_000_000,
                         learning_starts=100, gamma=0.99, n_steps=1, target_entropy=None)


class BehaviourClock(BaseCallback):
    """Times training (checks excluded) and stops once the policy's rollouts show the behaviour."""

    def __init__(self, env: str, seed: int, budget_s: float, check_every: int, check_pairs: int,
                 min_share: float) -> None:
        super().__init__()
        self.env_name, self.seed = env, seed
        self.budget_s, self.check_every = budget_s, check_every
        self.check_pairs, self.min_share = check_pairs, min_share
        self.edges = coverage_edges(env)
        self.trained_s = 0.0
        self.next_check = check_every
        self.reached: tuple[int, float] | None = None
        self.checks: list[tuple[int, float, float]] = []  # steps, seconds, share of moving steps

    def _on_training_start(self) -> None:
        self.since = time.perf_counter()

    def _check(self) -> bool:
        model = self.model

        def act(obs: np.ndarray) -> np.ndarray:
            return model.predict(obs, deterministic=True)[0]

        # The dataset rollouts' episode seeds, so "behaviour" means what a dataset shows.
        dataset = data.collect(self.env_name, [act], self.check_pairs, seed=seeds.rollout_episodes(self.seed),
                               source={"policy": "bench"})
        cov = data.coverage(dataset, self.edges)
        self.checks.append((self.num_timesteps, self.trained_s, data.moving_share(cov)))
        return data.moves_through_every_bin(cov, self.min_share)

    def _on_step(self) -> bool:
        now = time.perf_counter()
        self.trained_s += now - self.since
        if self.num_timesteps >= self.next_check:
            self.next_check += self.check_every
            if self._check():
                self.reached = (self.num_timesteps, self.trained_s)
                return False
        self.since = time.perf_counter()
        return self.trained_s < self.budget_s


def sb3_model(config: PretrainConfig, tmp: Path):
    return Pretrainer(config, tmp)._new_model()


def sbx_model(config: PretrainConfig, tmp: Path, k: int = 8):
    """sbx's SAC with the same settings as ``config.sac``, ``k`` updates per jit-compiled call (``tmp``: unused,
    as sbx writes no files here)."""
    from sbx import SAC

    cfg = config.sac
    return SAC("MlpPolicy", make_training_vec_env(config), learning_rate=cfg.learning_rate,
               buffer_size=cfg.buffer_size, learning_starts=cfg.learning_starts, batch_size=cfg.batch_size,
               gamma=cfg.gamma, train_freq=k, gradient_steps=k, n_steps=cfg.n_steps,
               target_entropy=cfg.target_entropy or "auto", policy_kwargs={"net_arch": list(cfg.hidden)},
               seed=config.seed, verbose=0)


def contenders(env: str) -> dict[str, tuple[Callable, PretrainConfig]]:
    def preset(name: str) -> PretrainConfig:
        return dataclasses.replace(load_preset(name, env, 0).pretrain, progress=False, checkpoint_every=10**9)

    serial, default = preset("serial"), preset("default")
    rows = {
        ANCHOR: (sb3_model, serial),
        "SB3 defaults": (sb3_model, dataclasses.replace(serial, sac=SB3_DEFAULTS)),
    }
    try:
        import sbx  # noqa: F401

        rows["sbx x8"] = (sbx_model, serial)
    except ImportError:
        print("sbx-rl is not installed: its row is left out (pip install sbx-rl)")
    for n in (4, 8, 16):
        rows["default (8 envs, UTD 1/8)" if n == default.n_envs else f"{n} envs, UTD 1/{n}"] = (
            sb3_model, dataclasses.replace(default, n_envs=n))
    for batch in (128, 64):
        rows[f"default, batch {batch}"] = (
            sb3_model, dataclasses.replace(default, sac=dataclasses.replace(default.sac, batch_size=batch)))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="opening")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--budget", type=float, default=600.0, help="most seconds of training per contender")
    parser.add_argument("--check-every", type=int, default=2_000, help="env steps between behaviour checks")
    parser.add_argument("--check-pairs", type=int, default=2_000, help="steps rolled out per check")
    parser.add_argument("--min-share", type=float, default=0.005,
                        help="share of the check's steps that must move the object each way in each bin")
    parser.add_argument("--only", nargs="+", help="contenders to run (names as printed)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = contenders(args.env)
    names = [n for n in rows if not args.only or n in args.only]
    results: dict[str, list[tuple[float, float, int | None, float | None]]] = {n: [] for n in names}
    start = time.time()
    for seed in args.seeds:
        for name in names:
            build, config = rows[name]
            config = dataclasses.replace(config, seed=seed)
            with tempfile.TemporaryDirectory() as tmp:
                model = build(config, Path(tmp))
                clock = BehaviourClock(args.env, seed, args.budget, args.check_every, args.check_pairs,
                                       args.min_share)
                model.learn(10**9, callback=clock)
            rate = model.num_timesteps / clock.trained_s
            steps, secs = clock.reached or (None, None)
            results[name].append((rate, clock.trained_s, steps, secs))
            shares = " ".join(f"{s // 1000}k:{m:.0%}" for s, _, m in clock.checks)
            print(f"seed {seed} {name}: {rate:.0f} env steps/s, behaviour at "
                  f"{'-' if steps is None else f'{steps} steps, {secs:.0f} s'}; moving share per check: {shares}",
                  flush=True)
    wall = time.time() - start

    def mean_secs(name: str) -> float | None:
        secs = [r[3] for r in results.get(name, [])]
        return None if not secs or None in secs else float(np.mean(secs))

    print(f"\n{args.env}, seeds {args.seeds}, budget {args.budget:.0f} s each, check every {args.check_every} steps "
          f"({args.check_pairs} steps, >= {args.min_share:.1%} each way per bin); {wall:.0f} s in all")
    print(f"{'contender':26s} {'env steps/s':>11s} {'s to behaviour':>16s} {'steps to behaviour':>20s} "
          f"{'vs previous default':>20s} {'vs SB3 defaults':>16s}")
    for name in names:
        r = results[name]
        secs = mean_secs(name)
        steps = [x[2] for x in r]
        fmt_s = "not reached" if secs is None else f"{secs:.0f}"
        fmt_n = "/".join("-" if n is None else f"{n // 1000}k" for n in steps)

        def ratio(anchor: str, secs: float | None = secs) -> str:
            a = mean_secs(anchor)
            if secs is None or anchor not in results:
                return "-"
            if a is None:  # the anchor never got there: its budget bounds the ratio
                return f">{np.mean([x[1] for x in results[anchor]]) / secs:.1f}x"
            return f"{a / secs:.1f}x"

        print(f"{name:26s} {np.mean([x[0] for x in r]):11.0f} {fmt_s:>16s} {fmt_n:>20s} "
              f"{ratio(ANCHOR):>20s} {ratio('SB3 defaults'):>16s}")
    print("s to behaviour: mean over seeds of training seconds (checks excluded) until the check passes; ratios:")
    print("the anchor's seconds over the contender's (> : the anchor did not get there within its budget).")


if __name__ == "__main__":
    main()
