"""``ula reproduce``: every (environment, method, seed) cell of the paper's comparison, then the report.

The grid can be finished in pieces: :func:`reproduce` with ``units`` computes only those (environment, seed)
units, :func:`collect` copies the small files of finished units into a folder that can be committed, and
:func:`merge` (``--from``) copies collected units into an output directory, where their cells count as done by
their stamps (:mod:`ula.experiments.cells`) without their datasets.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ula import provenance
from ula.errors import ConfigError
from ula.experiments import cells, report
from ula.experiments.runner import BLOCKED, CACHED, DONE, FAILED, SKIPPED, Outcome, TaskGraph, default_jobs
from ula.files import atomic_dir, write_json_atomic

STATUSES = (DONE, CACHED, FAILED, BLOCKED, SKIPPED)


def _log(msg: str) -> None:
    print(f"[ula reproduce] {msg}", flush=True)


def _when(t: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(t))


def _read_json(path: Path) -> dict[str, Any]:
    """A record's JSON object; empty when it is missing or unreadable (records are not what decides done)."""
    try:
        value = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}
    return value if isinstance(value, dict) else {}


def _done(task: cells.Task, config: cells.ReproduceConfig, out: Path, log: Callable[[str], None]) -> bool:
    """The runner's done rule (:func:`ula.experiments.cells.staleness`); an output that is there but not done is
    announced with the reasons."""
    reasons = cells.staleness(task, config, out)
    if reasons and cells.output(task, out).exists():
        log(f"{task.key} is not done: {'; '.join(reasons)}")
    return not reasons


def _sum(values: Sequence[Any]) -> float | None:
    numbers = [v for v in values if isinstance(v, int | float)]
    return round(sum(numbers), 1) if len(numbers) == len(values) else None


def _runs(record: dict[str, Any]) -> list[dict[str, Any]]:
    runs = record.get("runs")
    return [r for r in runs if isinstance(r, dict)] if isinstance(runs, list) else []


def _task_records(record: dict[str, Any]) -> dict[str, Any]:
    tasks = record.get("tasks")
    return dict(tasks) if isinstance(tasks, dict) else {}


def unit_totals(record: dict[str, Any]) -> dict[str, Any]:
    """``record`` with its totals (wall time, task time, CPU seconds: sums over its runs) made up again."""
    runs = _runs(record)
    for key in ("wall_s", "task_s", "cpu_s", "other_cpu_s"):
        record[key] = _sum([r.get(key) for r in runs])
    return record


class UnitRecords:
    """Keeps each unit's ``unit.json`` up to date as its tasks finish (a killed run keeps what it computed).

    A record holds every run that computed tasks of the unit (start, machine, ``wall_s`` from the start of its
    first task of the unit to the end of its last, ``task_s`` the sum of the tasks' wall times, ``cpu_s`` their
    CPU seconds and ``other_cpu_s`` what other processes used meanwhile) and the sums over the runs, plus the
    last computation of each task.
    """

    def __init__(self, config: cells.ReproduceConfig, out: Path, tasks: dict[str, cells.Task], started: float,
                 jobs: int, ray: str | None) -> None:
        self.config, self.out, self.tasks = config, Path(out), tasks
        self.run = {"started": _when(started), "id": f"{started:.6f}", "jobs": jobs, "ray": ray,
                    "machine": provenance.machine()}
        self.spans: dict[tuple[str, int], list[float]] = {}

    def __call__(self, key: str, outcome: Outcome) -> None:
        if outcome.status != DONE:
            return
        task = self.tasks[key]
        unit = (task.env, task.seed)
        path = cells.unit_record(self.out, *unit)
        record = _read_json(path) or {"unit": cells.unit_name(*unit), "env": task.env, "seed": task.seed}
        record["preset"] = self.config.preset
        runs = _runs(record)
        mine = next((r for r in runs if r.get("id") == self.run["id"]), None)
        if mine is None or not all(isinstance(mine.get(k), int | float) for k in ("tasks", "task_s", "cpu_s")):
            mine = {**self.run, "tasks": 0, "wall_s": 0.0, "task_s": 0.0, "cpu_s": 0.0, "other_cpu_s": 0.0}
            runs = [r for r in runs if r.get("id") != self.run["id"]] + [mine]
        end = outcome.started + outcome.seconds
        span = self.spans.setdefault(unit, [outcome.started, end])
        span[0], span[1] = min(span[0], outcome.started), max(span[1], end)
        others = mine.get("other_cpu_s")
        mine.update(tasks=mine["tasks"] + 1, wall_s=round(span[1] - span[0], 1),
                    task_s=round(mine["task_s"] + outcome.seconds, 1), cpu_s=round(mine["cpu_s"] + outcome.cpu_s, 1),
                    other_cpu_s=None if not isinstance(others, int | float) or outcome.other_cpu_s is None
                    else round(others + outcome.other_cpu_s, 1))
        record["runs"] = runs
        this = {"seconds": round(outcome.seconds, 1), "cpu_s": outcome.cpu_s, "other_cpu_s": outcome.other_cpu_s,
                "finished": _when(end), "run": self.run["id"]}
        record["tasks"] = {**_task_records(record), key: this}
        write_json_atomic(path, unit_totals(record))


