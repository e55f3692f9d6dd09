"""The grid of the paper's comparison and the work of each task in it.

A *cell* is (environment, method, seed) -> dataset -> decoder -> evaluation -> ``result.json``, made by the stage
functions of :mod:`ula.pipeline` (the same as ``ula run``'s) with the cell's paths and seeds. Upstream artifacts
that several cells share are tasks of their own, made once: pre-training per (env, seed) for Ours and, on
Reaching, for Ours + Teleop (replay buffer seeded with the Teleop demonstrations), and each demonstration dataset.

Layout under the output directory::

    reproduce.json                                   the resolved reproduction config
    shared/<env>/seed<s>/ours/pretrain/              SAC on the intrinsic reward (see ula.pretrain)
    shared/<env>/seed<s>/ours_teleop/pretrain/       the same, replay buffer seeded with Teleop demos
    shared/<env>/seed<s>/<ours|ours_teleop>/pretrain_done.json   written when pre-training has finished
    shared/<env>/seed<s>/demos/<method>.h5           Kinesthetic / Teleop demonstrations (ula.demos)
    cells/<env>/<method>/seed<s>/dataset.h5          the cell's dataset (policy rollouts; demos stay in shared/)
    cells/<env>/<method>/seed<s>/decoder.pt          the cell's decoder (ula.latent)
    cells/<env>/<method>/seed<s>/result.json         per-episode final and closest errors: the cell is done
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ula import data, latent, pipeline, seeds
from ula.config import RunConfig, load_preset, to_dict
from ula.envs import registry
from ula.errors import ConfigError
from ula.evaluate import EFFORT
from ula.files import atomic_path, write_json_atomic
from ula.human import HumanConfig

ENVIRONMENTS = tuple(t.name for t in registry.TASKS.values() if t.comparison)
"""The tasks of the paper's comparison (the user study's Household is not one)."""
MAIN_ENVIRONMENTS = registry.in_comparison("main")
"""The paper's first comparison (Fig. 3); Reaching is its follow-up (Fig. 4)."""

KINESTHETIC_RATIO = 23.5 / 14.0
TELEOP_RATIO = 16.3 / 14.0
"""Dataset sizes relative to Ours' (the paper: |D| = 14k Ours, 23.5k Kinesthetic, 16.3k Teleop)."""



@dataclass(frozen=True)
class Method:
    """One column of the comparison."""

    key: str
    """Name in paths and on the command line."""
    label: str
    """Name in the report."""
    source: str
    """Where the data comes from: 'policy' (pre-trained SAC snapshots), 'random' or 'demos'."""
    demo_kind: str = ""
    """'teleop' or 'kinesthetic' for source 'demos'."""
    sigma: float = 0.0
    """Std of the Gaussian noise on demonstrated actions, rad/s."""
    envs: tuple[str, ...] = ENVIRONMENTS
    """Environments the method runs in."""


METHODS: dict[str, Method] = {m.key: m for m in (
    Method("ours", "Ours", "policy"),
    Method("kinesthetic", "Kinesthetic", "demos", "kinesthetic"),
    Method("teleop_0", "Teleop σ=0", "demos", "teleop", 0.0),
    Method("teleop_0.01", "Teleop σ=0.01", "demos", "teleop", 0.01),
    Method("teleop_0.1", "Teleop σ=0.1", "demos", "teleop", 0.1),
    Method("random", "Random (ablation)", "random"),
    Method("ours_teleop", "Ours + Teleop", "policy", envs=("reaching",)),
)}
SEED_DEMOS = "teleop_0"
"""The demonstrations Ours + Teleop seeds its replay buffer with."""
DEMO_NOISE = ("execution", "labels")
"""Where the Teleop noise σ enters: 'execution' (the paper's: the participants' executed motion is noisy, so the
recorded states follow the noisy commands) or 'labels' (added to the recorded actions alone)."""
TWO_STROKE_DETOUR = 10
"""Steps per stroke of the two-stroke human where the run preset's human is the greedy one (``default``'s)."""


