"""``ula reproduce``: every (environment, method, seed) cell of the paper's comparison, then the report."""

from __future__ import annotations

import dataclasses
import functools
import json
import time
from pathlib import Path
from typing import Any

from ula import provenance
from ula.errors import ConfigError
from ula.experiments import cells, report
from ula.experiments.runner import BLOCKED, CACHED, DONE, FAILED, TaskGraph, default_jobs
from ula.files import write_json_atomic

# Fields that change what a cell computes: a directory made with other values is refused (envs, seeds and
# methods may change: they only add or leave out cells).
_IDENTITY = ("preset", "run_preset", "ours_pairs", "demo_noise")


def _log(msg: str) -> None:
    print(f"[ula reproduce] {msg}", flush=True)


def _check_dir(config: cells.ReproduceConfig, out: Path) -> None:
    path = out / "reproduce.json"
    if path.exists():
        saved = json.loads(path.read_text())
        for key in _IDENTITY:
            if saved.get(key) != getattr(config, key):
                raise ConfigError(f"{out} holds a reproduction with {key}={saved.get(key)!r}, not "
                                  f"{getattr(config, key)!r}; use another --out or the same preset")
    write_json_atomic(path, dataclasses.asdict(config))


def reproduce(config: cells.ReproduceConfig, out: Path, jobs: int | None = None, log=_log,
              ray: str | None = None) -> dict[str, Any]:
    """Run (or resume) every cell of ``config`` under ``out`` and write ``out/report.md``.

    Args:
        config: the grid and its settings (see :func:`ula.experiments.cells.preset`).
        out: output directory (created); finished tasks found there are not redone.
        jobs: tasks at a time (None: one per core, or per CPU of the Ray cluster; 1 without Ray: in this process).
        log: receives progress lines.
        ray: None: a local process pool; "local": Ray tasks on a local Ray instance; otherwise the address of a
            Ray cluster (``out`` on storage every node sees), see :mod:`ula.experiments.ray_pool`.

    Returns:
        dict with the report's path, the wall time and the outcome of every task.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _check_dir(config, out)
    executor = None
    if ray is not None:
        from ula.experiments.ray_pool import RayExecutor

        executor = RayExecutor(None if ray == "local" else ray, cpus=jobs)
        jobs = jobs or executor.cpus
    jobs = jobs or default_jobs()
    start = time.time()
    tasks = cells.tasks(config)
    graph = TaskGraph(
        tasks=tasks,
        deps=lambda t: [d.key for d in cells.dependencies(t)],
        output=lambda t: cells.output(t, out),
        work=functools.partial(cells.execute, config=config, out=out, human_threads=1 if jobs > 1 else None),
    )
    n_cells = sum(t.kind == "cell" for t in tasks.values())
    where = "worker process(es)" if executor is None else f"Ray task(s) at a time ({ray})"
    log(f"{len(tasks)} tasks ({n_cells} cells) in {out}, {jobs} {where}")
    outcomes = graph.run(jobs, log=log, executor=executor)
    wall = time.time() - start
    count = {s: sum(o.status == s for o in outcomes.values()) for s in (DONE, CACHED, FAILED, BLOCKED)}
    errors = {k: o.error for k, o in outcomes.items() if o.status in (FAILED, BLOCKED)}
    previous = out / "run.json"
    before = json.loads(previous.read_text()) if previous.exists() else {}
    history = before.get("history", [])
    records = {k: dataclasses.asdict(o) for k, o in outcomes.items()}
    # The last computation of every task, kept across runs that find it cached.
    computed = {**before.get("computed", {}), **{k: records[k] for k, o in outcomes.items() if o.status == DONE}}
    history.append({"started": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(start)), "wall_s": round(wall, 1),
                    "jobs": jobs, "ray": ray, **count, "machine": provenance.machine()})
    info = {"wall_s": wall, "jobs": jobs, **count, "errors": errors, "history": history}
    path = report.write(config, out, info)
    write_json_atomic(out / "run.json", {**info, "outcomes": records, "computed": computed})
    log(f"report: {path} ({wall:.1f} s; {count[DONE]} done, {count[CACHED]} cached, {count[FAILED]} failed, "
        f"{count[BLOCKED]} blocked)")
    return {"report": path, "wall_s": wall, "outcomes": outcomes, **count}