def reproduce(config: cells.ReproduceConfig, out: Path, jobs: int | None = None, log=_log,
              ray: str | None = None, units: Sequence[tuple[str, int]] | None = None,
              merge_from: Path | None = None, compute: bool = True) -> dict[str, Any]:
    """Run (or resume) the cells of ``config`` under ``out`` and write ``out/report.md``.

    Args:
        config: the grid and its settings (see :func:`ula.experiments.cells.preset`).
        out: output directory (created); tasks done there (by their stamps) are not redone.
        jobs: tasks at a time (None: one per core, or per CPU of the Ray cluster; 1 without Ray: in this process).
        log: receives progress lines.
        ray: None: a local process pool; "local": Ray tasks on a local Ray instance; otherwise the address of a
            Ray cluster (``out`` on storage every node sees), see :mod:`ula.experiments.ray_pool`.
        units: (environment, seed) units to compute (None: every unit of the grid); the report covers the grid.
        merge_from: a folder of collected units (:func:`collect`) to copy into ``out`` first (:func:`merge`).
        compute: False runs no task: the report of the cells done.

    Returns:
        dict with the report's path, the wall time, the outcome of every task and how many had each status.
    """
    out = Path(out)
    chosen = cells.check_units(config, units)
    out.mkdir(parents=True, exist_ok=True)
    if merge_from is not None:
        merge(config, Path(merge_from), out, log=log)
    executor = None
    if ray is not None and compute:
        from ula.experiments.ray_pool import RayExecutor

        executor = RayExecutor(None if ray == "local" else ray, cpus=jobs)
        jobs = jobs or executor.cpus
    jobs = jobs or default_jobs()
    start = time.time()
    cpu = provenance.CpuShare()
    # A record of what was asked, not a check: each task's stamp says whether it is done.
    write_json_atomic(out / "reproduce.json", {**dataclasses.asdict(config), "units": [f"{e}:{s}" for e, s in chosen],
                                               "asked": _when(start), "machine": provenance.machine()})
    wanted = set(chosen)
    tasks = {k: t for k, t in cells.tasks(config).items() if (t.env, t.seed) in wanted}
    graph = TaskGraph(
        tasks=tasks,
        deps=lambda t: [d.key for d in cells.dependencies(t)],
        done=functools.partial(_done, config=config, out=out, log=log),
        work=functools.partial(cells.execute, config=config, out=out, human_threads=1 if jobs > 1 else None),
    )
    n_cells = sum(t.kind == "cell" for t in tasks.values())
    if compute:
        where = "worker process(es)" if executor is None else f"Ray task(s) at a time ({ray})"
        log(f"{len(tasks)} tasks ({n_cells} cells) of {len(chosen)} unit(s) in {out}, {jobs} {where}")
        outcomes = graph.run(jobs, log=log, executor=executor,
                             record=UnitRecords(config, out, tasks, start, jobs, ray))
    else:
        done, _ = graph.needed()
        outcomes = {k: Outcome(CACHED if d else SKIPPED) for k, d in done.items()}
        log(f"report only: {sum(done.values())} of {len(tasks)} tasks done, none computed")
    wall = time.time() - start
    count = {s: sum(o.status == s for o in outcomes.values()) for s in STATUSES}
    errors = {k: o.error for k, o in outcomes.items() if o.status in (FAILED, BLOCKED)}
    before = _read_json(out / "run.json")
    history = before.get("history", [])
    records = {k: dataclasses.asdict(o) for k, o in outcomes.items()}
    # The last computation of every task, kept across runs that find it cached.
    computed = {**before.get("computed", {}), **{k: records[k] for k, o in outcomes.items() if o.status == DONE}}
    history.append({"started": _when(start), "wall_s": round(wall, 1), "jobs": jobs, "ray": ray,
                    "units": [f"{e}:{s}" for e, s in chosen], **count, "cpu_s": cpu.read(),
                    "machine": provenance.machine()})
    info = {"wall_s": wall, "jobs": jobs, **count, "errors": errors, "history": history}
    path = report.write(config, out, info)
    write_json_atomic(out / "run.json", {**info, "outcomes": records, "computed": computed})
    log(f"report: {path} ({wall:.1f} s; {count[DONE]} done, {count[CACHED]} cached, {count[SKIPPED]} skipped, "
        f"{count[FAILED]} failed, {count[BLOCKED]} blocked)")
    return {"report": path, "wall_s": wall, "outcomes": outcomes, **count}