@dataclass(frozen=True)
class ReproduceConfig:
    """What ``ula reproduce`` runs."""

    preset: str = "full"
    """Name of this reproduction preset (quick, budget, full)."""
    run_preset: str = "default"
    """ula.config preset (name or JSON file) giving each cell's pre-training, rollout, autoencoder and eval settings."""
    envs: tuple[str, ...] = ENVIRONMENTS
    """Environments of the grid."""
    seeds: int = 5
    """Seeds 0..seeds-1 of every cell."""
    methods: tuple[str, ...] = tuple(METHODS)
    """Methods of the grid."""
    ours_pairs: int | None = None
    """|D| of Ours, the ablation and Ours + Teleop (None: the run preset's rollout.n_pairs); demonstrations scale
    from it in the paper's proportions."""
    demo_noise: str = "execution"
    """Where the Teleop noise σ enters the demonstrations (:data:`DEMO_NOISE`)."""
    test: str = "mannwhitney"
    """Statistical test of the claims: 'mannwhitney' or 'wilcoxon' (paired)."""
    alpha: float = 0.05
    """Family-wise error rate of the claims (Holm-Bonferroni)."""

    def __post_init__(self) -> None:
        if not self.envs or not self.methods:
            raise ConfigError(f"the reproduction needs at least one environment and one method, got envs "
                              f"{list(self.envs)} and methods {list(self.methods)}")
        for env in self.envs:
            if env not in ENVIRONMENTS:
                raise ConfigError(f"unknown environment '{env}'; use some of {', '.join(ENVIRONMENTS)}")
        for m in self.methods:
            if m not in METHODS:
                raise ConfigError(f"unknown method '{m}'; use some of {', '.join(METHODS)}")
        if self.seeds < 1:
            raise ConfigError(f"seeds must be >= 1, got {self.seeds}")
        if self.demo_noise not in DEMO_NOISE:
            raise ConfigError(f"demo_noise must be one of {', '.join(DEMO_NOISE)}, got '{self.demo_noise}'")

    def run_config(self, env: str, seed: int) -> RunConfig:
        """The run config of one (env, seed): the run preset, no progress bars, the seed's evaluation placements.

        Each seed is evaluated on placements of its own (:func:`ula.seeds.reproduce_placements`), the same for
        every method, so the pooled episodes span ``seeds`` x ``n_placements`` placements.
        """
        config = load_preset(self.run_preset, env, seed)
        placement_seed = seeds.reproduce_placements(config.eval.placement_seed, seed)
        return dataclasses.replace(config, pretrain=dataclasses.replace(config.pretrain, progress=False),
                                   eval=dataclasses.replace(config.eval, placement_seed=placement_seed))

    def n_pairs(self, method: str) -> int:
        """|D| of a method's dataset."""
        ours = self.ours_pairs or self.run_config(self.envs[0], 0).rollout.n_pairs
        m = METHODS[method]
        if m.source != "demos":
            return ours
        return round(ours * (KINESTHETIC_RATIO if m.demo_kind == "kinesthetic" else TELEOP_RATIO))


PRESETS = {
    "quick": ReproduceConfig(preset="quick", run_preset="quick", seeds=1),
    "budget": ReproduceConfig(preset="budget", run_preset="reproduce", seeds=5, demo_noise="labels"),
    "full": ReproduceConfig(preset="full", run_preset="default", seeds=5),
}
"""``full``: every cell as ``ula run``'s ``default`` (its SAC budget and simulated human); ``budget``: the grid of
``docs/reproduce/report.md``, sized to fit 2 hours of a 2-core machine (a fifth of the SAC budget, label noise);
``quick``: a smoke test."""


