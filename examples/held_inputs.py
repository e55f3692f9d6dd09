"""What a decoder can do from an episode's start when the input is planned, not chosen greedily.

The simulated human (``ula.human``) looks 0.8 s ahead, so it cannot find motions that first raise its cost (e.g.
lifting the hand over a drawer handle to hook it). This script searches open-loop inputs of two held segments --
z1 for t1 control steps, then z2 to the end of the episode -- over the human's grid, and prints the closest the
object comes to the goal. It bounds from below what the decoder offers; it is a diagnostic, not an evaluation.

    python examples/held_inputs.py runs/opening/results.json runs/opening/decoders/ours.pt [--max-error 0.02]

runs it for every episode of ``results.json`` (method ``ours``) whose final error is above ``--max-error``.
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np

from ula import envs
from ula.human import latent_grid
from ula.latent import Decoder


def best_held_input(env, decoder: Decoder, options: dict, goal: np.ndarray, grid: int = 11,
                    switch_steps: tuple[int, ...] = (5, 10, 20)) -> tuple[float, tuple[float, float, int]]:
    """Smallest distance to ``goal`` reached by any (z1, t1, z2) input, and that input."""
    base = env.unwrapped
    err = slice(*base.layout.error_slice)
    values = latent_grid(grid, 1)[:, 0]  # the simulated human's candidate inputs
    best = (np.inf, (0.0, 0.0, 0))
    for z1, z2, t1 in itertools.product(values, values, switch_steps):
        obs, _ = env.reset(seed=0, options=options)
        closest, done, t = np.inf, False, 0
        while not done:
            z = z1 if t < t1 else z2
            obs, _, terminated, truncated, _ = env.step(decoder(np.array([[z]]), obs)[0])
            closest = min(closest, float(np.linalg.norm(obs[err] - goal)))
            done, t = terminated or truncated, t + 1
        if closest < best[0]:
            best = (closest, (float(z1), float(z2), t1))
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results")
    parser.add_argument("decoder")
    parser.add_argument("--max-error", type=float, default=0.02)
    args = parser.parse_args()
    results = json.loads(Path(args.results).read_text())
    env = envs.make(results["env"])
    decoder = Decoder.load(args.decoder, env_id=results["env"])
    if decoder.latent_dim != 1:
        raise SystemExit("held_inputs.py searches 1-D latents only")
    for ep in results["methods"]["ours"]["episodes"]:
        if ep["final_error"] <= args.max_error:
            continue
        options = {**ep["start"], "placement": ep["placement"], "q": envs.robot.HOME_Q}
        closest, (z1, z2, t1) = best_held_input(env, decoder, options, np.array(ep["goal"]))
        print(f"start {ep['start']} goal {ep['goal']} placement "
              f"{ {k: round(v, 3) for k, v in ep['placement'].items()} }: human final {ep['final_error']:.3f} / "
              f"closest {ep['closest_error']:.3f} m; held inputs closest {closest:.3f} m "
              f"(z1 {z1:+.1f} for {t1} steps, then z2 {z2:+.1f})", flush=True)


if __name__ == "__main__":
    main()
