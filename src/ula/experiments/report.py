"""The report of a reproduction: results table, figure, and the table of the paper's ordering claims.

Claims (rows compare per-episode final state errors; "A < B" means A's errors are lower):

* C1 Ours < Kinesthetic, in each of the paper's four environments (opening, pouring, scooping, pushing).
* C2 Teleop σ=0 < Ours, in each of the four.
* C3 Ours < Teleop σ=0.01 and Ours < Teleop σ=0.1, in each of the four.
* C4 on Reaching: Ours is worst (every other demonstration-based method and Ours + Teleop < Ours) and
  Ours + Teleop is best (Ours + Teleop < Kinesthetic and each Teleop).

The random-policy ablation is in the results table and the figure, in no claim.

The report is built from the cells that are done (:func:`ula.experiments.cells.staleness`: a valid stamp, whether
or not the dataset is still there), so it can be made from committed units alone; it says how many (environment,
seed) units each environment's numbers rest on, and each unit's machine, wall time and CPU seconds (its
``unit.json``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ula.data import Dataset, error_motion
from ula.envs.registry import TASKS
from ula.experiments import cells, stats
from ula.experiments.cells import MAIN_ENVIRONMENTS, METHODS, ReproduceConfig, cell_dir, dataset_path, grid
from ula.files import write_json_atomic, write_text_atomic

TELEOPS = ("teleop_0", "teleop_0.01", "teleop_0.1")
NOISE_TEXT = {"execution": "sent to the arm with each command, so the recorded states follow the noisy motion (as "
                           "the paper describes its participants)",
              "labels": "added to the recorded actions only; the states are those of the noise-free motion"}
CLAIMS = {
    "C1": "Ours < Kinesthetic in every environment",
    "C2": "Teleop σ=0 < Ours",
    "C3": "Ours < Teleop σ=0.01 and Ours < Teleop σ=0.1",
    "C4": "Reaching: Ours is worst and Ours + Teleop is best",
}


def comparisons(envs: tuple[str, ...]) -> list[stats.Comparison]:
    """The claim rows for the environments of a run."""
    rows = []
    main = [e for e in MAIN_ENVIRONMENTS if e in envs]
    rows += [stats.Comparison("C1", e, "ours", "kinesthetic") for e in main]
    rows += [stats.Comparison("C2", e, "teleop_0", "ours") for e in main]
    rows += [stats.Comparison("C3", e, "ours", t) for e in main for t in ("teleop_0.01", "teleop_0.1")]
    if "reaching" in envs:
        rows += [stats.Comparison("C4", "reaching", m, "ours") for m in ("kinesthetic", *TELEOPS, "ours_teleop")]
        rows += [stats.Comparison("C4", "reaching", "ours_teleop", m) for m in ("kinesthetic", *TELEOPS)]
    return rows


def load_results(config: ReproduceConfig, out: Path) -> dict[tuple[str, str, int], dict[str, Any]]:
    """The result of every done cell of the grid (by its stamp), by (env, method, seed)."""
    results = {}
    for env, method, seed in grid(config):
        if cells.is_done(cells.Task("cell", env, method, seed), config, out):
            path = cell_dir(out, env, method, seed) / "result.json"
            results[(env, method, seed)] = json.loads(path.read_text())
    return results


def _record(path: Path) -> dict[str, Any] | None:
    """A unit's record, None when there is none or it cannot be read (it is a record only)."""
    try:
        value = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def _machine(run: dict[str, Any]) -> str:
    m = run.get("machine") if isinstance(run.get("machine"), dict) else {}
    return f"{m.get('cpu', '?')} ({m.get('cores', '?')} cores, {m.get('torch_cpu_capability', '?')})"


