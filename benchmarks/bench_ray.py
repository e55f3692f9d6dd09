"""Wall time of one small reproduction grid per worker count, on the local process pool and on Ray, side by side.

    python benchmarks/bench_ray.py [--workers 1,2] [--seeds 4] [--envs opening] [--methods ours,random]

Each contender computes the same grid (the ``quick`` preset: per seed one pre-training and one cell per method)
from scratch in a fresh directory: ``ula reproduce`` with ``--jobs N`` on its process pool, and with
``--ray --jobs N`` on a local Ray instance of N CPUs (its start included, as a user of ``--ray`` waits for it).
Contenders run in turn, the order rotated each round; the speed-up per added worker is the one-worker time over
the N-worker time of the same executor (best of the rounds: load from elsewhere only ever adds time), from this
run, and the results of every cell are checked equal across
contenders (same seeds, same numbers).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from ula.experiments import preset, reproduce


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--envs", default="opening")
    parser.add_argument("--methods", default="ours,random")
    parser.add_argument("--rounds", type=int, default=1)
    args = parser.parse_args()
    workers = [int(w) for w in args.workers.split(",")]
    config = preset("quick", envs=tuple(args.envs.split(",")), methods=tuple(args.methods.split(",")),
                    seeds=args.seeds)
    contenders = [(executor, n) for executor in ("processes", "ray") for n in workers]
    wall: dict[tuple[str, int], list[float]] = {c: [] for c in contenders}
    results: dict[tuple[str, int], dict[str, list[float]]] = {}
    for r in range(args.rounds):
        for executor, n in contenders[r % len(contenders):] + contenders[:r % len(contenders)]:
            with tempfile.TemporaryDirectory() as tmp:
                start = time.perf_counter()
                summary = reproduce(config, Path(tmp), jobs=n, log=lambda _: None,
                                    ray="local" if executor == "ray" else None)
                wall[(executor, n)].append(time.perf_counter() - start)
                if summary["failed"] or summary["blocked"]:
                    raise SystemExit(f"{executor} x {n}: {summary['failed']} failed, {summary['blocked']} blocked")
                results[(executor, n)] = {str(p.relative_to(tmp)): json.loads(p.read_text())["final_error"]
                                          for p in sorted(Path(tmp).glob("cells/**/result.json"))}
            print(f"round {r}: {executor} x {n}: {wall[(executor, n)][-1]:.1f} s", flush=True)
    first = next(iter(results.values()))
    same = all(v == first for v in results.values())
    n_tasks = len(first) + args.seeds * sum(m in ("ours", "ours_teleop") for m in config.methods)
    print(f"\ngrid: quick preset, envs {args.envs}, methods {args.methods}, {args.seeds} seeds "
          f"({len(first)} cells, {n_tasks} tasks with pre-training); {args.rounds} round(s)")
    print(f"{'executor':<10} {'workers':>7} {'best s':>8} {'all rounds s':>20} {'speed-up':>9} {'per worker':>10}")
    for executor, n in contenders:
        t, one = min(wall[(executor, n)]), min(wall[(executor, workers[0])])
        speedup = one / t * workers[0]
        rounds = " / ".join(f"{x:.1f}" for x in wall[(executor, n)])
        print(f"{executor:<10} {n:>7} {t:>8.1f} {rounds:>20} {speedup:>8.2f}x {speedup / n:>9.2f}")
    print(f"\ncell results equal across every executor and worker count: {same}")


if __name__ == "__main__":
    main()
