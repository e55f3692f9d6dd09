"""Print the results tables of docs/results/summary.md (the README keeps the first one's means) from a folder of ``ula run`` outputs named ENV_sSEED.

    python docs/results/tables.py docs/results/default

The environment table (per environment: Ours' and the ablation's mean final error over seeds, episodes within
tolerance, the share of dataset steps that move the object, wall time), the same decoders with the greedy
simulated human (``ENV_sN/greedy/eval_{ours,random}_*.json``, where they exist) and Opening's per-seed table.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np

from ula import data

LABEL = {"opening": "Opening", "scooping": "Scooping", "door": "door (`examples/scenes/door`)",
         "pushing": "Pushing (2-D)", "reaching": "Reaching", "pouring": "Pouring"}
ANGLES = ("scooping", "door")  # errors in rad; the others in m, printed in cm


def load(root: Path) -> dict[str, dict[int, dict]]:
    runs: dict[str, dict[int, dict]] = {}
    for path in sorted(root.glob("*/results.json")):
        match = re.fullmatch(r"(.+)_s(\d+)", path.parent.name)
        if match:
            runs.setdefault(match.group(1), {})[int(match.group(2))] = json.loads(path.read_text())
    return runs


def final(run: dict, method: str) -> np.ndarray:
    return np.array(run["methods"][method]["final_error"])


def seeds_text(seeds: list[int]) -> str:
    if len(seeds) >= 4 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(map(str, seeds))


def env_table(runs: dict[str, dict[int, dict]]) -> list[str]:
    lines = [("| env | seeds | ours: mean final error (per seed) | within 2 cm (0.02 rad) | ablation | ours / ablation "
             "| dataset steps moving the object, ours / random | wall time per run, alone on 2 cores |"),
             "|---|---|---|---|---|---|---|---|"]
    for env, label in LABEL.items():
        if env not in runs:
            continue
        rs, seeds = runs[env], sorted(runs[env])
        scale, unit, digits = (1, "rad", 3) if env in ANGLES else (100, "cm", 2)
        ours = [final(rs[s], "ours").mean() * scale for s in seeds]
        ablation = [final(rs[s], "random").mean() * scale for s in seeds]
        within = sum(int((final(rs[s], "ours") < 0.02).sum()) for s in seeds)
        n = sum(len(final(rs[s], "ours")) for s in seeds)
        moving = [np.mean([data.moving_share(rs[s]["coverage"][m]) for s in seeds]) for m in ("ours", "random")]
        cups = ""
        if env == "reaching":
            by_goal: dict[tuple, list[float]] = {}
            for s in seeds:
                for e in rs[s]["methods"]["ours"]["episodes"]:
                    by_goal.setdefault(tuple(np.round(e["goal"], 3)), []).append(e["final_error"])
            cups = "; per cup " + " / ".join(f"{np.mean(v) * 100:.1f}" for v in by_goal.values())
        wall = [rs[s]["timings_s"]["total"] / 60 for s in seeds]
        per_seed = " / ".join(f"{x:.{digits}f}" for x in ours)
        lines.append(f"| {label} | {seeds_text(seeds)} | **{np.mean(ours):.{digits}f} {unit}** ({per_seed}{cups}) | "
                     f"{within} / {n} | {np.mean(ablation):.{digits}f} {unit} | "
                     f"{100 * np.mean(ours) / np.mean(ablation):.0f} % | {100 * moving[0]:.0f} % / "
                     f"{100 * moving[1]:.0f} % | {min(wall):.1f}-{max(wall):.1f} min |")
    return lines


def greedy_error(run: Path, method: str) -> float:
    """Mean final error of ``method``'s decoder of a run folder with the greedy human (its ``greedy/`` eval)."""
    (path,) = (run / "greedy").glob(f"eval_{method}_*.json")
    return float(np.mean(json.loads(path.read_text())["final_error"]))


def greedy_table(root: Path) -> list[str]:
    lines = [("| env | seeds | ours, greedy human: mean final error (per seed) | ablation, greedy human | ours / ablation "
              "(per seed) | two-stroke human: ours / ablation |"), "|---|---|---|---|---|---|"]
    runs = load(root)
    for env, label in LABEL.items():
        seeds = [s for s in sorted(runs.get(env, {})) if all(
            list((root / f"{env}_s{s}" / "greedy").glob(f"eval_{m}_*.json")) for m in ("ours", "random"))]
        if not seeds:
            continue
        scale, unit, digits = (1, "rad", 3) if env in ANGLES else (100, "cm", 2)

        ours, ablation = ([greedy_error(root / f"{env}_s{s}", m) * scale for s in seeds] for m in ("ours", "random"))
        two = (np.mean([final(runs[env][s], "ours").mean() for s in seeds])
               / np.mean([final(runs[env][s], "random").mean() for s in seeds]))
        lines.append(f"| {label} | {seeds_text(seeds)} | **{np.mean(ours):.{digits}f} {unit}** ("
                     + " / ".join(f"{x:.{digits}f}" for x in ours) + f") | {np.mean(ablation):.{digits}f} {unit} | "
                     f"**{100 * np.mean(ours) / np.mean(ablation):.0f} %** ("
                     + " / ".join(f"{100 * o / a:.0f}" for o, a in zip(ours, ablation)) + ") | "
                     f"{100 * two:.0f} % |")
    return lines


def opening_table(rs: dict[int, dict]) -> list[str]:
    lines = [("| seed | ours: final state error (cm), mean +- std | median | closest state error (cm) | within 2 cm "
             "(final) | ablation: final (cm) | ours / ablation |"),
             "|---|---|---|---|---|---|---|"]
    finals, closest, ablation, within, n = [], [], [], 0, 0
    for s in sorted(rs):
        f, a = final(rs[s], "ours"), final(rs[s], "random")
        c = np.array(rs[s]["methods"]["ours"]["closest_error"])
        finals.append(f.mean())
        closest.append(c.mean())
        ablation.append(a.mean())
        within += int((f < 0.02).sum())
        n += len(f)
        lines.append(f"| {s} | {f.mean() * 100:.2f} +- {f.std(ddof=1) * 100:.2f} | {np.median(f) * 100:.2f} | "
                     f"{c.mean() * 100:.2f} | {(f < 0.02).sum()} / {len(f)} | {a.mean() * 100:.2f} | "
                     f"{100 * f.mean() / a.mean():.0f} % |")
    lines.append(f"| **mean of {len(rs)}** | **{np.mean(finals) * 100:.2f}** | | **{np.mean(closest) * 100:.2f}** | "
                 f"{within} / {n} | {np.mean(ablation) * 100:.2f} | {100 * np.mean(finals) / np.mean(ablation):.0f} % |")
    return lines


def main() -> None:
    runs = load(Path(sys.argv[1]))
    print("\n".join(env_table(runs)))
    print()
    print("\n".join(greedy_table(Path(sys.argv[1]))))
    if "opening" in runs:
        print()
        print("\n".join(opening_table(runs["opening"])))


if __name__ == "__main__":
    main()
