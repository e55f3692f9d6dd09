"""Pre-training throughput: stable-baselines3 SAC on the intrinsic-reward env against the env alone.

    python benchmarks/bench_sac.py [--learned-steps 300]

For each SAC setting (the ``default`` preset's, the same with the other Adam implementation, the ``quick``
preset's), on one env (so that each step is one update; ``bench_pretrain.py`` times the default's 8 envs),
with one torch thread (what ``Pretrainer.run`` sets by default, ``PretrainConfig.torch_threads``) and with
torch's default thread count, SAC is built exactly as ``ula.pretrain.Pretrainer`` builds it, runs
``--learning-starts`` random steps, then ``--learned-steps`` steps with one gradient update each (or as many
as fit in ``--budget`` seconds). A callback times every SAC step and, every 25 steps, a block of 10 steps of a
second copy of the same pre-training env (intrinsic reward included, random actions) -- so "env alone" is
measured side by side with SAC, under the same load, and left out of SAC's step times.

Rates are given from the median step time (typical) and from the mean (what a long run gets, stalls included).
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

from ula.config import load_preset
from ula.pretrain import Pretrainer, make_training_env

PROBE_EVERY = 25
PROBE_STEPS = 10


class SideBySideClock(BaseCallback):
    """Times SAC's steps, and now and then a block of steps of the env alone (excluded from SAC's)."""

    def __init__(self, config, budget_s: float, seed: int = 0) -> None:
        super().__init__()
        self.budget_s = budget_s
        self.learning_starts = config.sac.learning_starts
        self.learning_since: float | None = None
        self.sac: list[float] = []
        self.env_only: list[float] = []
        self.env = make_training_env(config)
        self.env.reset(seed=seed)
        self.rng = np.random.default_rng(seed)
        self.low, self.high = self.env.action_space.low, self.env.action_space.high
        self.last = None

    def _probe(self) -> None:
        for _ in range(PROBE_STEPS):
            action = self.rng.uniform(self.low, self.high)
            t0 = time.perf_counter()
            _, _, terminated, truncated, _ = self.env.step(action)
            if terminated or truncated:
                self.env.reset()
            self.env_only.append(time.perf_counter() - t0)

    def _on_step(self) -> bool:
        now = time.perf_counter()
        if self.last is not None:
            self.sac.append(now - self.last)
        if self.num_timesteps % PROBE_EVERY == 0:
            # Keep the probe's reward buffer as full as SAC's env's, so both pay the same kNN search.
            self.env.reward_fn.count = max(self.env.reward_fn.count, self.num_timesteps)
            self._probe()
        self.last = time.perf_counter()
        if self.num_timesteps == self.learning_starts + 1:
            self.learning_since = self.last
        # A stalled machine can make a learning step take a second: stop at the time budget, not the step count.
        return self.learning_since is None or self.last - self.learning_since < self.budget_s


def measure(config, learning_starts: int, learned_steps: int, budget_s: float) -> dict[str, np.ndarray]:
    with tempfile.TemporaryDirectory() as tmp:
        model = Pretrainer(config, Path(tmp))._new_model()
        clock = SideBySideClock(config, budget_s)
        model.learn(learning_starts + learned_steps, callback=clock)
    sac = np.array(clock.sac)
    env_only = np.array(clock.env_only)
    return {
        "random": sac[10 : learning_starts - 1],
        "learning": sac[learning_starts + 1 :],  # the first update allocates; skip it
        "env_only": env_only,  # probes from both phases: the env alone does not care which phase SAC is in
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--learned-steps", type=int, default=300, help="SAC steps timed after learning_starts")
    parser.add_argument("--learning-starts", type=int, default=300, help="random steps before learning")
    parser.add_argument("--budget", type=float, default=10.0, help="most seconds of learning per row")
    args = parser.parse_args()
    default_threads = torch.get_num_threads()
    ula_threads = getattr(load_preset("default", "opening", 0).pretrain, "torch_threads", default_threads)

    start = time.time()
    rows = []
    for threads in sorted({1, ula_threads, default_threads}):
        torch.set_num_threads(threads)
        # The default preset's SAC, the same with the other Adam implementation, and the quick preset's.
        for preset, flip_adam in (("default", False), ("default", True), ("quick", False)):
            cfg = load_preset(preset, "opening", 0).pretrain
            sac = dataclasses.replace(cfg.sac, learning_starts=args.learning_starts,
                                      fused_adam=cfg.sac.fused_adam != flip_adam)
            # One env: every timed step is one env step and one update (the default's 8 envs make an update
            # per 8 env steps; bench_pretrain.py times that setup).
            cfg = dataclasses.replace(cfg, progress=False, total_steps=args.learning_starts + args.learned_steps,
                                      sac=sac, n_envs=1, checkpoint_every=10**9)
            rows.append((preset, threads, cfg.sac,
                         measure(cfg, args.learning_starts, args.learned_steps, args.budget)))
    torch.set_num_threads(default_threads)
    wall = time.time() - start

    print(f"SAC (stable-baselines3) on the Opening pre-training env; {args.learning_starts} random + up to "
          f"{args.learned_steps} learned steps (or {args.budget:.0f} s) per row; torch threads: "
          f"ula pre-training {ula_threads}, torch's default here {default_threads}; {wall:.1f} s")
    print(f"{'preset':8s} {'threads':>7s} {'nets':>9s} {'batch':>5s} {'Adam':>5s} | {'env alone /s':>12s} {'SAC random /s':>13s} "
          f"{'SAC learning /s':>15s} {'(mean)':>7s} {'n':>4s} | {'SAC/env':>7s} {'env share':>9s}")
    for preset, threads, sac, t in rows:
        env_rate = 1.0 / np.median(t["env_only"])
        random_rate = 1.0 / np.median(t["random"])
        learn_rate = 1.0 / np.median(t["learning"])
        learn_mean = 1.0 / np.mean(t["learning"])
        nets = "x".join(str(h) for h in sac.hidden)
        adam = "fused" if sac.fused_adam else "plain"
        print(f"{preset:8s} {threads:7d} {nets:>9s} {sac.batch_size:5d} {adam:>5s} | {env_rate:12,.0f} {random_rate:13,.0f} "
              f"{learn_rate:15,.1f} {learn_mean:7,.1f} {len(t['learning']):4d} | {env_rate / learn_rate:6.1f}x "
              f"{learn_rate / env_rate:9.1%}")
    print("rates from median step times; (mean): learning-phase rate from the mean step time, stalls included;")
    print("Adam: fused = torch's fused CPU kernel (sac.fused_adam), plain = its default per-tensor loop.")
    print("n: learning steps timed. SAC/env: times slower than the env alone; env share: part of a learning-phase")
    print("step spent in the env.")


if __name__ == "__main__":
    main()
