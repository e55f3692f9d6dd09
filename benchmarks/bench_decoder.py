"""Latency of the teleoperation decoder and of the simulated human's decision, against one env step.

    python benchmarks/bench_decoder.py [--rounds 20]

* decoder: ``Decoder.__call__`` (safety checks, normalisation, torch forward, clipping, deadband) for one z and
  for the 21 z of a simulated-human grid, with the default latent settings (64x64 nets); the bare torch
  forward of the same network on the same input shows what the safety layer costs.
* human: ``SimulatedHuman.decide`` with ``HumanConfig(grid=21, horizon=2)``, ``HumanConfig(grid=11,
  horizon=1)`` and the default ``HumanConfig()`` (grid 11, horizon 8), from states along an episode. The
  human is reset before each decision, so every decision runs the full look-ahead (a human who keeps the
  stick released while nothing moves skips it; that shortcut costs next to nothing).
* human two-stroke search: ``SimulatedHuman.plan_detour`` with strokes of 10 steps (the default preset's
  ``human.detour``): 10 first strokes, then 110 second strokes from their ends, run when no held input helps.
* env.step: one Opening control step (100 ms of simulated time), the unit the other figures are divided by.

Every contender is timed in alternating blocks (order rotating each round), so slow spells of a shared
machine hit all of them alike; p50 / p99 are over all calls.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
import torch
from timing import interleaved

from ula import envs, latent
from ula.data import Dataset
from ula.human import HumanConfig, SimulatedHuman, latent_grid

HUMANS = ((21, 2), (11, 1), (HumanConfig().grid, HumanConfig().horizon))  # (grid, horizon); last: the default
DETOUR = 10  # steps per stroke of the two-stroke search (the default preset's human.detour)
DETOUR_NAME = f"human two-stroke search, {DETOUR}+{DETOUR} steps (+1 env.step)"


def small_decoder(env) -> latent.Decoder:
    """A decoder with the default latent settings, trained for one epoch on random pairs (latency only)."""
    base = env.unwrapped
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    s = obs + rng.normal(0.0, 0.05, (512, len(obs)))
    a = rng.uniform(-base.qd_limit, base.qd_limit, (512, 7))
    dataset = Dataset(s, a, s, np.zeros(512, dtype=int), env.spec.id, base.layout, {"policy": "benchmark"})
    decoder, _ = latent.train(dataset, latent.LatentConfig(epochs=1), base.qd_limit)
    return decoder


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=20, help="blocks per contender")
    args = parser.parse_args()
    torch.set_num_threads(1)  # as the teleop loop and the evaluation run it: one small forward at a time

    env = envs.make("opening")
    base = env.unwrapped
    decoder = small_decoder(env)
    obs, _ = env.reset(seed=0, options={"opening": 0.1})
    rng = np.random.default_rng(1)
    z1 = np.array([[0.6]])
    z21 = latent_grid(21, 1)
    states = obs + rng.normal(0.0, 0.02, (256, len(obs)))
    k = {"i": 0}

    def next_state() -> np.ndarray:
        k["i"] += 1
        return states[k["i"] % len(states)]

    net = decoder.net
    s_mean, s_std = decoder._s_mean, decoder._s_std

    def bare_forward(z: np.ndarray) -> None:
        with torch.no_grad():
            s = torch.as_tensor(np.repeat(next_state()[None], len(z), axis=0), dtype=torch.float32)
            net((s - s_mean) / s_std, torch.as_tensor(z, dtype=torch.float32))

    # The humans drive a second env along an episode of their own, so every decision starts from a new state.
    humans = {}
    for grid, horizon in HUMANS:
        h_env = envs.make("opening")
        h_env.reset(seed=2, options={"opening": 0.1})
        humans[(grid, horizon)] = (h_env, SimulatedHuman(h_env.unwrapped, decoder, HumanConfig(grid=grid,
                                                                                               horizon=horizon)))
    goal = np.array([0.14])

    d_env = envs.make("opening")
    d_env.reset(seed=2, options={"opening": 0.1})
    detour_cfg = HumanConfig(detour=DETOUR)
    detour_human = SimulatedHuman(d_env.unwrapped, decoder, detour_cfg)

    def detour_search() -> None:
        detour_human.reset()
        z = detour_human.decide(goal)[0] if detour_human.plan_detour(goal) else np.zeros(1)  # the plan's first input
        _, _, _, truncated, _ = d_env.step(decoder(z[None], d_env.unwrapped.observation())[0])
        if truncated:
            d_env.reset(seed=3, options={"opening": 0.1})

    def decide(key) -> Callable[[], None]:
        h_env, human = humans[key]
        count = {"n": 0}

        def call() -> None:
            human.reset()
            z, _ = human.decide(goal)
            # Outside the timed decision in spirit, but cheap: move on so the next decision sees a new state.
            _, _, _, truncated, _ = h_env.step(human.decoder(z[None], h_env.unwrapped.observation())[0])
            count["n"] += 1
            if truncated:
                h_env.reset(seed=2 + count["n"], options={"opening": 0.1})

        return call

    step_rng = np.random.default_rng(2)
    actions = step_rng.uniform(-base.qd_limit, base.qd_limit, (4096, 7))
    steps = {"n": 0}

    def env_step() -> None:
        _, _, _, truncated, _ = env.step(actions[steps["n"] % len(actions)])
        steps["n"] += 1
        if truncated:
            env.reset(seed=steps["n"])

    contenders = {
        "decoder, 1 z": lambda: decoder(z1, next_state()),
        "decoder, 21 z": lambda: decoder(z21, next_state()),
        "bare torch forward, 1 z": lambda: bare_forward(z1),
        "bare torch forward, 21 z": lambda: bare_forward(z21),
        "env.step": env_step,
    }
    for grid, horizon in HUMANS:
        contenders[f"human decide, grid {grid} horizon {horizon} (+1 env.step)"] = decide((grid, horizon))
    contenders[DETOUR_NAME] = detour_search
    per_round = {name: (10 if name.startswith("human") else 200 if name.startswith(("decoder", "bare")) else 30)
                 for name in contenders}
    for name, fn in contenders.items():
        for _ in range(5):
            fn()
    start = time.time()
    times = interleaved(contenders, args.rounds, per_round)
    wall = time.time() - start

    # A decision's timed call includes the env.step that executes it; subtract the measured step median.
    step = float(np.median(times["env.step"]))
    print(f"decoder: {decoder.meta['hidden']} hidden, latent {decoder.latent_dim}; torch threads "
          f"{torch.get_num_threads()}; human look-ahead with mujoco.rollout, threads {HumanConfig().threads}; "
          f"{wall:.1f} s")
    print(f"{'contender':48s} {'p50 us':>9s} {'p99 us':>9s} {'p50 / env.step':>14s}")
    for name, t in times.items():
        if name.startswith("human"):
            t = t - step
            name = name.replace(" (+1 env.step)", "")
        p50, p99 = np.percentile(t, [50, 99])
        print(f"{name:48s} {p50 * 1e6:9.1f} {p99 * 1e6:9.1f} {p50 / step:14.3f}")
    for grid, horizon in HUMANS:
        name = f"human decide, grid {grid} horizon {horizon} (+1 env.step)"
        per_candidate = (np.median(times[name]) - step) / (grid * horizon)
        print(f"  grid {grid} horizon {horizon}: {grid * horizon} candidate control steps, "
              f"{per_candidate * 1e6:.0f} us each ({per_candidate / step:.2f} env.step)")
    n_plans = len(detour_human.strokes) - 1
    per_candidate = (np.median(times[DETOUR_NAME]) - step) / (n_plans * (1 + len(detour_human.strokes)) * DETOUR)
    print(f"  two-stroke search: {n_plans} first strokes + {n_plans * len(detour_human.strokes)} second strokes "
          f"of {DETOUR} steps, {per_candidate * 1e6:.0f} us per candidate control step")
    print("human figures are per decision (or search), with the env.step that carries it out subtracted.")
    for _, human in humans.values():
        human.close()
    detour_human.close()


if __name__ == "__main__":
    main()
