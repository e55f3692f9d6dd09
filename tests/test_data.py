"""Datasets on disk, rollouts, and the coverage histogram."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from ula import data, envs
from ula.envs import StateLayout
from ula.errors import ArtifactError, ConfigError


def small_dataset(n: int = 12, seed: int = 0) -> data.Dataset:
    env = envs.make("opening")
    rng = np.random.default_rng(seed)
    n_obs = len(env.unwrapped.layout.names)
    ds = data.Dataset(
        observations=rng.normal(size=(n, n_obs)),
        actions=rng.normal(size=(n, 7)),
        next_observations=rng.normal(size=(n, n_obs)),
        episode=np.arange(n) // 4,
        env_id=env.spec.id,
        layout=env.unwrapped.layout,
        source={"policy": "test", "files": ["a.pt", "b.pt"], "seed": seed},
    )
    env.close()
    return ds


def test_save_load_round_trip(tmp_path):
    ds = small_dataset()
    path = ds.save(tmp_path / "sub" / "d.h5")
    assert [p.name for p in path.parent.iterdir()] == ["d.h5"]  # no temporary file left beside it
    back = data.Dataset.load(path)
    for name in ("observations", "actions", "next_observations", "episode"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ds, name))
    assert back.env_id == "ula/Opening-v0"
    assert back.layout == ds.layout
    assert back.source == ds.source
    assert len(back) == 12


def test_file_is_plain_hdf5(tmp_path):
    ds = small_dataset()
    path = ds.save(tmp_path / "d.h5")
    with h5py.File(path, "r") as f:
        assert set(f.keys()) == {"observations", "actions", "next_observations", "episode"}
        np.testing.assert_array_equal(f["observations"][:], ds.observations)
        assert f["actions"].shape == (12, 7) and f["actions"].dtype == np.float64
        assert f["episode"].dtype == np.int32
        assert f.attrs["format"] == "ula-dataset"
        assert int(f.attrs["format_version"]) == data.FORMAT_VERSION
        assert f.attrs["env_id"] == "ula/Opening-v0"
        layout = json.loads(f.attrs["state_layout"])
        assert layout["names"][7] == "opening" and layout["error_slice"] == [7, 8]
        assert json.loads(f.attrs["source"])["files"] == ["a.pt", "b.pt"]
        assert f.attrs["ula_version"]
        assert f.attrs["created"]


def test_missing_file(tmp_path):
    with pytest.raises(ArtifactError, match="does not exist"):
        data.Dataset.load(tmp_path / "nope.h5")


def test_garbage_file(tmp_path):
    path = tmp_path / "bad.h5"
    path.write_bytes(b"this is not hdf5" * 100)
    with pytest.raises(ArtifactError, match="corrupt"):
        data.Dataset.load(path)


def test_truncated_file(tmp_path):
    path = small_dataset(n=400).save(tmp_path / "d.h5")
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ArtifactError):
        data.Dataset.load(path)


def test_hdf5_that_is_not_a_dataset(tmp_path):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("x", data=np.zeros(3))
    with pytest.raises(ArtifactError, match="not a ula dataset"):
        data.Dataset.load(path)


def test_dataset_missing_a_field(tmp_path):
    path = small_dataset().save(tmp_path / "d.h5")
    with h5py.File(path, "a") as f:
        del f["actions"]
    with pytest.raises(ArtifactError):
        data.Dataset.load(path)


def hand_made(values: list[float], deltas: list[float]) -> data.Dataset:
    n = len(values)
    names = ("q1", "q2", "q3", "q4", "q5", "q6", "q7", "opening")
    layout = StateLayout(names=names, object_slice=(7, 8), entropy_slice=(7, 8), error_slice=(7, 8))
    obs = np.zeros((n, 8))
    obs[:, 7] = values
    nxt = obs.copy()
    nxt[:, 7] += deltas
    return data.Dataset(obs, np.zeros((n, 7)), nxt, np.zeros(n, dtype=int), "ula/Opening-v0", layout, {})


def test_coverage_counts_bins_and_motion():
    edges = np.array([0.0, 0.05, 0.10, 0.15, 0.20, 0.25])
    values = [0.01, 0.02, 0.07, 0.24, 0.30, -0.01, 0.12]
    deltas = [0.01, -0.005, 0.0005, -0.002, 0.0, 0.02, -0.0009]
    cov = data.coverage(hand_made(values, deltas), edges, motion_eps=1e-3)
    # Values outside the edges are counted in the end bins: 0.30 -> last, -0.01 -> first.
    assert cov["counts"] == [3, 1, 1, 0, 2]
    assert cov["empty_bins"] == 1
    assert cov["increasing_steps"] == 2  # +0.01, +0.02
    assert cov["decreasing_steps"] == 2  # -0.005, -0.002 (-0.0009 is below motion_eps)
    # Per bin of the state the step starts from: +0.01 at 0.01 and +0.02 at -0.01 (first bin); -0.005 at 0.02
    # (first bin), -0.002 at 0.24 (last bin).
    assert cov["increasing_by_bin"] == [2, 0, 0, 0, 0]
    assert cov["decreasing_by_bin"] == [1, 0, 0, 0, 1]
    assert cov["pairs"] == 7
    assert cov["variable"] == "opening"
    assert cov["bin_edges"] == [float(e) for e in edges]
    text = data.format_coverage(cov)
    assert "coverage of opening over 7 pairs" in text and "increasing steps: 2, decreasing steps: 2" in text


def test_moves_through_every_bin_needs_motion_both_ways_in_each_bin():
    edges = np.array([0.0, 0.1, 0.2])
    both_ways = hand_made([0.05, 0.05, 0.15, 0.15, 0.15], [0.01, -0.01, 0.01, -0.01, 0.0])
    cov = data.coverage(both_ways, edges)
    assert data.moves_through_every_bin(cov, min_share=0.2)  # 1 of 5 pairs each way per bin
    assert not data.moves_through_every_bin(cov, min_share=0.3)
    one_way = hand_made([0.05, 0.05, 0.15, 0.15], [0.01, -0.01, 0.01, 0.01])  # never closes in the second bin
    assert not data.moves_through_every_bin(data.coverage(one_way, edges), min_share=0.01)


def test_coverage_of_an_empty_histogram_formats():
    cov = data.coverage(hand_made([], []), np.array([0.0, 0.1]))
    assert cov["counts"] == [0] and cov["empty_bins"] == 1
    assert "0 pairs" in data.format_coverage(cov)


def test_collect_records_what_the_arm_receives():
    env = envs.make("opening")
    policy = data.random_policy(env, np.random.default_rng(0))
    # Commands far above the limits: what is stored must be the guarded command.
    loud = lambda obs: 10.0 * policy(obs)
    ds = data.collect("opening", [loud], n_pairs=150, seed=11, source={"policy": "loud"})
    assert len(ds) == 150
    limit = env.unwrapped.qd_limit
    assert np.all(np.abs(ds.actions) <= limit + 1e-12)
    assert np.mean(np.isclose(np.abs(ds.actions), limit)) > 0.5
    assert ds.env_id == "ula/Opening-v0" and ds.layout == env.unwrapped.layout
    # Whole episodes of 100 steps; within an episode s_{t+1} is the next s_t.
    np.testing.assert_array_equal(np.bincount(ds.episode), [100, 50])
    same = ds.episode[1:] == ds.episode[:-1]
    np.testing.assert_array_equal(ds.next_observations[:-1][same], ds.observations[1:][same])
    env.close()


def test_collect_shares_policies_and_is_seeded():
    env = envs.make("opening")
    a = data.random_policy(env, np.random.default_rng(1))
    b = lambda obs: np.zeros(7)
    ds = data.collect("opening", [a, b], n_pairs=200, seed=3, source={})
    np.testing.assert_array_equal(np.bincount(ds.episode), [100, 100])
    assert np.all(ds.actions[100:] == 0.0) and np.any(ds.actions[:100] != 0.0)
    again = data.collect("opening", [data.random_policy(env, np.random.default_rng(1)), b], 200, seed=3, source={})
    np.testing.assert_array_equal(again.observations, ds.observations)
    env.close()


def test_random_policy_stays_in_the_action_space():
    env = envs.make("opening")
    policy = data.random_policy(env, np.random.default_rng(0))
    for _ in range(100):
        assert env.action_space.contains(policy(None))
    env.close()


def test_sac_policy_file_errors(tmp_path):
    with pytest.raises(ArtifactError, match="does not exist"):
        data.sac_policy(tmp_path / "nope.pt", deterministic=True)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x00garbage" * 50)
    with pytest.raises(ArtifactError, match="corrupt"):
        data.sac_policy(bad, deterministic=True)


def test_sac_policy_loads_a_snapshot(pretrain_dir):
    snapshot = max((pretrain_dir / "snapshots").glob("policy_*.pt"))
    env = envs.make("opening")
    obs, _ = env.reset(seed=0)
    act = data.sac_policy(snapshot, deterministic=True)
    a1, a2 = act(obs), act(obs)
    assert a1.shape == (7,) and env.action_space.contains(a1.astype(np.float64))
    np.testing.assert_array_equal(a1, a2)  # deterministic
    env.close()


def test_sampling_policy_is_seeded_and_keeps_its_own_stream(pretrain_dir):
    import torch

    snapshot = max((pretrain_dir / "snapshots").glob("policy_*.pt"))
    env = envs.make("opening")
    obs, _ = env.reset(seed=0)

    def actions(seed, disturb):
        act = data.sac_policy(snapshot, deterministic=False, seed=seed)
        out = []
        for i in range(5):
            if disturb:
                torch.manual_seed(100 + i)  # someone else uses torch's global generator in between
            out.append(act(obs))
        return np.array(out)

    first = actions(3, disturb=False)
    np.testing.assert_array_equal(first, actions(3, disturb=True))
    assert not np.allclose(first, actions(4, disturb=False))
    assert not np.allclose(first[0], first[1])  # samples, not the mean action
    act = data.sac_policy(snapshot, deterministic=False, seed=3)
    torch.manual_seed(7)
    before = torch.rand(3)
    torch.manual_seed(7)
    act(obs)
    np.testing.assert_array_equal(torch.rand(3), before)  # the global stream is left as it was
    env.close()


@pytest.mark.parametrize("kwargs", [{"n_pairs": 0}, {"n_snapshots": 0}])
def test_rollout_config_validation(kwargs):
    with pytest.raises(ConfigError):
        data.RolloutConfig(**kwargs)
