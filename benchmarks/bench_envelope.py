"""What the safety envelope costs pre-training, and what it keeps out: the ``default`` preset's SAC pre-training with
``pretrain.envelope`` off and on, side by side in one run.

    python benchmarks/bench_envelope.py [--envs opening pushing] [--steps 16000] [--repeats 2]

For each env, the two settings are trained in turn (``--repeats`` times each, alternating, fresh runs from step 0;
``--steps`` env steps, the default's 8 envs and one update per 8 steps). Reported: env steps/s while training
(median of the repeats) and its ratio, on against off, and the share of the visited states whose fingertip centre
(from the joints, ``ula.envs.robot.fingertip_positions``) lies outside the teleop box (at all, and by more than 2 mm),
and below its floor, and the farthest any went out.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from ula import config as run_config
from ula.envs import robot
from ula.pretrain import Pretrainer


def train(env: str, steps: int, envelope: bool) -> tuple[float, np.ndarray]:
    """Env steps/s of one fresh pre-training, and the observations it visited (its replay buffer)."""
    base = run_config.load_preset("default", env, 0).pretrain
    config = dataclasses.replace(base, env=env, total_steps=steps, checkpoint_every=steps, progress=False,
                                 envelope=envelope)
    with tempfile.TemporaryDirectory() as tmp:
        run = Pretrainer(config, Path(tmp))
        start = time.perf_counter()
        model = run._new_model()
        model.learn(total_timesteps=steps, progress_bar=False)
        seconds = time.perf_counter() - start
        buffer = model.replay_buffer
        obs = buffer.observations[: buffer.pos].reshape(-1, buffer.observations.shape[-1])
    return steps / seconds, obs


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", nargs="+", default=["opening", "pushing"])
    p.add_argument("--steps", type=int, default=16_000)
    p.add_argument("--repeats", type=int, default=2)
    args = p.parse_args()
    lo, hi = np.array(robot.WORKSPACE_MIN), np.array(robot.WORKSPACE_MAX)
    print(f"{'env':<10} {'envelope':<9} {'env steps/s':>12} {'outside box':>12} {'by > 2 mm':>10} {'below floor':>12} "
          f"{'farthest out':>13}")
    for env in args.envs:
        rates: dict[bool, list[float]] = {False: [], True: []}
        shares: dict[bool, tuple[float, ...]] = {}
        for _ in range(args.repeats):
            for on in (False, True):
                rate, obs = train(env, args.steps, on)
                rates[on].append(rate)
                tip = robot.fingertip_positions(obs[:, :robot.N_JOINTS])
                out = np.maximum(lo - tip, 0.0).max(axis=1) + np.maximum(tip - hi, 0.0).max(axis=1)
                shares[on] = (float(np.mean(out > 0)), float(np.mean(out > 0.002)), float(np.mean(tip[:, 2] < lo[2])),
                              float(out.max()))
        for on in (False, True):
            out, far, below, farthest = shares[on]
            print(f"{env:<10} {'on' if on else 'off':<9} {np.median(rates[on]):>12.0f} {100 * out:>11.2f}% {100 * far:>9.2f}% "
                  f"{100 * below:>11.2f}% {1000 * farthest:>10.1f} mm")
        print(f"{env:<10} on / off: {np.median(rates[True]) / np.median(rates[False]):.2f} x the env steps/s")


if __name__ == "__main__":
    main()
