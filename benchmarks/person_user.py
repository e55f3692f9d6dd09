"""The person-like user (ula.person) on the evaluation's episodes, beside the simulated human's committed figure.

    python benchmarks/person_user.py [--decoders A.pt B.pt ...] [--env ENV] [--placements N]
        [--participant median|P01 ..|all] [--json OUT.json]

For every decoder, a :class:`ula.person.PersonLikeUser` with the default :class:`ula.person.PersonConfig` practises
once (5 minutes of simulated time on placements of seed ``ula.person.PRACTICE_SEED``), then drives the evaluation's
episodes: the default preset's evaluation placements (its seed and, unless ``--placements``, its number) x the
task's starts x goals, built by ``ula.evaluate._cases`` and seeded as the evaluation seeds them (episode i: the
placement seed + i). It prints the mean final error in the task's unit, its median, how many episodes ended within
0.02 (m or rad), the mean closest error, the mean error at the episodes' start (what never pushing the stick
leaves, where nothing moves by itself), the inputs the user gave up per episode, and the simulated human's mean
final error on the same episodes where one is committed: the ``results.json`` beside the decoder (or beside a
``default`` run's ``ours.pt`` with the same bytes: the shipped decoders are copies), ``methods.ours.mean_final_error``;
for the ordered-latent decoders their own ``<name>.json`` (``eval.mean_final_error``, the two-stroke human on the
default's placements).

Default decoders: the shipped ones (src/ula/decoders), the committed ``default`` runs' seed 0 (``<task>_s0/ours.pt``)
and ``docs/results/ordered_latent/opening_s0/*.pt``. A decoder's environment is ``--env``, else the one its run
folder's ``config.json`` names (the door's scene path), else the built-in task it was made for. Files with the same
bytes are driven once. ``--participant all`` drives every decoder with the limits of each of the default simulated
study's participants in turn (one practice each).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from decoder_files import SHIPPED, env_of, finish, name_of

from ula import decoders, envs, provenance
from ula.config import load_preset
from ula.envs import registry
from ula.evaluate import _cases
from ula.person import PersonConfig, PersonLikeUser, limits, run_episode
from ula.provenance import CpuShare, machine
from ula.settings import plain
from ula.study.participants import population
from ula.study.simulate import SimulatedStudy

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_RUNS = ROOT / "docs" / "results" / "default"
ORDERED = ROOT / "docs" / "results" / "ordered_latent" / "opening_s0"
WITHIN = 0.02
"""Final errors at most this (m or rad) count as "within", as in the README's tables."""


def default_decoders() -> list[Path]:
    """Shipped decoders, the default runs' seed 0 of every task, the ordered-latent decoders."""
    runs = sorted(p for p in DEFAULT_RUNS.iterdir() if re.fullmatch(r"[a-z]+_s0", p.name))
    return (sorted(SHIPPED.glob("*.pt")) + [r / "ours.pt" for r in runs if (r / "ours.pt").is_file()]
            + sorted(ORDERED.glob("*.pt")))


def run_folder(path: Path) -> Path | None:
    """The run folder the decoder's figures are in: its own, or the ``default`` run whose ``ours.pt`` has its bytes."""
    if (path.parent / "results.json").is_file():
        return path.parent
    mine = provenance.digest(path)
    for run in sorted(DEFAULT_RUNS.iterdir()):
        ours = run / "ours.pt"
        if ours.is_file() and (run / "results.json").is_file() and provenance.digest(ours) == mine:
            return run
    return None


def planner(path: Path) -> tuple[float | None, int | None, str]:
    """The simulated human's committed mean final error for this decoder, its episode count and where it is from."""
    folder = run_folder(path)
    if folder is not None:
        ours = json.loads((folder / "results.json").read_text())["methods"]["ours"]
        return float(ours["mean_final_error"]), int(ours["n"]), f"{folder.name}/results.json"
    own = path.with_suffix(".json")
    if own.is_file():
        ev = json.loads(own.read_text()).get("eval") or {}
        if "mean_final_error" in ev:
            return float(ev["mean_final_error"]), ev.get("n"), own.name
    return None, None, "-"


def drive(path: Path, env: str, n_placements: int, config: PersonConfig) -> dict[str, Any]:
    """Practise once, then drive every evaluation episode; the records and the table."""
    decoder = decoders.load(path)
    eval_config = dataclasses.replace(load_preset("default", env, 0).eval, n_placements=n_placements)
    cases = _cases(env, eval_config)
    user = PersonLikeUser(config)
    start = time.perf_counter()
    table = user.practice(env, decoder)
    practice_s = time.perf_counter() - start
    gym_env = envs.make(env)
    episodes = []
    try:
        for i, (placement, begin, goal) in enumerate(cases):
            options = {**begin, "placement": placement, "q": envs.robot.HOME_Q}
            r = run_episode(gym_env, user, goal, options, seed=eval_config.placement_seed + i)
            episodes.append({"start": begin, "goal": goal.tolist(), **{k: r[k] for k in (
                "final_error", "closest_error", "input_changes", "switches", "off_table")},
                "start_error": float(np.linalg.norm(np.array(r["trajectory"][0]) - goal)),
                "final_state": r["trajectory"][-1]})
    finally:
        gym_env.close()
    return {"table": table.to_dict(), "episodes": episodes, "practice_s": practice_s,
            "seconds": time.perf_counter() - start, "placement_seed": eval_config.placement_seed,
            "n_placements": n_placements}


