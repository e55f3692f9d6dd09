"""Evaluation of a decoder with the simulated human on placements it never saw.

:func:`evaluate` drives one human, :func:`evaluate_humans` several on the same decoder in one pass (the greedy and
the two-stroke human of the reproduction): each gets exactly the episodes a run of its own would give. By default
both take the simulated human's exact shortcuts (:mod:`ula.human`) and run the episodes of one placement and start
state -- every goal, every human -- on one worker with one :class:`ula.human.LookaheadCache`, so that look-aheads
made from the same state are made once; ``shortcuts=False`` is the reference path, one episode at a time.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
from collections.abc import Sequence
from dataclasses import field
from typing import Annotated, Any

import numpy as np
import torch
from pydantic import Field
from tqdm import tqdm

from ula import envs, seeds
from ula.envs import registry
from ula.errors import ConfigError
from ula.human import HumanConfig, LookaheadCache, SimulatedHuman, run_episode
from ula.latent import DecoderFile
from ula.processes import worker_init
from ula.settings import MAX_PLACEMENTS, Positive, Seed, at_most, settings

EFFORT = ("input_changes", "searches", "detours")
"""What the simulated human spent per episode (:func:`ula.human.run_episode`): input changes a person would
make, and two-stroke searches made and plans followed, which a person could not."""


@settings
class EvalConfig:
    """Which episodes the simulated human drives."""

    n_placements: at_most(MAX_PLACEMENTS) = 10
    """Object placements drawn from p(M) with ``placement_seed``."""
    placement_seed: Seed = seeds.EVAL_PLACEMENTS
    """Seed of the placements (pre-training, rollouts and selection use seeds below it, :mod:`ula.seeds`)."""
    human: HumanConfig = field(default_factory=HumanConfig)
    """Simulated-human settings."""


@settings
class SelectConfig:
    """Model selection: train several autoencoders (seeds) and keep the one the simulated human drives best.

    The candidates are scored with the evaluation's human, start states and goals on placements of their own,
    drawn below ``seeds.EVAL_PLACEMENTS``, so the evaluation placements stay unseen.
    """

    candidates: Positive = 1
    """Autoencoders per dataset; candidate i trains with seed ``seeds.candidate(latent.seed, i)``
    (1: no selection)."""
    n_placements: at_most(MAX_PLACEMENTS) = 3
    """Placements the candidates are scored on."""
    placement_seed: Annotated[int, Field(ge=0, lt=seeds.EVAL_PLACEMENTS)] = seeds.SELECT_PLACEMENTS
    """Seed of those placements (below ``seeds.EVAL_PLACEMENTS``, where the evaluation placements start)."""


def placements(env_name: str, n: int, seed: int) -> list[dict[str, float]]:
    """``n`` placements of ``env_name`` drawn from p(M) with ``seed``."""
    env = envs.make(env_name)
    rng = np.random.default_rng(seed)
    out = [env.unwrapped.sample_placement(rng) for _ in range(n)]
    env.close()
    return out


def _cases(env_name: str, config: EvalConfig) -> list[tuple[dict[str, float], dict[str, Any], np.ndarray]]:
    """Every (placement, start, goal) of the evaluation, in episode order."""
    task = registry.task(env_name)  # goals and starts are the task's facts: no second env to read them
    return [(p, dict(s), np.array(g)) for p in placements(env_name, config.n_placements, config.placement_seed)
            for s in task.starts for g in task.goals]


def _groups(cases: list[tuple[Any, ...]]) -> list[list[int]]:
    """The episode indices of ``cases`` in runs of one placement and start state (their goals), in order."""
    groups: list[list[int]] = []
    for i, (placement, start, _) in enumerate(cases):
        if groups and cases[groups[-1][0]][:2] == (placement, start):
            groups[-1].append(i)
        else:
            groups.append([i])
    return groups


def _episode(env: Any, human: SimulatedHuman, case: tuple[Any, ...], seed: int) -> dict[str, Any]:
    """One evaluation episode (``case``: placement, start, goal) and its record."""
    placement, start, goal = case
    options = {**start, "placement": placement, "q": envs.robot.HOME_Q}
    result = run_episode(env, human, goal, options, seed=seed)
    return {
        "placement": placement,
        "start": {k: float(v) for k, v in start.items()},
        "goal": [float(x) for x in goal],
        "final_error": result["final_error"],
        "closest_error": result["closest_error"],
        "final_state": result["trajectory"][-1],
        "off_table": result["off_table"],
        **{k: result[k] for k in EFFORT},
    }


class _Driver:
    """The simulated human in one environment, driving the evaluation's episodes by index (the reference path)."""

    def __init__(self, env_name: str, decoder: DecoderFile, config: EvalConfig, cases: list[tuple[Any, ...]]) -> None:
        self.env = envs.make(env_name)
        self.human = SimulatedHuman(self.env.unwrapped, decoder, config.human, shortcuts=False)
        self.cases = cases
        self.seed = config.placement_seed

    def episode(self, i: int) -> dict[str, Any]:
        return _episode(self.env, self.human, self.cases[i], self.seed + i)

    def close(self) -> None:
        self.human.close()
        self.env.close()


