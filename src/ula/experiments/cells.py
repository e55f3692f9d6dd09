"""The grid of the paper's comparison, the work of each task in it, and when a task is done.

A *cell* is (environment, method, seed) -> dataset -> decoder -> evaluation -> ``result.json``, made by the stage
functions of :mod:`ula.pipeline` (the same as ``ula run``'s) with the cell's paths and seeds. Upstream artifacts
that several cells share are tasks of their own, made once: pre-training per (env, seed) for Ours and, on
Reaching, for Ours + Teleop (replay buffer seeded with the Teleop demonstrations), and each demonstration dataset.
An (environment, seed) *unit* is every task of that env and seed; units share nothing, so they can be computed in
different sessions or on different machines and merged by copying their files.

Layout under the output directory::

    reproduce.json                                   a record of what was asked last, and on which machine
    shared/<env>/seed<s>/unit.json                   a record of the unit: machine, wall time, CPU seconds
    shared/<env>/seed<s>/ours/pretrain/              SAC on the intrinsic reward (see ula.pretrain)
    shared/<env>/seed<s>/ours_teleop/pretrain/       the same, replay buffer seeded with Teleop demos
    shared/<env>/seed<s>/<ours|ours_teleop>/pretrain_done.json   pre-training's output: its snapshots' hashes
    shared/<env>/seed<s>/demos/<method>.h5           Kinesthetic / Teleop demonstrations (ula.demos)
    cells/<env>/<method>/seed<s>/dataset.h5          the cell's dataset (policy rollouts; demos stay in shared/)
    cells/<env>/<method>/seed<s>/decoder.pt          the cell's decoder (ula.latent)
    cells/<env>/<method>/seed<s>/result.json         per-episode final and closest errors

**When a task is done** (one rule, :func:`staleness`): its output (:func:`output`) exists and carries a provenance
stamp (``<output>.made.json``, :mod:`ula.provenance`, as ``ula run``'s stages do) that holds the output's own
SHA-256, the settings that determine it (:func:`settings`) and the SHA-256 of every file it was made from
(:func:`inputs`); the output's bytes, the settings and the inputs must all still match. A cell's dataset is the
one input that may be gone (deleted to save space, or never copied: only small files are committed): then the
hash its stamp recorded stands in for it, and the cell stays done. That trust never reaches a computation: a
task that is not done reads only files that exist, each checked by its own stamp, and a gone dataset is made
again before anything reads it.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ula import data, decoders, envs, latent, person, pipeline, provenance, seeds
from ula.config import RunConfig, load_preset, to_dict
from ula.envs import registry
from ula.errors import ConfigError
from ula.evaluate import EFFORT, evaluate_humans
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
    """The file a task makes last (atomically), and whose stamp says whether the task is done (:func:`staleness`)."""
    if task.kind == "pretrain":
        return seed_dir(out, task.env, task.seed) / task.name / "pretrain_done.json"
    if task.kind == "demos":
        return seed_dir(out, task.env, task.seed) / "demos" / f"{task.name}.h5"
    return cell_dir(out, task.env, task.name, task.seed) / "result.json"


# ----- when a task is done -----------------------------------------------------------------------------------

PRETRAIN_UNSTAMPED = ("progress", "torch_threads")
"""Pre-training settings that do not touch what is learned (as :data:`ula.checkpoint.RESUMABLE_CHANGES` says), so
not part of its stamp."""


def settings(task: Task, config: ReproduceConfig, out: Path) -> dict[str, Any]:
    """The settings that determine a task's output, as its stamp holds them.

    Demonstrations: their kind, σ, where the noise enters, |D| and seed. Pre-training: its resolved
    ``PretrainConfig`` (the seed dataset as a path inside the output directory, so a moved or merged directory
    keeps its stamps). A cell: its method, seed, autoencoder, selection and evaluation settings (the simulated
    human's thread count aside: it changes no result) and whatever makes its dataset: the demonstrations'
    settings, or the rollout settings (and, for Ours and Ours + Teleop, the pre-training's). The dataset's
    settings are in the cell's own stamp so that a cell whose dataset is gone is still judged by them.
    """
    if task.kind == "demos":
        m = METHODS[task.name]
        return {"task": "demos", "env": task.env, "kind": m.demo_kind, "sigma": m.sigma, "noise": config.demo_noise,
                "pairs": config.n_pairs(task.name), "seed": seeds.reproduce_demos(task.seed)}
    if task.kind == "pretrain":
        pre = to_dict(pretrain_config(task, config, out).pretrain)
        for key in PRETRAIN_UNSTAMPED:
            pre.pop(key, None)
        if pre.get("seed_dataset") is not None:
            pre["seed_dataset"] = str(output(Task("demos", task.env, SEED_DEMOS, task.seed), Path()))
        return {"task": "pretrain", "env": task.env, "method": task.name, "pretrain": pre}
    run = config.run_config(task.env, task.seed)
    evaluation = to_dict(run.eval)
    evaluation["human"].pop("threads", None)
    made = {"task": "cell", "env": task.env, "method": task.name, "seed": task.seed, "latent": to_dict(run.latent),
            "select": to_dict(run.select), "eval": evaluation, "person": to_dict(run.person)}
    m = METHODS[task.name]
    if m.source == "demos":
        made["demos"] = settings(Task("demos", task.env, task.name, task.seed), config, out)
    else:
        made["rollout"] = to_dict(dataclasses.replace(run.rollout, n_pairs=config.n_pairs(task.name)))
        if m.source == "policy":
            made["pretrain"] = settings(Task("pretrain", task.env, task.name, task.seed), config, out)["pretrain"]
    return made


def inputs(task: Task, config: ReproduceConfig, out: Path) -> tuple[list[Path], list[Path]]:
    """The files a task's output is made from, as (those that must exist, those that may be gone).

    A cell's result is made from its decoder (small: always kept) and its dataset (large: may be gone, see
    :func:`staleness`); Ours + Teleop's pre-training from the Teleop demonstrations it seeds its buffer with.
    """
    if task.kind == "cell":
        return ([cell_dir(out, task.env, task.name, task.seed) / "decoder.pt"],
                [dataset_path(out, task.env, task.name, task.seed)])
    if task.kind == "pretrain" and task.name == "ours_teleop":
        return [output(Task("demos", task.env, SEED_DEMOS, task.seed), out)], []
    return [], []


def judge(path: Path, made_with: dict[str, Any], required: Sequence[Path] = (),
          may_be_gone: Sequence[Path] = ()) -> list[str]:
    """Why output ``path`` is not done: :func:`ula.provenance.staleness` with inputs ``required`` and
    ``may_be_gone`` (one of which that no longer exists counts as the file its stamp recorded: it is not read,
    the output is judged, nothing is made from the input). A missing required input makes the output not done."""
    if not Path(path).exists():
        return ["not made yet"]
    lost = [Path(p).name for p in required if not Path(p).exists()]
    if lost:
        return [f"its input {', '.join(lost)} is gone"]
    return provenance.staleness(path, made_with, required, may_be_gone)


def _snapshots_changed(done_file: Path) -> list[str]:
    """Why the snapshots a finished pre-training recorded are not there as recorded (its dependents read them)."""
    try:
        recorded = dict(json.loads(done_file.read_text())["snapshots"])
    except (OSError, ValueError, KeyError, TypeError):
        return ["its record holds no snapshot hashes"]
    folder = done_file.parent / "pretrain" / "snapshots"
    gone = [n for n in recorded if not (folder / n).exists()]
    if gone or not recorded:
        return [f"its snapshots are gone ({len(gone)} of {len(recorded)})"]
    changed = [n for n, h in recorded.items() if provenance.digest(folder / n) != h]
    return [f"its snapshots changed ({', '.join(changed)})"] if changed else []


def staleness(task: Task, config: ReproduceConfig, out: Path) -> list[str]:
    """Why ``task`` is not done (empty: done), by the one rule of the module's docstring; a pre-training is done
    only while the snapshots its record names are there unchanged, as the cells that are not done read them."""
    path = output(task, out)
    reasons = judge(path, settings(task, config, out), *inputs(task, config, out))
    if not reasons and task.kind == "pretrain":
        reasons = _snapshots_changed(path)
    return reasons


def is_done(task: Task, config: ReproduceConfig, out: Path) -> bool:
    """Whether ``task`` is done (:func:`staleness` is empty)."""
    return not staleness(task, config, out)


# ----- units -------------------------------------------------------------------------------------------------

CELL_RECORDS = ("result.json", "decoder.pt", "selection_decoder.json")
"""A cell's small files: what :func:`small_files` copies (with every stamp of the cell's folder)."""


def unit_name(env: str, seed: int) -> str:
    """Name of a unit's folder when collected (``<env>_s<seed>``)."""
    return f"{env}_s{seed}"