def humans(config: RunConfig) -> dict[str, HumanConfig]:
    """Both simulated humans of a cell, by name: 'greedy' (the paper's: the best held input) and 'two-stroke' (also
    plans two held inputs in a row); the run preset's own is one of them, the other differs in ``detour`` alone."""
    own = config.eval.human
    every = own.replan_every  # a stroke spans whole decisions
    detour = own.detour or -(-TWO_STROKE_DETOUR // every) * every
    return {"two-stroke": dataclasses.replace(own, detour=detour), "greedy": dataclasses.replace(own, detour=0)}


def primary_human(config: RunConfig) -> str:
    """The name of the run preset's own human, whose errors the results table and the claims use."""
    return "two-stroke" if config.eval.human.detour else "greedy"


def preset(name: str, **changes: Any) -> ReproduceConfig:
    """A reproduction preset (``quick``, ``full``) with fields replaced."""
    if name not in PRESETS:
        raise ConfigError(f"unknown reproduce preset '{name}'; use one of {', '.join(PRESETS)}")
    return dataclasses.replace(PRESETS[name], **{k: v for k, v in changes.items() if v is not None})


@dataclass(frozen=True)
class Task:
    """A unit of work: ``kind`` 'pretrain' (name: ours / ours_teleop), 'demos' (name: method) or 'cell'."""

    kind: str
    env: str
    name: str
    seed: int

    @property
    def key(self) -> str:
        return f"{self.kind}:{self.env}:{self.name}:seed{self.seed}"


def grid(config: ReproduceConfig) -> list[tuple[str, str, int]]:
    """Every (env, method, seed) cell of the config."""
    return [(env, m, s) for env in config.envs for m in config.methods if env in METHODS[m].envs
            for s in range(config.seeds)]


def dependencies(task: Task) -> list[Task]:
    """The tasks whose outputs ``task`` reads."""
    if task.kind == "pretrain":
        return [Task("demos", task.env, SEED_DEMOS, task.seed)] if task.name == "ours_teleop" else []
    if task.kind == "cell":
        m = METHODS[task.name]
        if m.source == "policy":
            return [Task("pretrain", task.env, task.name, task.seed)]
        if m.source == "demos":
            return [Task("demos", task.env, task.name, task.seed)]
    return []


def tasks(config: ReproduceConfig) -> dict[str, Task]:
    """Every task the grid needs (cells and their upstream artifacts), by key."""
    found: dict[str, Task] = {}
    todo = [Task("cell", env, m, s) for env, m, s in grid(config)]
    while todo:
        task = todo.pop()
        if task.key not in found:
            found[task.key] = task
            todo.extend(dependencies(task))

    # Longest first: pre-training (minutes each in the full preset) and the demos it reads, then the rest.
    def rank(t: Task) -> int:
        return {"pretrain": 1, "demos": 0 if t.name == SEED_DEMOS else 2}.get(t.kind, 3)

    return {t.key: t for t in sorted(found.values(), key=lambda t: (rank(t), t.seed, t.env, t.name))}


def seed_dir(out: Path, env: str, seed: int) -> Path:
    return Path(out) / "shared" / env / f"seed{seed}"


def cell_dir(out: Path, env: str, method: str, seed: int) -> Path:
    return Path(out) / "cells" / env / method / f"seed{seed}"


def output(task: Task, out: Path) -> Path:
    """The file whose existence means ``task`` is done (each is written atomically, last)."""
    if task.kind == "pretrain":
        return seed_dir(out, task.env, task.seed) / task.name / "pretrain_done.json"
    if task.kind == "demos":
        return seed_dir(out, task.env, task.seed) / "demos" / f"{task.name}.h5"
    return cell_dir(out, task.env, task.name, task.seed) / "result.json"


def execute(task: Task, config: ReproduceConfig, out: Path, human_threads: int | None = None) -> None:
    """Do one task (in a worker process); its output file appears only when it has finished."""
    if task.kind == "pretrain":
        _pretrain(task, config, out)
    elif task.kind == "demos":
        _demos(task, config, out)
    else:
        run_cell(config, out, task.env, task.name, task.seed, human_threads)


def pretrain_config(task: Task, config: ReproduceConfig, out: Path) -> RunConfig:
    """The run config a pre-training task runs with: the run preset's, and for Ours + Teleop SAC's replay buffer
    seeded with the (env, seed)'s Teleop demonstrations."""
    run = config.run_config(task.env, task.seed)
    if task.name != "ours_teleop":
        return run
    demos = output(Task("demos", task.env, SEED_DEMOS, task.seed), out)
    return dataclasses.replace(run, pretrain=dataclasses.replace(run.pretrain, seed_dataset=str(demos)))


def _pretrain(task: Task, config: ReproduceConfig, out: Path) -> None:
    start = time.time()
    run = pretrain_config(task, config, out)
    policy = pipeline.pretrain(run, output(task, out).parent)
    write_json_atomic(output(task, out), {"policy": str(policy), "config": to_dict(run.pretrain),
                                          "seconds": round(time.time() - start, 1)})


def _demos(task: Task, config: ReproduceConfig, out: Path) -> None:
    from ula import demos  # scripted demonstrators

    m = METHODS[task.name]
    dataset = demos.collect_demos(task.env, m.demo_kind, config.n_pairs(task.name),
                                  seed=seeds.reproduce_demos(task.seed), sigma=m.sigma,
                                  noise_in_execution=config.demo_noise == "execution")
    # The demo file may be completed in more than one write: finish it aside, then rename it into place.
    with atomic_path(output(task, out)) as part:
        dataset.save(part)


def dataset_path(out: Path, env: str, method: str, seed: int) -> Path:
    """Where the dataset of a cell is: the shared demonstrations, or the cell's own rollouts."""
    if METHODS[method].source == "demos":
        return output(Task("demos", env, method, seed), out)
    return cell_dir(out, env, method, seed) / "dataset.h5"


def cell_dataset(config: ReproduceConfig, out: Path, env: str, method: str, seed: int) -> data.Dataset:
    """The cell's dataset: demonstrations, or rollouts of the pre-trained snapshots or of the random policy
    (:func:`ula.pipeline.collect_dataset`, as ``ula run`` collects them)."""
    m = METHODS[method]
    path = dataset_path(out, env, method, seed)
    if m.source == "demos":
        return data.Dataset.load(path)
    run = config.run_config(env, seed)
    cfg = dataclasses.replace(run.rollout, n_pairs=config.n_pairs(method))
    files = (pipeline.snapshot_files(seed_dir(out, env, seed) / method, cfg.n_snapshots) if m.source == "policy"
             else [])
    return pipeline.collect_dataset(env, "random" if m.source == "random" else method, cfg, path, files)


def run_cell(config: ReproduceConfig, out: Path, env: str, method: str, seed: int,
             human_threads: int | None = None) -> dict[str, Any]:
    """dataset -> decoder -> simulated-human evaluation -> ``result.json`` (the stages of :mod:`ula.pipeline`);
    returns the result."""
    start = time.time()
    run = config.run_config(env, seed)
    if human_threads is not None:  # identical results with any thread count; avoids oversubscribing the cores
        human = dataclasses.replace(run.eval.human, threads=human_threads)
        run = dataclasses.replace(run, eval=dataclasses.replace(run.eval, human=human))
    dataset = cell_dataset(config, out, env, method, seed)
    t_data = time.time()
    decoder_path = pipeline.train_decoder(run, method, dataset_path(out, env, method, seed),
                                          cell_dir(out, env, method, seed) / "decoder.pt")
    t_train = time.time()
    by_human = {}
    for name, human in humans(run).items():
        ecfg = dataclasses.replace(run.eval, human=human)
        r = pipeline.evaluate_decoder(env, decoder_path, ecfg, label=f"{env}/{method}/seed{seed} {name}",
                                      progress=False)
        by_human[name] = {**{k: r[k] for k in ("final_error", "closest_error", "episodes")},
                          **{f"mean_{k}": r[f"mean_{k}"] for k in EFFORT}, "eval_config": to_dict(ecfg)}
    primary = primary_human(run)
    res = by_human[primary]
    result = {
        "env": env,
        "method": method,
        "label": METHODS[method].label,
        "seed": seed,
        "preset": config.preset,
        "unit": registry.TASKS[env].unit,
        "n_pairs": len(dataset),
        "dataset_source": dataset.source,
        "train_loss": latent.Decoder.load(decoder_path).meta.get("train_loss"),
        "metric": "final_error: |goal - final state|; closest_error: |goal - closest state| (paper's metric)",
        "final_error": res["final_error"],
        "closest_error": res["closest_error"],
        "episodes": [{k: e[k] for k in ("placement", "start", "goal", "final_error", "closest_error")}
                     for e in res["episodes"]],
        "eval_config": res["eval_config"],
        "human": primary,
        "humans": {name: {k: v for k, v in h.items() if k != "episodes"} for name, h in by_human.items()},
        "seconds": {"dataset": round(t_data - start, 1), "train": round(t_train - t_data, 1),
                    "eval": round(time.time() - t_train, 1), "total": round(time.time() - start, 1)},
    }
    write_json_atomic(output(Task("cell", env, method, seed), out), result)
    return result