def units_section(config: ReproduceConfig, out: Path, results: dict) -> str:
    """Markdown: how many units (seeds) each environment's numbers rest on, and a table of every unit with a done
    cell: cells done, the machine(s), wall time, summed task time and CPU seconds (from its ``unit.json``)."""
    expected = {u: sum(1 for e, _m, s in grid(config) if (e, s) == u) for u in cells.all_units(config)}
    done = {u: sum(1 for (e, _m, s) in results if (e, s) == u) for u in expected}
    lines = []
    for env in config.envs:
        full = [s for (e, s), n in done.items() if e == env and n == expected[(e, s)]]
        part = [s for (e, s), n in done.items() if e == env and 0 < n < expected[(e, s)]]
        text = f"- {env}: {len(full)} complete unit(s) of {config.seeds}"
        text += f" (seeds {', '.join(map(str, full))})" if full else ""
        text += f"; partial: seeds {', '.join(map(str, part))}" if part else ""
        lines.append(text)
    table = ["| unit | cells done | machine | runs | wall time (s) | task time (s) | CPU (s) | others' CPU (s) |",
             "|---|---|---|---|---|---|---|---|"]
    for unit, n in done.items():
        if not n:
            continue
        record = _record(cells.unit_record(out, *unit))
        if record is None:
            table.append(f"| {cells.unit_name(*unit)} | {n} / {expected[unit]} | not recorded |" + " – |" * 5)
            continue
        runs = record.get("runs") if isinstance(record.get("runs"), list) else []
        runs = [r for r in runs if isinstance(r, dict)]
        machines = "; ".join(dict.fromkeys(_machine(r) for r in runs)) or "not recorded"
        sums = [record.get(k) for k in ("wall_s", "task_s", "cpu_s", "other_cpu_s")]
        sums = [float(x) if isinstance(x, int | float) else None for x in sums]  # a record only: as it reads
        table.append(f"| {cells.unit_name(*unit)} | {n} / {expected[unit]} | {machines} | {len(runs)} | "
                     + " | ".join(_fmt(x, 1) for x in sums) + " |")
    n_units = sum(1 for u, n in done.items() if n == expected[u])
    return (f"Based on {n_units} complete unit(s) (environment, seed) of the grid's {len(expected)}:\n\n"
            + "\n".join(lines) + "\n\n" + "\n".join(table))


def samples(results: dict[tuple[str, str, int], dict[str, Any]], key: str = "final_error"
            ) -> dict[tuple[str, str], dict[tuple[int, int], float]]:
    """``(env, method) -> {(seed, episode index): error}`` pooled over seeds."""
    out: dict[tuple[str, str], dict[tuple[int, int], float]] = {}
    for (env, method, seed), res in results.items():
        for i, err in enumerate(res[key]):
            out.setdefault((env, method), {})[(seed, i)] = float(err)
    return out


def _fmt(x: float | None, digits: int = 4, unit: str = "") -> str:
    return "–" if x is None else f"{x:.{digits}f}" + (f" {unit}" if unit else "")


def _fmt_p(p: float | None) -> str:
    return "–" if p is None else (f"{p:.2e}" if p < 1e-3 else f"{p:.3f}")


def results_table(config: ReproduceConfig, results: dict) -> tuple[str, list[dict[str, Any]]]:
    """Markdown table (mean, std, n per cell over seeds x episodes) and its rows as records."""
    final, closest = samples(results, "final_error"), samples(results, "closest_error")
    lines = [("| environment | method | seeds | n | final error mean | final std | closest error mean | "
              "closest std | unit |"), "|---|---|---|---|---|---|---|---|---|"]
    records = []
    for env in config.envs:
        for method in config.methods:
            if env not in METHODS[method].envs:
                continue
            f = np.array(list(final.get((env, method), {}).values()))
            c = np.array(list(closest.get((env, method), {}).values()))
            seeds = sum(1 for (e, m, _s) in results if e == env and m == method)
            rec = {"env": env, "method": method, "seeds": seeds, "n": len(f), "unit": TASKS[env].unit,
                   "final_mean": float(f.mean()) if len(f) else None,
                   "final_std": float(f.std(ddof=1)) if len(f) > 1 else None,
                   "closest_mean": float(c.mean()) if len(c) else None,
                   "closest_std": float(c.std(ddof=1)) if len(c) > 1 else None}
            records.append(rec)
            lines.append(f"| {env} | {METHODS[method].label} | {seeds} | {rec['n']} | {_fmt(rec['final_mean'])} | "
                         f"{_fmt(rec['final_std'])} | {_fmt(rec['closest_mean'])} | {_fmt(rec['closest_std'])} | "
                         f"{TASKS[env].unit} |")
    return "\n".join(lines), records