class _GroupDriver:
    """Simulated humans on one decoder in one environment, driving the evaluation's episodes a group (one placement
    and start, every goal) at a time, with one look-ahead cache for the group."""

    def __init__(self, env_name: str, decoder: DecoderFile, config: EvalConfig, humans: Sequence[HumanConfig],
                 cases: list[tuple[Any, ...]]) -> None:
        self.env = envs.make(env_name)
        base = self.env.unwrapped
        self.cache = LookaheadCache(base, decoder)
        self.humans = [SimulatedHuman(base, decoder, h, cache=self.cache) for h in humans]
        self.cases = cases
        self.groups = _groups(cases)
        self.seed = config.placement_seed

    def group(self, g: int) -> list[list[dict[str, Any]]]:
        """The episodes of group ``g``, per human. The cache starts empty, so a group's episodes do not depend on
        which groups ran before (nor could they: it keeps exact results only)."""
        self.cache.clear()
        try:
            return [[_episode(self.env, human, self.cases[i], self.seed + i) for i in self.groups[g]]
                    for human in self.humans]
        finally:
            self.cache.clear()

    def close(self) -> None:
        for human in self.humans:
            human.close()
        self.env.close()


_worker: _Driver | None = None


def _start_worker(env_name: str, decoder: DecoderFile, config: EvalConfig, cases: list[tuple[Any, ...]]) -> None:
    global _worker
    worker_init()
    _worker = _Driver(env_name, decoder, config, cases)


def _worker_episode(i: int) -> dict[str, Any]:
    assert _worker is not None
    return _worker.episode(i)


_group_worker: _GroupDriver | None = None


def _start_group_worker(env_name: str, decoder: DecoderFile, config: EvalConfig, humans: Sequence[HumanConfig],
                        cases: list[tuple[Any, ...]]) -> None:
    global _group_worker
    worker_init()
    _group_worker = _GroupDriver(env_name, decoder, config, humans, cases)


def _worker_group(g: int) -> list[list[dict[str, Any]]]:
    assert _group_worker is not None
    return _group_worker.group(g)


