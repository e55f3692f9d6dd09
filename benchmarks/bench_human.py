"""The 2-D simulated human's decision: the full 11 x 11 grid against the coarse-to-fine search, on Pushing.

    python benchmarks/bench_human.py [--decoder docs/results/default/pushing_s0/ours.pt] [--episodes 3]

A simulated human with the full grid (121 look-aheads per decision) drives Pushing episodes toward the task's
goals with the given decoder; at every decision state both searches decide from that same state, one after the
other (the order alternating), each reset first so that both run their whole look-ahead:

* full: ``HumanConfig(grid=11)``, every input of the grid;
* coarse to fine: ``HumanConfig(grid=11, max_candidates=25, refine=True)``: 5 x 5, then 8 neighbours of the
  best at spacing 0.25 and 8 at 0.125 (41).

It prints each one's median time per decision and their ratio, how often both choose the same input (or both
let go of the stick), and the regret of the coarse-to-fine choice: its J minus the full grid's (m^2; negative
where its finer last spacing found a lower J than the grid has), against the gain the full grid's choice
brings over letting go, J(z = 0) - J(full).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from ula import decoders, envs
from ula.envs import TASKS, robot
from ula.evaluate import placements
from ula.human import HumanConfig, SimulatedHuman

DECODER = Path(__file__).resolve().parent.parent / "docs" / "results" / "default" / "pushing_s0" / "ours.pt"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--decoder", type=Path, default=DECODER, help="a Pushing decoder (2-D latent)")
    parser.add_argument("--episodes", type=int, default=3, help="episodes (placement x goal) to decide along")
    parser.add_argument("--steps", type=int, default=60, help="control steps per episode (10 Hz)")
    args = parser.parse_args()
    torch.set_num_threads(1)  # as the evaluation's workers run
    decoder = decoders.load(args.decoder)
    env = envs.make("pushing")
    base = env.unwrapped
    full = SimulatedHuman(base, decoder, HumanConfig(grid=11, threads=1))
    fine = SimulatedHuman(base, decoder, HumanConfig(grid=11, max_candidates=25, refine=True, threads=1))
    task = TASKS["pushing"]
    cases = [(p, np.array(g)) for p in placements("pushing", args.episodes, 12345) for g in task.goals]
    times = {"full": [], "fine": []}
    same, regret, gain = [], [], []
    for k, (placement, goal) in enumerate(cases[:args.episodes]):
        env.reset(seed=k, options={"placement": placement, "q": robot.HOME_Q})
        z = np.zeros(2)
        for step in range(args.steps):
            if step % full.config.replan_every == 0:
                order = (("full", full), ("fine", fine)) if step % 4 == 0 else (("fine", fine), ("full", full))
                chosen = {}
                for name, human in order:
                    human.reset()
                    t0 = time.perf_counter()
                    chosen[name] = human.decide(goal)
                    times[name].append(time.perf_counter() - t0)
                full.reset()
                j0 = float(full.lookahead(goal)[0])  # J of letting go (candidates[0] is z = 0)
                (z, j_full), (z_fine, j_fine) = chosen["full"], chosen["fine"]
                same.append(bool(np.array_equal(z, z_fine)))
                regret.append(j_fine - j_full)
                gain.append(j0 - j_full)
            env.step(decoder(z[None], base.observation())[0])
    full.close()
    fine.close()
    t_full, t_fine = np.median(times["full"]), np.median(times["fine"])
    regret, gain = np.array(regret), np.array(gain)
    print(f"decoder {args.decoder}; {len(same)} decisions along {args.episodes} Pushing episodes")
    print(f"{'search':22s} {'look-aheads':>11s} {'median ms':>10s}")
    print(f"{'full 11 x 11':22s} {len(full.candidates):11d} {t_full * 1e3:10.1f}")
    print(f"{'coarse to fine':22s} {len(fine.candidates) + 16:11d} {t_fine * 1e3:10.1f}")
    print(f"full / coarse to fine: {t_full / t_fine:.2f}x")
    print(f"same choice: {np.mean(same) * 100:.0f} % of decisions")
    moving = gain > full.config.tolerance
    print(f"regret J(fine) - J(full), m^2: median {np.median(regret):.2e}, p90 {np.percentile(regret, 90):.2e}, "
          f"max {regret.max():.2e}; where the full grid pushes the stick ({moving.sum()} decisions), the regret is "
          f"{np.median(regret[moving] / gain[moving]) * 100:.1f} % of its gain over letting go (median), "
          f"{np.percentile(regret[moving] / gain[moving], 90) * 100:.1f} % (p90)")


if __name__ == "__main__":
    main()
