"""The seed plan: where every random stream of a run starts, given the run's seed s.

Every stage takes its seeds from these functions, so no two streams overlap and each stage's draws are the same
under ``ula run`` and ``ula reproduce``. Episode seeds are reset seeds of the environment (placement, start
state); the ranges keep pre-training, dataset rollouts, demonstrations and evaluation on different episodes.

=============================  ===========================================================================
stream                         seed
=============================  ===========================================================================
pre-training (SAC, its envs)   s (Stable-Baselines3 seeds env i of a vectorised run with s + i)
dataset rollout episodes       500,000 + 10,000 s + episode (:func:`rollout_episodes`)
snapshot policy's sampling     1,000 s + snapshot index (:func:`snapshot_sampling`; greedy rollouts draw none)
random policy (ablation)       s
autoencoder                    s; selection candidate i: s + 1,000 i (:func:`candidate`)
selection placements           ``select.placement_seed`` (900,000), below the evaluation's
evaluation placements          ``eval.placement_seed`` (1,000,000); ``ula reproduce`` gives seed s
                               placements of its own: 1,000,000 + 1,000 s (:func:`reproduce_placements`);
                               episode i resets with that + i
demonstrations                 ``ula reproduce``: 20 + s (:func:`reproduce_demos`); participants, scripts and
                               noise draw from it, episode i resets with 100,000 x that + i
                               (:func:`demo_episodes`: 2,000,000 and up, clear of the rest)
held-input usability resets    :data:`USABILITY_PLACEMENTS` (1,500,000); reset i seeds its env with that + i
person-like user's practice    :data:`PRACTICE_PLACEMENTS` (1,600,000); practice reset i: that + i
=============================  ===========================================================================

These are the offsets the committed results were made with; a plan spawned from ``numpy.random.SeedSequence``
would be equally good, but it would change every dataset and evaluation and so part them from the results and
the shipped decoders.
"""

from __future__ import annotations

EVAL_PLACEMENTS = 1_000_000
"""First evaluation placement seed; pre-training, rollouts and selection stay below it."""
SELECT_PLACEMENTS = 900_000
"""Placement seed of decoder selection."""
PRACTICE_PLACEMENTS = 1_600_000
"""Placement seed of the person-like user's practice resets (:mod:`ula.person`), beside the usability resets and
below the demonstrations'."""
USABILITY_PLACEMENTS = 1_500_000
"""Placement seed of the held-input usability resets (:mod:`ula.usability`): clear of pre-training, rollouts and
selection (below 1,000,000), of the evaluation's (1,000,000, and 1,000,000 + 1,000 s in ``ula reproduce``) and of
the demonstrations' reset seeds (2,000,000 and up)."""


def rollout_episodes(seed: int) -> int:
    """Reset seed of the first dataset rollout episode of run seed ``seed`` (10,000 episodes per seed)."""
    return 500_000 + 10_000 * seed


def snapshot_sampling(seed: int, index: int) -> int:
    """Seed of the action sampling of pre-training snapshot ``index`` in the rollouts of run seed ``seed``."""
    return seed * 1000 + index


def candidate(seed: int, index: int) -> int:
    """Autoencoder seed of selection candidate ``index`` (0: the run's own)."""
    return seed + 1000 * index


def reproduce_placements(base: int, seed: int) -> int:
    """Evaluation placement seed of seed ``seed`` in ``ula reproduce`` (each seed has placements of its own)."""
    return base + 1000 * seed


def reproduce_demos(seed: int) -> int:
    """Seed of the demonstration sets of seed ``seed`` in ``ula reproduce``."""
    return 20 + seed


def demo_episodes(seed: int) -> int:
    """Reset seed of the first episode of a demonstration set collected with ``seed``."""
    return seed * 100_000