def _summary(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """An evaluation's result from its episode records (:func:`evaluate`'s Returns)."""
    final = np.array([e["final_error"] for e in episodes])
    closest = np.array([e["closest_error"] for e in episodes])
    return {
        "final_error": final.tolist(),
        "closest_error": closest.tolist(),
        "mean_final_error": float(final.mean()),
        "std_final_error": float(final.std(ddof=1)) if len(final) > 1 else 0.0,
        "mean_closest_error": float(closest.mean()),
        "std_closest_error": float(closest.std(ddof=1)) if len(closest) > 1 else 0.0,
        **{f"mean_{k}": float(np.mean([e[k] for e in episodes])) for k in EFFORT},
        "episodes_off_table": sum(e["off_table"] > 0 for e in episodes),
        "n": len(episodes),
        "episodes": episodes,
    }


def evaluate(env_name: str, decoder: DecoderFile, config: EvalConfig, progress: bool = True,
             label: str = "eval", workers: int = 1, shortcuts: bool = True) -> dict[str, Any]:
    """Run the simulated human for every placement x start state x goal.

    With ``workers`` > 1 the episodes are shared out among that many processes, each looking ahead on one
    thread; every episode is the same as with one worker (episodes are independent and seeded by index).
    ``shortcuts`` (default) runs :func:`evaluate_humans` with this one human, whose exact shortcuts give the same
    result, bit for bit; False runs the reference path, each episode on its own with every look-ahead simulated.

    Returns:
        dict with per-episode records, the mean / std of the final and the closest state error, the mean
        effort per episode (``mean_<effort>`` for each of :data:`EFFORT`), and how many episodes ended with an
        object off the table.
    """
    if shortcuts:
        return evaluate_humans(env_name, decoder, config, [config.human], progress=progress, label=label,
                               workers=workers)[0]
    cases = _cases(env_name, config)
    n = len(cases)
    bar = tqdm(total=n, desc=label, disable=not progress, mininterval=1.0)
    if workers > 1 and n > 1:
        single = dataclasses.replace(config, human=dataclasses.replace(config.human, threads=1))
        with multiprocessing.get_context("spawn").Pool(
                min(workers, n), initializer=_start_worker, initargs=(env_name, decoder, single, cases)) as pool:
            episodes = []
            for episode in pool.imap(_worker_episode, range(n)):  # in episode order, handed out one at a time
                episodes.append(episode)
                bar.update()
    else:
        # One torch thread, as in the workers: the decoder's small batches gain nothing from more, and on a busy
        # machine extra threads stall every call (the look-ahead decodes thousands of batches per episode).
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        driver = _Driver(env_name, decoder, config, cases)
        try:
            episodes = []
            for i in range(n):
                episodes.append(driver.episode(i))
                bar.update()
        finally:
            driver.close()
            torch.set_num_threads(threads)
    bar.close()
    return _summary(episodes)


def evaluate_humans(env_name: str, decoder: DecoderFile, config: EvalConfig, humans: Sequence[HumanConfig],
                    progress: bool = True, label: str = "eval", workers: int = 1, shortcuts: bool = True
                    ) -> list[dict[str, Any]]:
    """:func:`evaluate` of one decoder with each of ``humans`` (``config.human`` is not used), in one pass.

    The episodes of one placement and start state run together, for every goal and every human, on one worker
    with one :class:`ula.human.LookaheadCache`: the greedy and the two-stroke human choose alike up to the first
    two-stroke plan, and goals alike until their choices part, so the look-aheads of those shared stretches are
    simulated once and the rest of each episode forks off exactly where it would have. With ``workers`` > 1 those
    groups are shared out among that many processes (one look-ahead thread each). ``shortcuts=False`` runs
    :func:`evaluate`'s reference path once per human.

    Returns:
        one :func:`evaluate` result per human, in order, each equal to what ``evaluate`` gives for that human.
    """
    humans = list(humans)
    if not humans:
        raise ConfigError("evaluate_humans needs at least one human config")
    if not shortcuts:
        return [evaluate(env_name, decoder, dataclasses.replace(config, human=h), progress=progress, label=label,
                         workers=workers, shortcuts=False) for h in humans]
    cases = _cases(env_name, config)
    groups = _groups(cases)
    bar = tqdm(total=len(cases) * len(humans), desc=label, disable=not progress, mininterval=1.0)
    by_group: list[list[list[dict[str, Any]]]] = []
    if workers > 1 and len(groups) > 1:
        single = [dataclasses.replace(h, threads=1) for h in humans]
        with multiprocessing.get_context("spawn").Pool(
                min(workers, len(groups)), initializer=_start_group_worker,
                initargs=(env_name, decoder, config, single, cases)) as pool:
            for g, done in enumerate(pool.imap(_worker_group, range(len(groups)))):  # in order, one at a time
                by_group.append(done)
                bar.update(len(groups[g]) * len(humans))
    else:
        # One torch thread, as in the workers (see evaluate).
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        driver = _GroupDriver(env_name, decoder, config, humans, cases)
        try:
            for g in range(len(groups)):
                by_group.append(driver.group(g))
                bar.update(len(groups[g]) * len(humans))
        finally:
            driver.close()
            torch.set_num_threads(threads)
    bar.close()
    return [_summary([e for done in by_group for e in done[k]]) for k in range(len(humans))]