def unit_state(config: cells.ReproduceConfig, out: Path, env: str, seed: int) -> tuple[int, int]:
    """(cells done, cells) of one unit in ``out``."""
    unit = [t for t in cells.unit_tasks(config, env, seed).values() if t.kind == "cell"]
    return sum(cells.is_done(t, config, out) for t in unit), len(unit)


def collect(config: cells.ReproduceConfig, out: Path, dest: Path, units: Sequence[tuple[str, int]] | None = None,
            log=_log) -> list[tuple[str, int]]:
    """Copy the small files (:func:`ula.experiments.cells.small_files`) of every finished unit of ``out`` (every
    cell done) into ``dest/<env>_s<seed>/``, in ``out``'s own layout, replacing an earlier copy of the unit;
    returns the units collected. Copied into an output directory (or merged with ``--from``) they make each of
    the unit's cells done there without its datasets, snapshots or checkpoints."""
    out, dest = Path(out), Path(dest)
    if dest.resolve() == out.resolve():
        raise ConfigError(f"--collect {dest} is the output directory itself; name another folder")
    collected = []
    for env, seed in cells.check_units(config, units):
        done, total = unit_state(config, out, env, seed)
        name = cells.unit_name(env, seed)
        if done < total:
            log(f"{name}: {done} of {total} cells done, not collected")
            continue
        files = cells.small_files(config, out, env, seed)
        with atomic_dir(dest / name) as tmp:
            for rel in files:
                (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(out / rel, tmp / rel)
        collected.append((env, seed))
        log(f"{name}: {len(files)} files -> {dest / name}")
    return collected


def _merge_records(mine: dict[str, Any], theirs: dict[str, Any], copied: set[str]) -> dict[str, Any]:
    """One unit's record from two folders: every run of both, and the task records of the cells copied."""
    if not mine:
        return theirs
    runs = _runs(mine)
    runs += [r for r in _runs(theirs) if r not in runs]
    tasks = {**_task_records(mine), **{k: v for k, v in _task_records(theirs).items() if k in copied}}
    return unit_totals({**mine, "runs": runs, "tasks": tasks})


def merge(config: cells.ReproduceConfig, src: Path, out: Path, log=_log) -> list[tuple[str, int]]:
    """Copy the collected units in ``src`` (folders ``<env>_s<seed>`` of :func:`collect`) into ``out``: each cell
    done in ``src`` and not done in ``out`` (its small files, replacing ``out``'s), the unit's other small files
    where ``out`` has none, and the unit's record merged. Returns the units of the grid found in ``src``."""
    src, out = Path(src), Path(out)
    if not src.is_dir():
        raise ConfigError(f"--from {src}: no such folder (a folder of collected units, from --collect)")
    found = []
    for env, seed in cells.all_units(config):
        folder = src / cells.unit_name(env, seed)
        if not folder.is_dir():
            continue
        found.append((env, seed))
        unit = cells.unit_tasks(config, env, seed)
        copied: set[str] = set()
        cell_files: set[Path] = set()
        for task in unit.values():
            if task.kind != "cell":
                continue
            here = cells.cell_dir(folder, task.env, task.name, task.seed)
            cell_files |= {p.relative_to(folder) for p in here.glob("*") if p.is_file()}
            if cells.is_done(task, config, out) or not cells.is_done(task, config, folder):
                continue
            for rel in cells.small_files(config, folder, env, seed):
                if (folder / rel).parent == here:
                    (out / rel).parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(folder / rel, out / rel)
            copied.add(task.key)
        record = cells.unit_record(Path(), env, seed)
        for rel in cells.small_files(config, folder, env, seed):
            if rel not in cell_files and rel != record and not (out / rel).exists():
                (out / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(folder / rel, out / rel)
        theirs = _read_json(folder / record)
        if theirs:
            write_json_atomic(out / record, _merge_records(_read_json(out / record), theirs, copied))
        log(f"{folder.name}: {len(copied)} cell(s) copied from {src}")
    if not found:
        raise ConfigError(f"--from {src} holds no unit of this grid (folders such as "
                          f"{cells.unit_name(config.envs[0], 0)}, made by --collect)")
    return found