def parse_unit(text: str) -> tuple[str, int]:
    """``"ENV:SEED"`` -> (env, seed)."""
    env, sep, seed = text.strip().partition(":")
    if not sep or not env or not seed.strip().isdigit():
        raise ConfigError(f"--unit takes ENV:SEED (e.g. reaching:0), got '{text}'")
    return env.strip(), int(seed)


def all_units(config: ReproduceConfig) -> list[tuple[str, int]]:
    """Every (env, seed) unit of the grid."""
    return [(env, s) for env in config.envs for s in range(config.seeds)]


def check_units(config: ReproduceConfig, asked: Sequence[tuple[str, int]] | None) -> list[tuple[str, int]]:
    """The units asked for (None: every unit of the grid), each refused unless it is in the grid."""
    if asked is None:
        return all_units(config)
    for env, seed in asked:
        if env not in config.envs:
            raise ConfigError(f"unit {env}:{seed}: '{env}' is not an environment of this grid "
                              f"({', '.join(config.envs)}); add it with --envs")
        if seed >= config.seeds:
            raise ConfigError(f"unit {env}:{seed}: the grid has seeds 0..{config.seeds - 1}; raise --seeds")
    return list(dict.fromkeys(asked))


def unit_tasks(config: ReproduceConfig, env: str, seed: int) -> dict[str, Task]:
    """Every task of one unit, by key (a unit's tasks depend only on each other)."""
    return {k: t for k, t in tasks(config).items() if t.env == env and t.seed == seed}


