"""Does a household latent space pour? A probe of the decoder, and what its pre-training's rollouts hold.

    python benchmarks/household_pour.py --decoder DECODER.pt [--seconds 60] [--placements 6] [--watch-bowl]
        [--candidates N]
    python benchmarks/household_pour.py --dataset RUN/datasets/ours.h5 [...]
    python benchmarks/household_pour.py --logs STUDY/logs

Probe: on ``ula/Household-v0`` with the scene as a trial leaves it after subtasks a and b (reset option
``after_ab``) and the cup held at the home pose, the two-stroke simulated human (5 x 5 held inputs per look, as
``ula study run --candidates 25``; ``--candidates 121``: the evaluation's full 11 x 11 grid) follows the study
coach's two objectives for d: the mouth 15 cm over the bowl, then, within 4 cm of it horizontally, the same
tilted to 110 deg. Per placement (seeds 1000, 1001, ...): when d latched, the mouth's closest horizontal
approach to the bowl's centre, the largest tilt with the mouth within 5 cm of it, and whether the bowl is still
in the pulled zone (d needs it there). ``--watch-bowl`` adds the bowl's position as it stands at each look to
both objectives, so that a look-ahead that moves the bowl costs as much as one that misses it by as far (a
participant who keeps the cup off the bowl; not the study coach's).

Dataset: per rollout dataset of a household scene, the episodes that grasped the cup (of those starting with it on
the table), the held pairs with the mouth within 5 cm of the bowl and tilted 100 deg or more, the pairs (episodes)
that pour, how often the bowl is 10 cm or more from its episode start, and the episodes that ended with something
off the table (the table in docs/method.md, "Teaching the cup's space to pour"), and the episodes that ended with
the cup on its side (tilted past 45 deg and not held: a space that knocks it over leaves nothing to grasp).

Logs: per Ours trial log of a household study, whether and when the cup was first on its side, and whether it
still was at the end.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import h5py
import numpy as np

from ula import decoders, envs
from ula.envs import household
from ula.human import HumanConfig, SimulatedHuman
from ula.study.household import pour_aim
from ula.teleop.session_log import read_log

NAMES = household.HouseholdEnv.object_names
SIDE = np.deg2rad(45.0)
"""rad: a cup not held and tilted past this lies on its side."""


def on_side(s: dict[str, np.ndarray]) -> np.ndarray:
    return (s["tilt"] > SIDE) & (s["held"] < 0.5)


def probe(path: str, seconds: float, placements: int, watch_bowl: bool = False, candidates: int = 25) -> None:
    dec = decoders.load(path)
    env = envs.make("household").unwrapped
    human = SimulatedHuman(env, dec, HumanConfig(detour=10, max_candidates=candidates))
    watch = ("bowl_x", "bowl_y") if watch_bowl else ()
    try:
        for seed in range(placements):
            placement = env.sample_placement(np.random.default_rng(1000 + seed))
            env.reset(seed=seed, options={"placement": placement, "cup_held": True, "after_ab": True})
            closest, tilt, poured, z = np.inf, 0.0, None, np.zeros(dec.latent_dim)
            for step in range(int(seconds / env.control_dt)):
                s = env.named_state()
                h = float(np.hypot(s["mouth_dx"], s["mouth_dy"]))
                closest = min(closest, h)
                if h <= household.POUR_RADIUS:
                    tilt = max(tilt, float(np.rad2deg(s["tilt"])))
                aim = pour_aim(s)
                human.aim(dataclasses.replace(aim.objective, entries=aim.objective.entries + watch))
                if step % 2 == 0:  # a look every two periods, as the study's participants replan
                    z, _ = human.decide(np.concatenate([aim.goal, [s[n] for n in watch]]))
                env.step(dec(z[None], env.observation()[None])[0])
                if env.info()["subtasks"]["d"]:
                    poured = (step + 1) * env.control_dt
                    break
            print(f"placement {1000 + seed}: poured at {poured} s, closest mouth {100 * closest:.1f} cm, largest tilt "
                  f"over the bowl {tilt:.0f} deg, bowl pulled {env.bowl_pulled()}, off the table {env.off_table()}",
                  flush=True)
    finally:
        human.close()


def dataset(path: str) -> None:
    with h5py.File(path) as f:
        o, ep, off = f["observations"][:], f["episode"][:], f["off_table"][:]
    s = {n: o[:, 7 + i] for i, n in enumerate(NAMES)}
    held = s["held"] > 0
    near = np.hypot(s["mouth_dx"], s["mouth_dy"]) <= household.POUR_RADIUS
    tilted = s["tilt"] >= household.POUR_TILT
    pour = held & near & tilted & (s["mouth_dz"] >= 0.0)
    eps = np.unique(ep)
    free = [e for e in eps if not held[ep == e][0]]
    moved = np.zeros(len(o), bool)
    for e in eps:
        m = ep == e
        moved[m] = np.hypot(s["bowl_x"][m] - s["bowl_x"][m][0], s["bowl_y"][m] - s["bowl_y"][m][0]) >= 0.10
    share = lambda x: f"{100 * x[held].mean():.1f} %" if held.any() else "-"
    print(f"{path}: grasped {sum(held[ep == e].any() for e in free)} / {len(free)} episodes from the table; held: "
          f"mouth within 5 cm {share(near)}, tilted >= 100 deg {share(tilted)}; "
          f"pour pairs {pour.sum()} ({sum(pour[ep == e].any() for e in eps)} episodes); bowl moved >= 10 cm "
          f"{100 * moved.mean():.0f} %; episodes off the table {sum(off[ep == e].max() > 0 for e in eps)} / {len(eps)}; "
          f"cup on its side at the end {sum(on_side(s)[ep == e][-1] for e in eps)} / {len(eps)}")


def logs(folder: str) -> None:
    paths = sorted(Path(folder).glob("*/*-ours-*.jsonl"))
    ever = end = 0
    for path in paths:
        _, steps, _ = read_log(path)
        obs = np.array([step["obs"] for step in steps])
        side = on_side({n: obs[:, 7 + i] for i, n in enumerate(NAMES)})
        first = steps[int(np.argmax(side))]["sim_time"] if side.any() else None
        last = bool(side[-1])
        ever += first is not None
        end += last
        print(f"{path.parent.name}/{path.name}: cup first on its side at "
              f"{'never' if first is None else f'{first:.1f} s'}, on its side at the end {last}")
    print(f"{folder}: cup on its side in {ever} / {len(paths)} Ours trials, at the end in {end}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--decoder", action="append", default=[])
    parser.add_argument("--dataset", action="append", default=[])
    parser.add_argument("--logs", action="append", default=[], help="a household study's logs/ folder")
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--placements", type=int, default=6)
    parser.add_argument("--watch-bowl", action="store_true",
                        help="add the bowl's position as it is at each look to both objectives")
    parser.add_argument("--candidates", type=int, default=25,
                        help="held inputs weighed per look (the grid shrinks to fit; 121: the full 11 x 11)")
    args = parser.parse_args()
    for path in args.dataset:
        dataset(path)
    for folder in args.logs:
        logs(folder)
    for path in args.decoder:
        probe(path, args.seconds, args.placements, args.watch_bowl, args.candidates)


if __name__ == "__main__":
    main()