def humans_table(config: ReproduceConfig, results: dict) -> str:
    """Markdown table: each cell's mean final error with both simulated humans and the person-like user, and the
    effort the humans spent."""
    lines = [("| environment | method | greedy: final error | two-stroke: final error | person-like user: final error "
              "| input changes / episode (greedy / two-stroke) | two-stroke searches / episode | unit |"),
             "|---|---|---|---|---|---|---|---|"]
    for env in config.envs:
        for method in config.methods:
            cells = [r["humans"] for (e, m, _s), r in sorted(results.items()) if e == env and m == method
                     and "humans" in r]
            if env not in METHODS[method].envs or not cells:
                continue

            def mean(name: str, key: str, cells=cells) -> float:
                if key == "final_error":
                    return float(np.mean([x for c in cells for x in c[name][key]]))
                return float(np.mean([c[name][key] for c in cells]))  # the same episodes per seed

            changes = f"{mean('greedy', 'mean_input_changes'):.1f} / {mean('two-stroke', 'mean_input_changes'):.1f}"
            people = [x for c in cells if "person" in c for x in c["person"]["final_error"]]
            person_error = _fmt(float(np.mean(people))) if people else "-"
            lines.append(f"| {env} | {METHODS[method].label} | {_fmt(mean('greedy', 'final_error'))} | "
                         f"{_fmt(mean('two-stroke', 'final_error'))} | {person_error} | {changes} | "
                         f"{mean('two-stroke', 'mean_searches'):.1f} | {TASKS[env].unit} |")
    return "\n".join(lines)


def dataset_table(config: ReproduceConfig, out: Path, results: dict) -> str:
    """Markdown table: per (environment, method), how much the datasets of its done cells move the error variables
    (mean over seeds), as their results recorded it (or from the dataset, for a result that predates that)."""
    lines = [("| environment | method | datasets | pairs | steps moving it (> 1e-3) | mean max displacement "
              "per episode | unit |"), "|---|---|---|---|---|---|---|"]
    for env in config.envs:
        for method in config.methods:
            if env not in METHODS[method].envs:
                continue
            stats_ = []
            for seed in range(config.seeds):
                result = results.get((env, method, seed))
                path = dataset_path(out, env, method, seed)
                if result is None:
                    continue
                if "dataset_motion" in result:
                    stats_.append((result["n_pairs"], result["dataset_motion"]["moving"],
                                   result["dataset_motion"]["reach"]))
                elif path.exists():
                    d = Dataset.load(path)
                    stats_.append((len(d), *error_motion(d)))
            if not stats_:
                continue
            pairs, moving, reach = np.mean(np.array(stats_), axis=0)
            lines.append(f"| {env} | {METHODS[method].label} | {len(stats_)} | {pairs:.0f} | {100 * moving:.1f} % | "
                         f"{reach:.3f} | {TASKS[env].unit} |")
    return "\n".join(lines)