def unit_record(out: Path, env: str, seed: int) -> Path:
    """Where a unit's ``unit.json`` (machine, wall time, CPU seconds) is."""
    return seed_dir(out, env, seed) / "unit.json"


def small_files(config: ReproduceConfig, out: Path, env: str, seed: int) -> list[Path]:
    """The unit's small files that exist, relative to ``out``: each cell's result, decoder (and selection record)
    and stamps, each pre-training's record and stamp, the demonstrations' stamps and ``unit.json``: what tells a
    done cell, without its datasets, snapshots or checkpoints."""
    out = Path(out)
    found = [unit_record(out, env, seed)]
    for task in unit_tasks(config, env, seed).values():
        if task.kind == "cell":
            folder = cell_dir(out, task.env, task.name, task.seed)
            found += [folder / n for n in CELL_RECORDS] + sorted(folder.glob("*.made.json"))
        else:  # a pre-training's record is small, demonstrations are not
            found += [output(task, out)] if task.kind == "pretrain" else []
            found.append(provenance.stamp_path(output(task, out)))
    return [p.relative_to(out) for p in dict.fromkeys(found) if p.is_file()]


# ----- the work of each task ---------------------------------------------------------------------------------


def execute(task: Task, config: ReproduceConfig, out: Path, human_threads: int | None = None) -> None:
    """Do one task (in a worker process); its output file appears only when it has finished, and its stamp right
    after (an output without a stamp is made again)."""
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
    done = output(task, out)
    policy = pipeline.pretrain(run, done.parent)
    snapshots = sorted((done.parent / "pretrain" / "snapshots").glob("policy_*.pt"))
    write_json_atomic(done, {"policy": str(Path("pretrain") / policy.name),
                             "snapshots": {p.name: provenance.digest(p) for p in snapshots},
                             "config": to_dict(run.pretrain), "seconds": round(time.time() - start, 1)})
    provenance.stamp(done, settings(task, config, out), inputs(task, config, out)[0])


def _demos(task: Task, config: ReproduceConfig, out: Path) -> None:
    from ula import demos  # scripted demonstrators

    m = METHODS[task.name]
    dataset = demos.collect_demos(task.env, m.demo_kind, config.n_pairs(task.name),
                                  seed=seeds.reproduce_demos(task.seed), sigma=m.sigma,
                                  noise_in_execution=config.demo_noise == "execution")
    # The demo file may be completed in more than one write: finish it aside, then rename it into place.
    with atomic_path(output(task, out)) as part:
        dataset.save(part)
    provenance.stamp(output(task, out), settings(task, config, out))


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
    """dataset -> decoder -> simulated-human evaluation -> ``result.json`` (the stages of :mod:`ula.pipeline`),
    stamped; returns the result. The result also records how much the dataset moves the error variables, so the
    report's datasets table needs no dataset file."""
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
    both = humans(run)  # in one pass: the greedy human's episodes fork off the two-stroke one's where they part
    decoder = decoders.load(decoder_path, env_id=envs.env_id(env))
    for (name, human), r in zip(both.items(), evaluate_humans(env, decoder, run.eval, list(both.values()),
                                                               label=f"{env}/{method}/seed{seed}", progress=False)):
        ecfg = dataclasses.replace(run.eval, human=human)
        by_human[name] = {**{k: r[k] for k in ("final_error", "closest_error", "episodes")},
                          **{f"mean_{k}": r[f"mean_{k}"] for k in EFFORT}, "eval_config": to_dict(ecfg)}
    r = person.evaluate(env, decoder, run.eval, run.person)  # the same episodes, driven with no simulator
    by_human["person"] = {**{k: r[k] for k in ("final_error", "closest_error", "episodes")},
                          **{f"mean_{k}": r[f"mean_{k}"] for k in EFFORT}, "person_config": to_dict(run.person)}
    primary = primary_human(run)
    res = by_human[primary]
    moving, reach = data.error_motion(dataset)
    result = {
        "env": env,
        "method": method,
        "label": METHODS[method].label,
        "seed": seed,
        "preset": config.preset,
        "unit": registry.TASKS[env].unit,
        "n_pairs": len(dataset),
        "dataset_source": dataset.source,
        "dataset_motion": {"moving": moving, "reach": reach},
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
    task = Task("cell", env, method, seed)
    write_json_atomic(output(task, out), result)
    provenance.stamp(output(task, out), settings(task, config, out), [p for group in inputs(task, config, out)
                                                                       for p in group])
    return result
