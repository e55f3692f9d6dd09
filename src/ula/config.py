"""The configuration of a whole run, its presets, and overrides from a JSON file.

A preset is a name (``default``, ``quick``) or the path of a JSON file that names a base preset and
overrides fields, e.g. ``{"base": "default", "pretrain": {"total_steps": 80000}, "eval": {"n_placements": 20}}``.
Unknown fields and values of the wrong type are rejected with the field's name. The environment sets the weight
of its reward's reach term (``TaskInfo.reach_weight``, :mod:`ula.envs.registry`) and, where it has its own,
whether its rollouts take mean actions (``TaskInfo.deterministic_rollouts``), unless the preset file does.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import field
from pathlib import Path
from typing import Any

from ula.data import RolloutConfig
from ula.envs import registry
from ula.errors import ConfigError
from ula.evaluate import EvalConfig, SelectConfig
from ula.human import HumanConfig
from ula.latent import LatentConfig
from ula.person import PersonConfig
from ula.pretrain import PretrainConfig, SACConfig
from ula.settings import parse, plain, settings
from ula.usability import UsabilityConfig


@settings
class RunConfig:
    """Everything ``ula run`` does, stage by stage."""

    pretrain: PretrainConfig = field(default_factory=PretrainConfig)
    """Step 1: SAC on the intrinsic reward."""
    rollout: RolloutConfig = field(default_factory=RolloutConfig)
    """Dataset collection from the pre-trained policy (and from the random policy of the ablation)."""
    latent: LatentConfig = field(default_factory=LatentConfig)
    """Step 2: the autoencoder."""
    select: SelectConfig = field(default_factory=SelectConfig)
    """Choice among autoencoders of several seeds by the simulated human (1 candidate: none)."""
    eval: EvalConfig = field(default_factory=EvalConfig)
    """Evaluation with the simulated human."""
    usability: UsabilityConfig = field(default_factory=UsabilityConfig)
    """What a person holding the stick gets: each input held from held-out resets, no search (docs/usability.md)."""
    person: PersonConfig = field(default_factory=PersonConfig)
    """The person-like user that also drives the evaluation's episodes: practice, then no simulator (``ula.person``)."""


def _default() -> RunConfig:
    """``ula run``'s default: SAC on 8 envs side by side, one update per 8 env steps (160k env steps, 20k updates,
    fused Adam; snapshots every 16k env steps, the last 5 rolled out), one autoencoder, 10 evaluation
    placements, and a simulated human that tries two-stroke detours (1 s + 1 s) when no held input helps.

    How each setting was chosen, and what a run costs: docs/method.md.
    """
    return RunConfig(
        pretrain=PretrainConfig(total_steps=160_000, checkpoint_every=16_000, n_envs=8,
                                sac=SACConfig(target_entropy=-3.5, learning_rate=1e-3, n_steps=3, fused_adam=True)),
        rollout=RolloutConfig(n_pairs=14_000, n_snapshots=5, deterministic=True),
        latent=LatentConfig(epochs=200),
        eval=EvalConfig(n_placements=10, human=HumanConfig(detour=10)),
    )


def _serial() -> RunConfig:
    """The previous default: one env, one SAC update per env step (80k steps; snapshots every 5k); the anchor of
    ``benchmarks/bench_pretrain.py`` and the settings of the results made before the vectorised default."""
    base = _default()
    return dataclasses.replace(base, pretrain=dataclasses.replace(base.pretrain, n_envs=1, total_steps=80_000,
                                                                  checkpoint_every=5_000))


def _quick() -> RunConfig:
    """A smoke test of every stage in well under a minute (nothing is learned)."""
    return RunConfig(
        pretrain=PretrainConfig(total_steps=600, checkpoint_every=300, progress=False,
                                sac=SACConfig(learning_starts=200, batch_size=64, hidden=(32, 32))),
        rollout=RolloutConfig(n_pairs=400, n_snapshots=2),
        latent=LatentConfig(epochs=5, hidden=(16, 16)),
        eval=EvalConfig(n_placements=1, human=HumanConfig(grid=5, horizon=1, replan_every=1)),
        usability=UsabilityConfig(resets=2, hold_s=2.0),
        person=PersonConfig(practice_s=20.0),
    )


