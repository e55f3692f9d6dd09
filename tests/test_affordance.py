"""Affordances: objects off the table are counted (env, datasets, evaluation), the pre-training option penalises
them, and Household's second latent space drives the Household scene."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from ula import data, envs
from ula.errors import ArtifactError
from ula.pretrain import IntrinsicRewardWrapper
from ula.reward import RewardConfig


def drop(base, name: str) -> None:
    """Put a free body on the floor beside the table."""
    adr = base.model.joint(name).qposadr[0]
    base.data.qpos[adr:adr + 7] = (0.5, 1.5, -0.97, 1.0, 0.0, 0.0, 0.0)
    mujoco.mj_forward(base.model, base.data)


@pytest.mark.parametrize(("env_name", "bodies"), [("pushing", ("ball",)), ("household", ("clutter1", "cup"))])
def test_off_table_counts_fallen_objects(env_name, bodies):
    env = envs.make(env_name)
    base = env.unwrapped
    env.reset(seed=0)
    assert base.off_table() == 0 and base.info()["off_table"] == 0
    for i, name in enumerate(bodies, 1):
        drop(base, name)
        assert base.off_table() == i and base.info()["off_table"] == i
    env.close()
    opening = envs.make("opening")
    opening.reset(seed=0)
    assert opening.unwrapped.off_table() == 0  # nothing loose in the drawer scene
    opening.close()


def test_penalty_lowers_the_reward_per_fallen_object():
    rewards = {}
    for penalty in (0.0, 10.0):
        env = IntrinsicRewardWrapper(envs.make("pushing"), RewardConfig(off_table_penalty=penalty))
        env.reset(seed=0)
        drop(env.unwrapped, "ball")
        _, rewards[penalty], *_ = env.step(np.zeros(7))
        env.close()
    assert rewards[10.0] == pytest.approx(rewards[0.0] - 10.0)


def test_datasets_record_objects_off_the_table(tmp_path):
    env = envs.make("pushing")
    policy = data.random_policy(env, np.random.default_rng(0))
    env.close()
    dataset = data.collect("pushing", [policy], 250, seed=0, source={"policy": "random"})
    assert dataset.off_table.shape == (250,) and not dataset.off_table.any()
    dataset.off_table[99] = 1  # the first episode ended with the ball on the floor
    loaded = data.Dataset.load(dataset.save(tmp_path / "d.h5"))
    assert np.array_equal(loaded.off_table, dataset.off_table)
    assert data.off_table_episodes(loaded) == {"episodes": 3, "episodes_off_table": 1}
    cov = data.coverage(loaded, np.linspace(0.3, 0.7, 5))
    assert cov["episodes_off_table"] == 1
    loaded.off_table = loaded.off_table[:10]
    with pytest.raises(ArtifactError, match="off_table"):
        loaded.check()


def test_carry_space_starts_held_and_its_decoders_drive_household(decoder_factory):
    carry = envs.make("household-carry")
    base = carry.unwrapped
    carry.reset(seed=0)
    assert base.held and base.task.drives == "ula/Household-v0"
    names = base.layout.names
    assert names[slice(*base.layout.entropy_slice)] == ("cup_x", "cup_y", "cup_z", "mouth_dx", "mouth_dy", "mouth_dz")
    household = envs.make("household")
    assert household.unwrapped.layout.names == names
    decoder = decoder_factory(carry, latent_dim=2)
    decoder.check_env("ula/Household-v0", household.unwrapped.layout)  # the second latent space of the scene
    with pytest.raises(ArtifactError, match="trained for 'ula/HouseholdCarry-v0'"):
        decoder.check_env("ula/Opening-v0", household.unwrapped.layout)
    household_decoder = decoder_factory(household, latent_dim=2)
    with pytest.raises(ArtifactError, match="trained for 'ula/Household-v0'"):
        household_decoder.check_env("ula/HouseholdCarry-v0", base.layout)  # the rule is one way
    carry.close()
    household.close()
