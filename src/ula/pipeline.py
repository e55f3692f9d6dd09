"""The stages of the method, and ``run`` that chains them over one run directory.

The stage functions take explicit paths (``collect_dataset``, ``train_decoder``, ``evaluate_decoder``; pre-training
is :class:`ula.pretrain.Pretrainer`), so ``ula run`` and each cell of ``ula reproduce`` call the same code; the
run-directory wrappers (``pretrain``, ``rollout``, ``train``) place their outputs as below. Seeds: :mod:`ula.seeds`.

Run directory::

    DIR/config.json                    the resolved run config
    DIR/pretrain/                      SAC checkpoints, snapshots, TensorBoard logs (see ula.pretrain)
    DIR/datasets/{ours,random}.h5      rollouts (see ula.data), with coverage_{ours,random}.json
    DIR/decoders/{ours,random}.pt      decoder artifacts (see ula.latent)
    DIR/decoders/candidates/           with decoder selection: every candidate, and
    DIR/decoders/selection_*.json      their selection scores and the choice
    DIR/ablation.log                   output of the random-policy ablation (runs beside pre-training)
    DIR/results.json                   evaluation of every method, stage timings

Every stage skips work whose output already exists and was made with the same settings from the same inputs
(each output's ``.made.json`` stamp, :mod:`ula.provenance`), so an interrupted ``run`` resumes where it stopped
and a rerun with other settings makes again what they change.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import multiprocessing
import shutil
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ula import data, decoders, envs, latent, person, provenance, seeds, usability
from ula.checkpoint import Checkpoint
from ula.config import RunConfig, to_dict
from ula.data import RolloutConfig
from ula.envs import registry
from ula.errors import ArtifactError
from ula.evaluate import EvalConfig, evaluate
from ula.files import atomic_path, write_json_atomic
from ula.pretrain import Pretrainer
from ula.processes import available_cores, worker_init

METHODS = ("ours", "random")


def _log(msg: str) -> None:
    print(f"[ula] {msg}", flush=True)


def _reusable(path: Path, made_with: dict[str, Any], inputs: list[Path], force: bool) -> bool:
    """Whether the stage output ``path`` may be kept: not forced, and made with these settings from these inputs
    (:mod:`ula.provenance`); an existing output that may not is announced as made again."""
    if force:
        return False
    stale = provenance.staleness(path, made_with, inputs)
    if stale and path.exists():
        _log(f"{path} is made again: {'; '.join(stale)}")
    return not stale


def pretrain(config: RunConfig, out: Path) -> Path:
    """Stage 1: SAC on the intrinsic reward (resumes from the latest checkpoint)."""
    final = Pretrainer(config.pretrain, out / "pretrain").run()
    _log(f"policy: {final}")
    return final


def snapshot_files(out: Path, n: int) -> list[Path]:
    """The last ``n`` pre-training snapshots, oldest first."""
    snaps = sorted((out / "pretrain" / "snapshots").glob("policy_*.pt"))
    if not snaps:
        raise ArtifactError(f"no pre-training snapshots in {out / 'pretrain'}; run `ula pretrain` first")
    return snaps[-n:]


def coverage_edges(env_name: str) -> np.ndarray:
    """Histogram bins of the error variable: the task's own (5 cm over the drawer's travel)."""
    return np.array(registry.task(env_name).coverage_edges)


def collect_dataset(env_name: str, method: str, cfg: RolloutConfig, path: Path, snapshots: Sequence[Path] = (),
                    force: bool = False) -> data.Dataset:
    """The dataset of ``method`` at ``path``: rollouts of the pre-training ``snapshots``, or of the uniform random
    policy for method 'random'.

    An existing dataset is reused only if it was made with these settings from the same snapshots
    (:mod:`ula.provenance`); otherwise it is collected again.
    """
    files = list(snapshots)
    made_with = {"env": env_name, "method": method, "rollout": to_dict(cfg)}
    if _reusable(path, made_with, files, force):
        return data.Dataset.load(path)
    if method == "random":
        env = envs.make(env_name)
        policies = [data.random_policy(env, np.random.default_rng(cfg.seed))]
        env.close()
        source = {"policy": "uniform-random", "method": method, "seed": cfg.seed}
    else:
        if not files:
            raise ArtifactError(f"the dataset of '{method}' needs pre-training snapshots")
        policies = data.snapshot_policies(files, cfg.deterministic, cfg.seed)
        source = {"policy": "sac-snapshots", "method": method, "files": [f.name for f in files], "seed": cfg.seed,
                  "deterministic": cfg.deterministic}
    dataset = data.collect(env_name, policies, cfg.n_pairs, seed=seeds.rollout_episodes(cfg.seed), source=source)
    dataset.save(path)
    provenance.stamp(path, made_with, files)
    return dataset


def rollout(config: RunConfig, out: Path, method: str = "ours", force: bool = False) -> data.Dataset:
    """The run's dataset of ``method`` ('ours': pre-training snapshots, 'random': uniform random policy), with its
    coverage (:func:`collect_dataset`)."""
    cfg = config.rollout
    files = snapshot_files(out, cfg.n_snapshots) if method != "random" else []
    path = out / "datasets" / f"{method}.h5"
    dataset = collect_dataset(config.pretrain.env, method, cfg, path, files, force=force)
    cov = data.coverage(dataset, coverage_edges(config.pretrain.env))
    write_json_atomic(out / "datasets" / f"coverage_{method}.json", cov)
    _log(f"dataset {path} ({method}):\n{data.format_coverage(cov)}")
    return dataset


def train(config: RunConfig, out: Path, method: str = "ours", force: bool = False) -> Path:
    """Stage 2 of a run: the decoder of ``method`` from its dataset (:func:`train_decoder`)."""
    return train_decoder(config, method, out / "datasets" / f"{method}.h5", out / "decoders" / f"{method}.pt",
                         force=force)


def train_decoder(config: RunConfig, method: str, dataset_file: Path, path: Path, force: bool = False) -> Path:
    """The autoencoder on the dataset ``dataset_file`` of ``method``; returns the decoder file ``path``.

    With ``select.candidates`` > 1, one autoencoder per candidate seed is trained (kept in ``candidates/`` beside
    ``path``), each is driven by the simulated human on the selection placements, and the one with the lowest
    mean final error becomes the decoder; ``selection_<name>.json`` beside ``path`` records the scores. An
    existing decoder is reused only if it was made with these settings from the same dataset
    (:mod:`ula.provenance`).
    """
    sel = config.select
    record_path = path.with_name(f"selection_{path.stem}.json")
    if sel.candidates == 1:
        record_path.unlink(missing_ok=True)  # no stale record of an earlier selection
        return _train_one(config, method, config.latent.seed, dataset_file, path, force=force)
    made_with = {"env": config.pretrain.env, "method": method, "latent": to_dict(config.latent),
                 "select": to_dict(sel), "human": to_dict(config.eval.human)}
    if _reusable(path, made_with, [dataset_file], force):
        return path
    ecfg = dataclasses.replace(config.eval, n_placements=sel.n_placements, placement_seed=sel.placement_seed)
    scores, candidate_seeds = [], []
    show = registry.task(config.pretrain.env).show
    for i in range(sel.candidates):
        seed = seeds.candidate(config.latent.seed, i)
        candidate = _train_one(config, method, seed, dataset_file, path.parent / "candidates" / f"{path.stem}_{i}.pt",
                               force=force)
        result = evaluate_decoder(config.pretrain.env, candidate, ecfg, label=f"select {method} {i}")
        scores.append(result["mean_final_error"])
        candidate_seeds.append(seed)
        _log(f"candidate {i} (seed {seed}): selection final error {show(scores[-1])}")
    best = int(np.argmin(scores))
    record = {"chosen": best, "seeds": candidate_seeds, "mean_final_error": scores, "config": to_dict(sel)}
    write_json_atomic(record_path, record)
    with atomic_path(path) as tmp:  # an interrupted copy never leaves a partial decoder behind
        shutil.copyfile(path.parent / "candidates" / f"{path.stem}_{best}.pt", tmp)
    provenance.stamp(path, made_with, [dataset_file])
    _log(f"decoder {path}: candidate {best} of {sel.candidates}")
    return path


def _train_one(config: RunConfig, method: str, seed: int, dataset_file: Path, path: Path, force: bool = False
               ) -> Path:
    """One autoencoder on ``dataset_file`` with latent seed ``seed``, saved to ``path`` (reused if made with these
    settings from the same dataset)."""
    made_with = {"env": config.pretrain.env, "method": method,
                 "latent": to_dict(dataclasses.replace(config.latent, seed=seed))}
    if _reusable(path, made_with, [dataset_file], force):
        return path
    dataset = data.Dataset.load(dataset_file)
    want = envs.env_id(config.pretrain.env)
    if dataset.env_id != want:
        raise ArtifactError(f"dataset file {dataset_file} is for '{dataset.env_id}', not '{want}'; collect this task's "
                            "with `ula rollout`, or name its task")
    task = registry.task(config.pretrain.env)
    cfg = dataclasses.replace(config.latent, latent_dim=task.latent_dim, seed=seed)
    decoder, stats = latent.train(dataset, cfg, task.qd_limit)
    decoder.save(path)
    provenance.stamp(path, made_with, [dataset_file])
    _log(f"decoder {path}: reconstruction loss {stats['train_loss']:.4f} (normalised units), "
         f"{stats['seconds']:.1f} s")
    return path


def error_summary(env_name: str, result: dict[str, Any]) -> str:
    """An evaluation's mean final error +- its spread and mean closest error, in the task's unit, for people."""
    show = registry.task(env_name).show
    return (f"final error {show(result['mean_final_error'])} +- {show(result['std_final_error'])}, "
            f"closest {show(result['mean_closest_error'])}")


def evaluate_decoder(env_name: str, decoder_path: Path, config: EvalConfig, label: str = "eval", workers: int = 1,
                     progress: bool = True) -> dict[str, Any]:
    """Evaluate one decoder file with the simulated human (on ``workers`` processes)."""
    decoder = decoders.load(decoder_path, env_id=envs.env_id(env_name))
    return evaluate(env_name, decoder, config, label=label, workers=workers, progress=progress)


def _timed(timings: dict[str, float], name: str, fn, *args, **kwargs):
    start = time.time()
    value = fn(*args, **kwargs)
    timings[name] = round(time.time() - start, 1)
    _log(f"{name}: {timings[name]} s")
    return value


def _method_stages(config: RunConfig, out: Path, method: str, timings: dict[str, float]) -> None:
    """Rollout and training of one method (pre-training done where the method needs it)."""
    _timed(timings, f"rollout_{method}", rollout, config, out, method)
    _timed(timings, f"train_{method}", train, config, out, method)


def _ablation(config: RunConfig, out: Path) -> tuple[dict[str, Any], dict[str, float]]:
    """The random-policy ablation's stages, logged to ``DIR/ablation.log`` (run in a worker process).

    Its simulated human looks ahead on one thread, leaving the other core to pre-training (the choices do not
    depend on the number of threads).
    """
    human = dataclasses.replace(config.eval.human, threads=1)
    config = dataclasses.replace(config, eval=dataclasses.replace(config.eval, human=human))
    timings: dict[str, float] = {}
    with open(out / "ablation.log", "w") as log, contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
        _method_stages(config, out, "random", timings)
        result = _timed(timings, "eval_random", evaluate_decoder, config.pretrain.env, out / "decoders" / "random.pt",
                        config.eval, label="eval random")
    return result, timings


def run(config: RunConfig, out: Path, preset: str = "default", smoke_test: bool = False) -> dict[str, Any]:
    """Pre-train, roll out, train and evaluate 'ours' and the random-policy ablation; writes results.json.

    The ablation needs no pre-training, so it runs in a second process beside it (pre-training keeps one core
    busy with one torch thread); ours is then evaluated on every core, beside the ablation's evaluation if that is
    still running. Then both decoders are held as a person holds the stick, with no search (:mod:`ula.usability`:
    consistency, scaling, reversibility; ``results["usability"]``), and driven by the person-like user
    (:mod:`ula.person`: practice, then no simulator; ``results["person"]``) on the evaluation's episodes: what
    a person gets, beside the planner's numbers. ``timings_s["total"]`` is the wall time of the whole run. A ``smoke_test`` run (the ``quick``
    preset) says in its results and its last line that its errors mean nothing.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    Checkpoint(out / "pretrain", config.pretrain).check()  # a checkpoint it may not resume: refused, nothing written
    write_json_atomic(out / "config.json", to_dict(config))
    env_name = config.pretrain.env
    timings: dict[str, float] = {}
    start = time.time()
    cpu = provenance.CpuShare()
    pool = multiprocessing.get_context("spawn").Pool(1, initializer=worker_init)
    try:
        ablation = pool.apply_async(_ablation, (config, out))
        _log(f"random-policy ablation: beside pre-training, log {out / 'ablation.log'}")
        _timed(timings, "pretrain", pretrain, config, out)
        _method_stages(config, out, "ours", timings)
        # Ours goes on every core even if the ablation's evaluation is still running (Pushing's 2-D human makes
        # that the longest stage of a run): no core waits while either has episodes left.
        ours = _timed(timings, "eval_ours", evaluate_decoder, env_name, out / "decoders" / "ours.pt", config.eval,
                      label="eval ours", workers=available_cores())
        random_result, ablation_timings = ablation.get()
        pool.close()  # the worker exits on its own and cleans up after itself
        methods = {"ours": ours, "random": random_result}
    except BaseException:
        pool.terminate()  # an error or Ctrl-C in this process stops the ablation too; its outputs are atomic
        raise
    finally:
        pool.join()
    timings.update(ablation_timings)
    ucfg = dataclasses.replace(config.usability, workers=available_cores())
    files = {m: decoders.load(out / "decoders" / f"{m}.pt", env_id=envs.env_id(env_name)) for m in METHODS}
    held = {m: _timed(timings, f"usability_{m}", usability.measure, env_name, files[m], ucfg) for m in METHODS}
    by_person = {m: _timed(timings, f"person_{m}", person.evaluate, env_name, files[m], config.eval, config.person)
                 for m in METHODS}
    timings["total"] = round(time.time() - start, 1)
    coverages = {m: json.loads((out / "datasets" / f"coverage_{m}.json").read_text()) for m in METHODS}
    results = {
        "env": envs.env_id(env_name),
        "preset": preset,
        "seed": config.pretrain.seed,
        "metric": "final_error: |goal - final object state|; closest_error: |goal - closest object state| (m)",
        "methods": methods,
        "coverage": coverages,
        "usability": {m: {k: v for k, v in u.to_dict().items() if k != "records"} for m, u in held.items()},
        "person": by_person,
        "selection": {m: json.loads(p.read_text()) for m in METHODS
                      if (p := out / "decoders" / f"selection_{m}.json").exists()},
        "timings_s": timings,
        "machine": provenance.machine(),
        "cpu_s": cpu.read(),
    }
    if smoke_test:
        results["note"] = (f"preset '{preset}' is a smoke test: every stage ran, nothing was learned, and these errors "
                           "say nothing about the method (its results come from the default preset)")
    write_json_atomic(out / "results.json", results)
    for method in METHODS:
        _log(f"{method:>7}: {error_summary(config.pretrain.env, methods[method])} (n={methods[method]['n']}); held "
             f"input, no search: consistent {held[method].consistent:.0%}, scales {held[method].scaling:.0%} of "
             f"{held[method].n_resets} resets; person-like user: "
             f"{registry.task(env_name).show(by_person[method]['mean_final_error'])}")
    if smoke_test:
        _log(results["note"])
    _log(f"results: {out / 'results.json'} (total {timings['total']} s)")
    return results
