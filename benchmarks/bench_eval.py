"""CPU seconds of the simulated-human evaluation: the reference path vs the exact shortcuts, side by side.

For each env, the committed seed-0 decoder (``docs/results/default/ENV_s0/ours.pt``; ``door`` is
``examples/scenes/door``) is evaluated with the ``default`` preset's evaluation on the first ``--placements``
placements, four ways in one process:

* reference, two-stroke human (``evaluate(..., shortcuts=False)``), and reference, greedy human (``detour`` 0);
* exact, two-stroke human alone (``evaluate``);
* exact, both humans in one pass (``evaluate_humans``), as the reproduction's two human columns need them.

CPU seconds are this process's user + system time (``resource.getrusage``, every thread of it: MuJoCo's look-ahead
threads too), so other processes on a shared machine do not count. It prints the CPU seconds per evaluation and
per episode, the ratios, whether every result of the exact runs equals the reference's (``==`` on the whole result,
every float bit for bit), and whether the episodes equal the ones committed beside the decoder (``results.json``
for the two-stroke human, ``greedy/eval_ours_1000000.json`` for the greedy one; made on an AVX-512 machine).
``--no-reference`` runs only the exact pass of both humans, checked against the committed episodes (all 10
placements: the whole committed evaluation).

    python benchmarks/bench_eval.py                      # Opening and Pushing, 2 placements (~5 min on 2 cores)
    python benchmarks/bench_eval.py --envs opening door --placements 3
    python benchmarks/bench_eval.py --envs opening pushing scooping reaching pouring door --placements 10 --no-reference
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import resource
import sys
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import torch

from ula import config as ula_config
from ula import decoders, envs
from ula.evaluate import evaluate, evaluate_humans

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "results" / "default"
SCENES = {"door": "examples/scenes/door"}


def cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def timed(fn, *args, **kwargs) -> tuple[Any, float]:
    start = cpu_seconds()
    value = fn(*args, **kwargs)
    return value, cpu_seconds() - start


def committed(env: str, human: str, n: int, method: str) -> list[dict[str, Any]] | None:
    """The first ``n`` committed episodes of the seed-0 run's ``method`` decoder with ``human`` ('two-stroke' or
    'greedy')."""
    folder = RESULTS / f"{env}_s0"
    path = folder / "results.json" if human == "two-stroke" else folder / "greedy" / f"eval_{method}_1000000.json"
    if not path.exists():
        return None
    data = json.loads(path.read_text())
    episodes = data["methods"][method]["episodes"] if human == "two-stroke" else data["episodes"]
    return episodes[:n]


def same_as_committed(result: dict[str, Any], env: str, human: str, method: str = "ours") -> str:
    ref = committed(env, human, result["n"], method)
    if ref is None:
        return "no committed file"
    equal = sum(a == b for a, b in zip(result["episodes"], ref))
    return f"{equal}/{result['n']} episodes identical to the committed ones"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=["opening", "pushing"])
    parser.add_argument("--placements", type=int, default=2, help="first N of the default's 10 placements")
    parser.add_argument("--threads", type=int, default=None, help="look-ahead threads (default: the preset's)")
    parser.add_argument("--no-reference", action="store_true", help="only the exact pass, against the committed runs")
    parser.add_argument("--decoder", type=Path, default=None,
                        help="another decoder of the seed-0 run (one env), e.g. its ablation's remade with `ula "
                             "rollout/train --policy random`")
    parser.add_argument("--method", default="ours", help="the committed episodes to compare with (ours, random)")
    args = parser.parse_args()
    if args.decoder is not None and len(args.envs) != 1:
        parser.error("--decoder names one env's decoder: give one env")
    torch.set_num_threads(1)
    print(f"bench_eval {time.strftime('%Y-%m-%d %H:%M')}  python {platform.python_version()}  mujoco "
          f"{mujoco.__version__}  torch {torch.__version__} ({torch.backends.cpu.get_cpu_capability()})  "
          f"{platform.processor() or platform.machine()}")
    print(f"args: {' '.join(sys.argv[1:]) or '(defaults)'}\n")
    totals = {"ref": 0.0, "ref2": 0.0, "exact2": 0.0, "both": 0.0}
    all_identical = True
    for env in args.envs:
        path = SCENES.get(env, env)
        decoder = decoders.load(args.decoder or RESULTS / f"{env}_s0" / "ours.pt", env_id=envs.env_id(path))
        ev = ula_config.load_preset("default", path, 0).eval
        human = ev.human if args.threads is None else dataclasses.replace(ev.human, threads=args.threads)
        ev = dataclasses.replace(ev, n_placements=args.placements, human=human)
        two, greedy = human, dataclasses.replace(human, detour=0)
        print(f"== {env} ({args.decoder or 'committed seed-0 ours.pt'}, compared with the committed '{args.method}' "
              f"episodes): {args.placements} placements, two-stroke human {two}")
        both, t_both = timed(evaluate_humans, path, decoder, ev, [two, greedy], progress=False)
        n = both[0]["n"]
        print(f"  exact, both humans in one pass : {t_both:8.1f} CPU s  ({t_both / n:.2f} per episode pair)")
        for name, result in zip(("two-stroke", "greedy"), both):
            line = same_as_committed(result, env, name, args.method)
            all_identical &= line.startswith(f"{n}/{n}")
            print(f"    {name:10s} {line}; mean final error {result['mean_final_error']:.6f}, "
                  f"{result['mean_detours']:.2f} detours / episode")
        if args.no_reference:
            continue
        ref2, t_ref2 = timed(evaluate, path, decoder, ev, progress=False, shortcuts=False)
        refg, t_refg = timed(evaluate, path, decoder, dataclasses.replace(ev, human=greedy), progress=False,
                             shortcuts=False)
        exact2, t_exact2 = timed(evaluate, path, decoder, ev, progress=False)
        identical = exact2 == ref2 and both[0] == ref2 and both[1] == refg
        all_identical &= identical
        print(f"  reference, two-stroke          : {t_ref2:8.1f} CPU s  ({t_ref2 / n:.2f} per episode)")
        print(f"  reference, greedy              : {t_refg:8.1f} CPU s  ({t_refg / n:.2f} per episode)")
        print(f"  exact, two-stroke alone        : {t_exact2:8.1f} CPU s  ({t_exact2 / n:.2f} per episode)")
        print(f"  ratio two-stroke alone (reference / exact)            : {t_ref2 / t_exact2:.2f}x")
        print(f"  ratio both humans (reference two-stroke + greedy / one pass): {(t_ref2 + t_refg) / t_both:.2f}x")
        print(f"  every result identical to the reference (==): {identical}")
        print(f"    reference two-stroke: {same_as_committed(ref2, env, 'two-stroke', args.method)}; greedy: "
              f"{same_as_committed(refg, env, 'greedy', args.method)}")
        totals["ref"] += t_ref2 + t_refg
        totals["ref2"] += t_ref2
        totals["exact2"] += t_exact2
        totals["both"] += t_both
        print()
    if not args.no_reference:
        print(f"all envs: two-stroke alone {totals['ref2']:.1f} -> {totals['exact2']:.1f} CPU s "
              f"({totals['ref2'] / totals['exact2']:.2f}x); both humans {totals['ref']:.1f} -> {totals['both']:.1f} "
              f"CPU s ({totals['ref'] / totals['both']:.2f}x)")
    print(f"every episode identical: {all_identical}")
    return 0 if all_identical else 1


if __name__ == "__main__":
    np.set_printoptions(precision=4)
    sys.exit(main())
