"""Evaluation of a decoder with the simulated human on placements it never saw."""

from __future__ import annotations

import dataclasses
import multiprocessing
from dataclasses import field
from typing import Annotated, Any

import numpy as np
import torch
from pydantic import Field
from tqdm import tqdm

from ula import envs, seeds
from ula.envs import registry
from ula.human import HumanConfig, SimulatedHuman, run_episode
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


class _Driver:
    """The simulated human in one environment, driving the evaluation's episodes by index."""

    def __init__(self, env_name: str, decoder: DecoderFile, config: EvalConfig, cases: list[tuple[Any, ...]]) -> None:
        self.env = envs.make(env_name)
        self.human = SimulatedHuman(self.env.unwrapped, decoder, config.human)
        self.cases = cases
        self.seed = config.placement_seed

    def episode(self, i: int) -> dict[str, Any]:
        placement, start, goal = self.cases[i]
        options = {**start, "placement": placement, "q": envs.robot.HOME_Q}
        result = run_episode(self.env, self.human, goal, options, seed=self.seed + i)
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

    def close(self) -> None:
        self.human.close()
        self.env.close()


_worker: _Driver | None = None


def _start_worker(env_name: str, decoder: DecoderFile, config: EvalConfig, cases: list[tuple[Any, ...]]) -> None:
    global _worker
    worker_init()
    _worker = _Driver(env_name, decoder, config, cases)


def _worker_episode(i: int) -> dict[str, Any]:
    assert _worker is not None
    return _worker.episode(i)


def evaluate(env_name: str, decoder: DecoderFile, config: EvalConfig, progress: bool = True,
             label: str = "eval", workers: int = 1) -> dict[str, Any]:
    """Run the simulated human for every placement x start state x goal.

    With ``workers`` > 1 the episodes are shared out among that many processes, each looking ahead on one
    thread; every episode is the same as with one worker (episodes are independent and seeded by index).

    Returns:
        dict with per-episode records, the mean / std of the final and the closest state error, the mean
        effort per episode (``mean_<effort>`` for each of :data:`EFFORT`), and how many episodes ended with an
        object off the table.
    """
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