HEADER = (f"{'task':<9} {'decoder':<28} {'n':>3} {'person':>10} {'median':>10} {'within':>7} {'closest':>10} "
          f"{'start':>10} {'gave up':>7} {'planner':>10} {'x':>6} {'moved % (+1/-1/+.5/-.5 | 2-D 8)':>32} {'reach s':>32} {'s':>5}")


def row(task: str, name: str, result: dict[str, Any], plan: tuple[float | None, int | None, str], show: Any) -> str:
    final = np.array([e["final_error"] for e in result["episodes"]])
    closest = np.array([e["closest_error"] for e in result["episodes"]])
    begin = np.array([e["start_error"] for e in result["episodes"]])
    within = f"{int((final <= WITHIN).sum())}/{len(final)}"
    gave_up = np.mean([e["switches"] for e in result["episodes"]])
    table = result["table"]
    moved = "/".join(f"{100 * m:.0f}" for m in table["moved"])
    reach = "/".join("-" if r is None else f"{r / 10:.1f}" for r in table["reach_steps"])
    mean, n_plan, _ = plan
    mark = "" if n_plan in (None, len(final)) else "*"
    planned = "-" if mean is None else show(mean) + mark
    ratio = "-" if not mean else f"{final.mean() / mean:.1f}"
    return (f"{task:<9} {name:<28} {len(final):>3} {show(final.mean()):>10} {show(float(np.median(final))):>10} "
            f"{within:>7} {show(closest.mean()):>10} {show(begin.mean()):>10} {gave_up:>7.1f} {planned:>10} {ratio:>6} {moved:>32} "
            f"{reach:>32} {result['seconds']:>5.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--decoders", nargs="+", type=Path, help="decoder files (default: see the module docstring)")
    parser.add_argument("--env", help="environment of every decoder (task name or scene path)")
    parser.add_argument("--placements", type=int, default=None,
                        help="evaluation placements per decoder (default: the default preset's, 10)")
    parser.add_argument("--participant", nargs="+", default=["median"],
                        help="whose limits: median (default), P01..P10, or all (each of P01..P10 in turn)")
    parser.add_argument("--json", type=Path, help="write every decoder's table and episodes here")
    args = parser.parse_args()
    torch.set_num_threads(1)  # one decoder call per control step: more threads only contend on a shared machine
    who = [p.pid for p in population(SimulatedStudy().design.participants, SimulatedStudy().seed)] if (
        args.participant == ["all"]) else args.participant
    configs = {p: PersonConfig(participant=p) for p in who}
    paths = args.decoders or default_decoders()

    info = machine()
    print(f"person_user.py, {time.strftime('%Y-%m-%d %H:%M')}; {info['cpu']}, {info['cores']} cores, torch kernels "
          f"{info['torch_cpu_capability']}; load average {os.getloadavg()[0]:.2f} at the start")
    print(f"config: {json.dumps(plain(dataclasses.asdict(configs[who[0]])))}" + (
        f" (participant: each of {', '.join(who)})" if len(who) > 1 else ""))
    for p, config in configs.items():
        lim = limits(config, 1 / envs.CONTROL_HZ)
        print(f"limits ({p}): reaction {lim.reaction_steps / envs.CONTROL_HZ:.1f} s, a decision every "
              f"{lim.replan_steps / envs.CONTROL_HZ:.1f} s, stick noise {lim.noise:.3f}, deadband "
              f"{config.stick.deadband}")
    print("person / median / closest: the person-like user's final error (mean, median) and closest error (mean); "
          f"within: final error <= {WITHIN} (m or rad); start: the error at the episode's start (what a stick never "
          "pushed leaves, where nothing moves by itself); gave up: inputs given up per episode; planner: the simulated "
          "human's committed mean final error on the same episodes (* other episodes); x: person / planner; moved: "
          "share of the practice holds of each input that moved the variable; reach: median reach time of each input "
          "from a practice reset (-: never moved it); s: wall seconds of practice and episodes.")
    print()
    print(HEADER)
    share = CpuShare()
    done: dict[tuple[str, str], tuple[str, dict[str, Any]]] = {}
    out = []
    for path in paths:
        path = Path(path)
        key = provenance.digest(path)
        env = env_of(path, args.env, run_folder(path) or path.parent, prog="person_user")
        task = registry.task(env)
        n = args.placements or load_preset("default", env, 0).eval.n_placements
        plan = planner(path)
        for p, config in configs.items():
            name = name_of(path) + (f" [{p}]" if len(who) > 1 else "")
            if (key, p) in done:
                first, result = done[key, p]
                name = f"{name} (= {first})"
            else:
                result = drive(path, env, n, config)
                done[key, p] = (name, result)
            print(row(task.name, name, result, plan, task.show), flush=True)
            out.append({"decoder": str(path), "name": name, "env": env, "sha256": key, "participant": p,
                        "planner": plan, **result})
    finish(share, args.json, {"configs": {p: plain(dataclasses.asdict(c)) for p, c in configs.items()},
                              "machine": info, "decoders": out}, str)


if __name__ == "__main__":
    main()