def figure(records: list[dict[str, Any]], path: Path) -> Path:
    """Final state error per environment and method (mean, error bars: standard error over seeds x episodes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = list(dict.fromkeys(r["env"] for r in records))
    fig, axes = plt.subplots(1, len(envs), figsize=(3.2 * len(envs), 3.6), squeeze=False)
    colors = plt.get_cmap("tab10")
    keys = list(METHODS)
    for ax, env in zip(axes[0], envs):
        rows = [r for r in records if r["env"] == env]
        x = np.arange(len(rows))
        means = [r["final_mean"] if r["final_mean"] is not None else 0.0 for r in rows]
        sems = [(r["final_std"] or 0.0) / np.sqrt(r["n"]) if r["n"] else 0.0 for r in rows]
        ax.bar(x, means, yerr=sems, capsize=3, color=[colors(keys.index(r["method"])) for r in rows])
        ax.set_xticks(x, [METHODS[r["method"]].label for r in rows], rotation=60, ha="right", fontsize=7)
        ax.set_title(env)
        ax.set_ylabel(f"final state error ({TASKS[env].unit})")
        for xi, r in zip(x, rows):
            if r["n"] == 0:
                ax.text(xi, 0, "n/a", ha="center", va="bottom", fontsize=7)
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)
    return path


def claims_table(rows: list[stats.RowResult]) -> tuple[str, str]:
    """Markdown tables of the claim rows and of the claims they make up."""
    lines = [("| claim | environment | comparison (A < B) | mean A | mean B | n A | n B | p (A<B) | Holm p (A<B) | "
              "p (A>B) | Holm p (A>B) | verdict |"), "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        c = r.comparison
        unit = TASKS[c.env].unit
        verdict = r.verdict + (f" ({r.note})" if r.note else "")
        lines.append(f"| {c.claim} | {c.env} | {METHODS[c.better].label} < {METHODS[c.worse].label} | "
                     f"{_fmt(r.mean_better, unit=unit)} | {_fmt(r.mean_worse, unit=unit)} | {r.n_better} | {r.n_worse} | "
                     f"{_fmt_p(r.p_less)} | {_fmt_p(r.p_less_adj)} | {_fmt_p(r.p_greater)} | "
                     f"{_fmt_p(r.p_greater_adj)} | **{verdict}** |")
    summary = ["| claim | statement | rows | holds | does not hold | inconclusive | verdict |",
               "|---|---|---|---|---|---|---|"]
    for cid, text in CLAIMS.items():
        vs = [r.verdict for r in rows if r.comparison.claim == cid]
        v = stats.claim_verdict(vs) if vs else "not tested (environment not in this run)"
        summary.append(f"| {cid} | {text} | {len(vs)} | {vs.count(stats.HOLDS)} | {vs.count(stats.FAILS)} | "
                       f"{vs.count(stats.INCONCLUSIVE)} | **{v}** |")
    return "\n".join(lines), "\n".join(summary)


def write(config: ReproduceConfig, out: Path, run_info: dict[str, Any]) -> Path:
    """Write ``out/report.md``, ``out/final_error.png`` and ``out/claims.json``; returns the report's path."""
    out = Path(out)
    results = load_results(config, out)
    primary = "/".join(sorted({r["human"] for r in results.values() if "human" in r})) or "run preset's"
    table, records = results_table(config, results)
    fig_path = figure(records, out / "final_error.png")
    rows = stats.judge_rows(comparisons(config.envs), samples(results), config.test, config.alpha)
    claims, summary = claims_table(rows)
    missing = [f"{e}/{m}/seed{s}" for e, m, s in grid(config) if (e, m, s) not in results]
    compute = sum(r["seconds"]["total"] for r in results.values())
    runs = run_info.get("history", [])
    history = "; ".join(f"{h['started']}: {h['wall_s']} s / {h['done']}" for h in runs)
    computing = sum(h["wall_s"] for h in runs if h["done"] > 0)
    text = f"""# Reproduction: latent actions without demonstrations vs. demonstrations

Preset **{config.preset}** (cell settings: ula.config preset `{config.run_preset}`), environments
{', '.join(config.envs)}, seeds 0..{config.seeds - 1} (the units done: "Units" below),
|D| = {config.n_pairs('ours')} (Ours, ablation, Ours + Teleop), {config.n_pairs('kinesthetic')} (Kinesthetic),
{config.n_pairs('teleop_0')} (Teleop).
Teleop noise σ: {NOISE_TEXT[config.demo_noise]}. Results and claims use the {primary} simulated human;
both humans are in "Simulated humans" below.

**Wall time to compute the grid:** {computing:.1f} s ({computing / 3600:.2f} h), summed over the runs in this
directory that computed tasks. **This run:** {run_info['wall_s']:.1f} s with {run_info['jobs']} worker process(es);
tasks computed now: {run_info['done']}, done before (by their stamps): {run_info['cached']}, skipped (only
done tasks read them): {run_info.get('skipped', 0)}, failed: {run_info['failed']}, blocked: {run_info['blocked']}.
Cell compute time recorded in the results (dataset + decoder + evaluation, summed over cells, excluding
pre-training and demonstrations): {compute:.1f} s.
All runs in this directory (start: wall time / tasks computed): {history}.

## Units

An (environment, seed) unit is its pre-trainings, demonstrations and every method's cells with both simulated
humans; units are computed apart (`ula reproduce --unit ENV:SEED`) and their small files committed
(`--collect`). Wall time: from the start of the unit's first task to the end of its last, summed over the runs
that computed its tasks (units computed side by side overlap); task time: the tasks' wall times summed; CPU: the
CPU seconds of the processes that ran them.

{units_section(config, out, results)}

## Results

Errors over seeds x evaluation episodes (n = seeds x placements x starts x goals): *final* = |goal - final
state|, *closest* = |goal - closest state reached| (the paper's metric). Units per environment (m or rad).

{table}

![final state error](final_error.png)

Figure: mean final state error per environment and method; error bars are the standard error of the mean over
seeds x episodes.

## Simulated humans

Each decoder driven by the paper's *greedy* human (the best input held over its look-ahead) and by the
*two-stroke* one (when no held input helps, it also weighs every pair of inputs held one after the other), on the
same episodes. Effort per episode: input changes a person would make, and the two-stroke searches, each of which
weighs every pair of strokes, which a person could not. A planner strong enough makes even a decoder trained on
random motion look usable; where the two-stroke column is far below the greedy one, the decoder needs planning.
The person-like user (`ula.person`) drives the same episodes after five minutes of practice, with no simulator:
what a person holding the stick could expect.

{humans_table(config, results)}

## Datasets

How much each method's data moves the quantity the error is measured on (drawer opening, cup mouth and lip,
lid angle, ball position, end-effector position): the share of steps that change it by more than 1e-3 (m or
rad), and the mean over episodes of the largest distance from the episode's first state. The random-policy
ablation shows what motion without any learned behaviour gives.

{dataset_table(config, out, results)}

## Claims

Test: {stats.TEST_DESCRIPTIONS[config.test]}. Each row has two one-sided p-values; each family is corrected with
Holm-Bonferroni across all {sum(r.p_less is not None for r in rows)} tested rows (family-wise α = {config.alpha}).
A row **holds** when Holm p (A<B) < α, **does not hold** when Holm p (A>B) < α (the opposite ordering is
significant), and is **inconclusive** otherwise or without data. A claim holds when all its rows hold and does
not hold when any row does not. C1-C3 are tested in the paper's four environments (Reaching is the follow-up,
C4); C4's "Ours is worst" compares Ours with the demonstration-based methods and Ours + Teleop, not with the
random-policy ablation.

{summary}

{claims}
"""
    if missing:
        text += f"\n## Missing cells\n\n{len(missing)} cell(s) have no result: {', '.join(missing)}.\n"
    if run_info.get("errors"):
        text += "\n## Errors\n\n" + "\n".join(f"- `{k}`: {v}" for k, v in run_info["errors"].items()) + "\n"
    path = write_text_atomic(out / "report.md", text)
    claims_json = [{**r.comparison.__dict__, **{k: v for k, v in r.__dict__.items() if k != "comparison"}}
                   for r in rows]
    write_json_atomic(out / "claims.json", {"rows": claims_json, "table": records, "figure": fig_path.name})
    return path