def _reproduce() -> RunConfig:
    """Each cell of ``ula reproduce --preset budget`` (``full`` runs ``default``'s): the default pipeline on the budget
    that fits its 155 cells.

    5 seeds x (6 pre-trainings + 20 demonstration sets + 31 cells) have to share under 2 h of a 2-core machine:
    16k SAC steps (snapshots every 2k, the last 5 rolled out), 100 autoencoder epochs, 2 placements per seed and
    a simulated human that weighs at most 25 candidates per decision (11 for a 1-D latent, 5 x 5 for Pushing's
    2-D one). SAC keeps the learning rate 3e-4, the 1-step returns and the unfused Adam that the grid in
    docs/reproduce was run with (``default`` has 1e-3, 3-step returns and fused Adam).
    """
    return RunConfig(
        pretrain=PretrainConfig(total_steps=16_000, checkpoint_every=2_000, sac=SACConfig(target_entropy=-3.5)),
        rollout=RolloutConfig(n_pairs=14_000, n_snapshots=5, deterministic=True),
        latent=LatentConfig(epochs=100),
        eval=EvalConfig(n_placements=2, human=HumanConfig(max_candidates=25)),
    )


PRESETS: dict[str, typing.Callable[[], RunConfig]] = {"default": _default, "serial": _serial, "quick": _quick,
                                                       "reproduce": _reproduce}
SMOKE_TESTS = ("quick",)
"""Presets that only check that every stage runs: their errors say nothing about the method."""


def base_of(preset: str) -> str:
    """The named preset a preset (a name, or a JSON file already read by :func:`load_preset`) starts from."""
    if preset in PRESETS:
        return preset
    return str(json.loads(Path(preset).read_bytes().decode("utf-8")).get("base", "default"))


def override(config: RunConfig, changes: dict[str, Any]) -> RunConfig:
    """A copy of ``config`` with the (nested) fields of ``changes`` applied, checked as a preset file is."""
    return parse(RunConfig, config, changes)


ARGUMENT_FIELDS = (("pretrain", "env"), ("pretrain", "seed"), ("rollout", "seed"), ("latent", "seed"))
"""Fields the command line sets (ENV and ``--seed``): a preset file that sets them is refused, since the command's
values would replace them unseen."""


def load_preset(preset: str, env: str, seed: int) -> RunConfig:
    """The run config of a preset name or JSON file, for ``env`` and ``seed``."""
    if preset in PRESETS:
        config, changes = PRESETS[preset](), {}
    else:
        path = Path(preset)
        if not path.exists():
            raise ConfigError(f"unknown preset '{preset}'; use one of {', '.join(PRESETS)} or a JSON file path")
        try:
            changes = json.loads(path.read_bytes().decode("utf-8"))
        except UnicodeDecodeError as exc:
            raise ConfigError(f"preset file {path} is not UTF-8 text ({exc.reason} at byte {exc.start})") from None
        except json.JSONDecodeError as exc:
            raise ConfigError(f"preset file {path} is not valid JSON ({exc})") from None
        except RecursionError:
            raise ConfigError(f"preset file {path} is nested too deeply to be a preset") from None
        except OSError as exc:
            raise ConfigError(f"preset file {path} cannot be read ({exc.strerror})") from None
        if not isinstance(changes, dict):
            raise ConfigError(f"preset file {path} must hold a JSON object")
        base = changes.pop("base", "default")
        if not isinstance(base, str) or base not in PRESETS:
            raise ConfigError(f"preset field 'base' must be one of {', '.join(PRESETS)}, got {base!r:.80}")
        for section, name in ARGUMENT_FIELDS:
            if isinstance(changes.get(section), dict) and name in changes[section]:
                raise ConfigError(f"preset file {path}: {section}.{name} is set by the command's "
                                  f"{'ENV argument' if name == 'env' else '--seed'}, not by a preset")
        config = PRESETS[base]()
    try:
        config = override(_scene_defaults(config, env), changes)
    except ConfigError as exc:
        raise ConfigError(f"preset file {preset}: {exc}") from None
    return dataclasses.replace(
        config,
        pretrain=dataclasses.replace(config.pretrain, env=env, seed=seed),
        rollout=dataclasses.replace(config.rollout, seed=seed),
        latent=dataclasses.replace(config.latent, seed=seed),
    )


def _scene_defaults(config: RunConfig, env: str) -> RunConfig:
    """``config`` with the settings the scene owns: the weight of its reward's reach term and, if it has its own,
    whether its rollouts take mean actions."""
    task = registry.task(env)
    reward = dataclasses.replace(config.pretrain.reward, distance_weight=task.reach_weight)
    rollout = config.rollout
    if task.deterministic_rollouts is not None:
        rollout = dataclasses.replace(rollout, deterministic=task.deterministic_rollouts)
    return dataclasses.replace(config, pretrain=dataclasses.replace(config.pretrain, reward=reward), rollout=rollout)


def to_dict(config: Any) -> dict[str, Any]:
    """JSON-ready form of a config."""
    return plain(dataclasses.asdict(config))
