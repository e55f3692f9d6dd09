"""Held-input usability of decoders side by side: what a person who only holds the stick gets from each.

    python benchmarks/held_input.py [--decoders A.pt B.pt ...] [--env ENV] [--resets 100] [--workers 1]
        [--json OUT.json]

For every decoder, :func:`ula.usability.measure` holds each stick input for 10 s from at least ``--resets``
held-out resets of its task (placements of seed ``ula.usability.PLACEMENT_SEED`` x the task's evaluation starts),
with no search, and prints the shares of resets that are consistent, scale, reverse, the share per direction and
the majority's assignment; ``--json`` writes every reset's record. Definitions: docs/usability.md.

Default decoders: every shipped one (src/ula/decoders), the committed ``default`` runs' ``ours.pt`` (Opening's
every seed, the other tasks' and the door's seeds 0-2) and their ablation's ``random.pt`` where one is committed.
A decoder's environment is ``--env``, else the one its run folder's ``config.json`` names (the door's scene
path), else the built-in task it was made for. Files with the same bytes are measured once (the shipped decoders
are copies of default seeds).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np
from decoder_files import env_of, finish, name_of

from ula import decoders, provenance
from ula.envs import registry
from ula.provenance import CpuShare, machine
from ula.settings import plain
from ula.usability import PLACEMENT_SEED, Usability, UsabilityConfig, measure

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_RUNS = ROOT / "docs" / "results" / "default"
TASKS = ("opening", "pouring", "scooping", "pushing", "reaching", "door")


def default_decoders() -> list[Path]:
    """Shipped decoders, then per task its default seeds' ``ours.pt`` and ``random.pt`` (Opening: every seed)."""
    out = sorted((ROOT / "src" / "ula" / "decoders").glob("*.pt"))
    for task in TASKS:
        runs = sorted(DEFAULT_RUNS.glob(f"{task}_s*"), key=lambda p: int(p.name.rsplit("_s", 1)[1]))
        if task != "opening":
            runs = [r for r in runs if r.name in {f"{task}_s{s}" for s in range(3)}]
        for run in runs:
            out += [p for p in (run / "ours.pt", run / "random.pt") if p.is_file()]
    return out


def task_of(env: str) -> str:
    return registry.task(env).name


def pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f}"


def row(task: str, name: str, r: Usability, seconds: float) -> str:
    dirs = "/".join(pct(v) for v in r.per_direction.values())
    if r.pours is not None:
        extra = f"pours {pct(r.pours)}/{pct(r.to_goal_tilt)}/{pct(r.pours_other)}"
    elif r.opposite is not None:
        extra = "opposite " + "/".join(pct(v) for v in r.opposite.values())
    else:
        extra = ""
    return (f"{task:<9} {name:<30} {r.n_resets:>4} {pct(r.consistent):>7} {dirs:>15} {pct(r.scaling):>7} "
            f"{pct(r.reversible):>7}  {extra:<20} {seconds:>6.1f}  {r.assignment}")


HEADER = (f"{'task':<9} {'decoder':<30} {'n':>4} {'consist':>7} {'per direction':>15} {'scaling':>7} {'revers':>7}  "
          f"{'extra':<20} {'s':>6}  assignment")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--decoders", nargs="+", type=Path, help="decoder files (default: see the module docstring)")
    parser.add_argument("--env", help="environment of every decoder (task name or scene path)")
    parser.add_argument("--resets", type=int, default=100, help="least resets per decoder (default 100)")
    parser.add_argument("--placement-seed", type=int, default=PLACEMENT_SEED)
    parser.add_argument("--workers", type=int, default=1, help="processes per decoder's resets (default 1)")
    parser.add_argument("--json", type=Path, help="write every decoder's per-reset records here")
    args = parser.parse_args()
    config = UsabilityConfig(resets=args.resets, placement_seed=args.placement_seed, workers=args.workers)
    paths = args.decoders or default_decoders()

    info = machine()
    print(f"held_input.py, {time.strftime('%Y-%m-%d %H:%M')}; {info['cpu']}, {info['cores']} cores, torch kernels "
          f"{info['torch_cpu_capability']}; load average {os.getloadavg()[0]:.2f} at the start")
    print(f"config: {json.dumps(plain(dataclasses.asdict(config)))}")
    print("per direction: 1-D +1/-1/+0.5/-0.5 at the end the majority assigns to their sign; 2-D (+1,0)/(-1,0)/(0,+1)/"
          "(0,-1) within 45 deg of their median direction. Shares in % of resets; s: wall seconds of the holds.")
    print("extra: Pouring pours/goal/other: the majority's tilting sign tilts the cup past 90 deg / past the goal's "
          "107 deg; the other sign past 90 deg. Pushing: opposite per stick axis.")
    print()
    print(HEADER)
    share = CpuShare()
    measured: dict[str, tuple[str, Usability]] = {}
    out = []
    for path in paths:
        digest = provenance.digest(path)
        env = env_of(Path(path), args.env, prog="held_input")
        name = name_of(Path(path))
        if digest in measured:
            first, result = measured[digest]
            seconds = 0.0
            name = f"{name} (= {first})"
        else:
            dec = decoders.load(path)
            result = measure(env, dec, config)
            seconds = result.seconds
            measured[digest] = (name, result)
        print(row(task_of(env), name, result, seconds), flush=True)
        out.append({"decoder": str(path), "name": name, "env": env, "sha256": digest, **result.to_dict()})
    finish(share, args.json, {"config": plain(dataclasses.asdict(config)), "machine": info, "decoders": out}, _plain)


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


if __name__ == "__main__":
    main()
