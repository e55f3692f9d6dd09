"""The decoder artifact: safety of its output, the file format, and training."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from ula import envs, latent
from ula.errors import ArtifactError, ConfigError
from ula.latent import Decoder, LatentConfig, train


@pytest.fixture
def state(opening_env) -> np.ndarray:
    obs, _ = opening_env.reset(seed=0)
    return obs


def test_deadband_gives_exactly_zero(opening_env, decoder_factory, state):
    decoder = decoder_factory(opening_env, deadband=0.1)
    z = np.array([[0.0], [0.05], [-0.1], [0.1], [0.1000001], [-0.5], [1.0]])
    a = decoder(z, state)
    assert a.shape == (7, 7)
    assert np.all(a[:4] == 0.0)  # |z| <= deadband, the boundary included
    assert np.all(np.abs(a[4:]).sum(axis=1) > 0.0)


def test_deadband_in_two_dimensions_is_on_the_norm(opening_env, decoder_factory, state):
    decoder = decoder_factory(opening_env, latent_dim=2, deadband=0.2)
    z = np.array([[0.1, 0.1], [0.0, -0.2], [0.15, 0.15], [0.3, 0.0]])  # norms 0.14, 0.2, 0.21, 0.3
    a = decoder(z, state)
    assert np.all(a[:2] == 0.0)
    assert np.all(np.abs(a[2:]).sum(axis=1) > 0.0)


@pytest.mark.parametrize("scale", [1.0, 1e3, 1e6, 1e30])
def test_output_never_exceeds_the_limit(opening_env, decoder_factory, scale):
    limit = np.array([0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 0.3])
    decoder = decoder_factory(opening_env, scale=scale, qd_limit=limit)
    rng = np.random.default_rng(0)
    n = 10_000
    z = rng.normal(0.0, 3.0, (n, 1))
    z[rng.uniform(size=n) < 0.05] = np.nan
    z[rng.uniform(size=n) < 0.05] = np.inf
    z[rng.uniform(size=n) < 0.05] = -np.inf
    z[rng.uniform(size=n) < 0.05] = 1e300
    base, _ = opening_env.reset(seed=1)
    states = base + rng.normal(0.0, 1.0, (n, len(base))) * rng.choice([0.0, 1.0, 1e6], size=(n, 1))
    states[rng.uniform(size=n) < 0.02, 3] = np.nan
    a = decoder(z, states)
    assert a.shape == (n, 7)
    assert np.all(np.isfinite(a))
    assert np.all(np.abs(a) <= limit)
    if scale >= 1e3:
        assert np.mean(np.isclose(np.abs(a), limit)) > 0.3  # saturated outputs are clipped, not dropped


def test_nan_or_inf_input_gives_zero(opening_env, decoder_factory, state):
    decoder = decoder_factory(opening_env)
    assert np.all(decoder(np.array([[np.nan]]), state) == 0.0)
    assert np.all(decoder(np.array([[np.inf]]), state) == 0.0)
    bad = state.copy()
    bad[8] = np.nan
    assert np.all(decoder(np.array([[0.8]]), bad) == 0.0)
    bad[8] = -np.inf
    assert np.all(decoder(np.array([[0.8]]), bad) == 0.0)
    assert np.any(decoder(np.array([[0.8]]), state) != 0.0)


def test_z_is_clipped_to_the_unit_box(opening_env, decoder_factory, state):
    decoder = decoder_factory(opening_env)
    np.testing.assert_array_equal(decoder(np.array([[7.0]]), state), decoder(np.array([[1.0]]), state))
    np.testing.assert_array_equal(decoder(np.array([[-7.0]]), state), decoder(np.array([[-1.0]]), state))


def test_one_state_broadcasts_over_many_z(opening_env, decoder_factory, state):
    decoder = decoder_factory(opening_env)
    z = np.linspace(-1, 1, 21)[:, None]
    batch = decoder(z, state)
    one_by_one = np.array([decoder(zi[None], state)[0] for zi in z])
    np.testing.assert_allclose(batch, one_by_one, atol=1e-6)


def test_wrong_sizes_are_rejected(opening_env, decoder_factory, state):
    decoder = decoder_factory(opening_env)
    with pytest.raises(ConfigError):
        decoder(np.zeros((1, 2)), state)
    with pytest.raises(ConfigError):
        decoder(np.zeros((1, 1)), state[:7])


def test_save_load_round_trip(tmp_path, trained_decoder, state):
    path = trained_decoder.save(tmp_path / "d.pt")
    loaded = Decoder.load(path, env_id="ula/Opening-v0")
    z = np.random.default_rng(0).uniform(-1, 1, (50, 1))
    np.testing.assert_array_equal(loaded(z, state), trained_decoder(z, state))
    assert loaded.env_id == "ula/Opening-v0"
    assert loaded.layout == trained_decoder.layout
    assert loaded.meta["config"]["epochs"] == 5
    assert loaded.meta["dataset_source"] == {"policy": "synthetic", "seed": 0}


def test_file_loads_with_plain_torch(decoder_file):
    blob = torch.load(decoder_file, map_location="cpu", weights_only=True)
    assert blob["meta"]["format"] == latent.FORMAT
    assert blob["meta"]["env_id"] == "ula/Opening-v0"


def test_load_for_another_env_is_refused(tmp_path, decoder_file):
    with pytest.raises(ArtifactError, match="trained for 'ula/Opening-v0'"):
        Decoder.load(decoder_file, env_id="ula/Pushing-v0")
    other = Decoder.load(decoder_file)
    other.meta["env_id"] = "ula/Pushing-v0"
    path = other.save(tmp_path / "pushing.pt")
    with pytest.raises(ArtifactError, match="trained for 'ula/Pushing-v0'"):
        Decoder.load(path, env_id="ula/Opening-v0")


def test_load_with_another_layout_is_refused(tmp_path, decoder_file):
    decoder = Decoder.load(decoder_file)
    renamed = envs.StateLayout(names=decoder.layout.names[:-1] + ("lid_angle",),
                               object_slice=decoder.layout.object_slice,
                               entropy_slice=decoder.layout.entropy_slice, error_slice=decoder.layout.error_slice)
    with pytest.raises(ArtifactError, match="state layout"):
        Decoder.load(decoder_file, env_id="ula/Opening-v0", layout=renamed)


def test_missing_file(tmp_path):
    with pytest.raises(ArtifactError, match="does not exist"):
        Decoder.load(tmp_path / "nope.pt")


@pytest.mark.parametrize("cut", [0.0, 0.1, 0.5, 0.9])
def test_truncated_file(tmp_path, decoder_file, cut):
    raw = decoder_file.read_bytes()
    path = tmp_path / "cut.pt"
    path.write_bytes(raw[: int(len(raw) * cut)])
    with pytest.raises(ArtifactError, match="corrupt"):
        Decoder.load(path)


def test_garbage_and_foreign_files(tmp_path):
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(ArtifactError, match="corrupt"):
        Decoder.load(garbage)
    foreign = tmp_path / "foreign.pt"
    torch.save({"meta": {"format": "something-else"}, "state_dict": {}}, foreign)
    with pytest.raises(ArtifactError, match="not a ula decoder"):
        Decoder.load(foreign)
    weights = tmp_path / "weights.pt"
    torch.save(torch.nn.Linear(3, 3).state_dict(), weights)
    with pytest.raises(ArtifactError):
        Decoder.load(weights)


def test_file_with_mismatched_weights(tmp_path, decoder_file):
    blob = torch.load(decoder_file, map_location="cpu", weights_only=True)
    blob["meta"]["hidden"] = [8, 8]
    path = tmp_path / "mismatch.pt"
    torch.save(blob, path)
    with pytest.raises(ArtifactError, match="corrupt"):
        Decoder.load(path)


def test_training_reduces_the_loss(synthetic_dataset):
    limit = np.full(7, 1.0)
    cfg = {"hidden": (32, 32), "batch_size": 64, "learning_rate": 3e-3, "state_noise": 0.0}
    _, short = latent.train(synthetic_dataset, LatentConfig(epochs=1, **cfg), limit)
    decoder, long = latent.train(synthetic_dataset, LatentConfig(epochs=60, **cfg), limit)
    # 7 normalised unit-variance action dims: predicting the mean costs ~7.
    assert long["train_loss"] < 0.5 * short["train_loss"]
    assert long["train_loss"] < 0.5
    assert long["pairs"] == len(synthetic_dataset)
    assert all(-1.0 <= lo <= hi <= 1.0 for lo, hi in zip(long["z_p01"], long["z_p99"]))
    # The decoder reproduces the data's actions from the encoded z better than a zero action does.
    s = synthetic_dataset.observations[:200]
    a = synthetic_dataset.actions[:200]
    sweep = np.linspace(-1, 1, 41)[:, None]
    best = np.array([np.min(np.linalg.norm(decoder(sweep, si) - ai, axis=1)) for si, ai in zip(s, a)])
    assert np.mean(best) < 0.5 * np.mean(np.linalg.norm(a, axis=1))


def test_training_is_seeded(synthetic_dataset, state):
    cfg = LatentConfig(epochs=2, hidden=(8,), batch_size=128, seed=3)
    d1, _ = latent.train(synthetic_dataset, cfg, np.full(7, 1.0))
    d2, _ = latent.train(synthetic_dataset, cfg, np.full(7, 1.0))
    z = np.array([[0.5], [-0.7]])
    np.testing.assert_array_equal(d1(z, state), d2(z, state))


def test_trained_decoder_metadata(trained_decoder):
    meta = trained_decoder.meta
    assert meta["env_id"] == "ula/Opening-v0"
    assert meta["layout"]["names"][7] == "opening"
    assert meta["latent_dim"] == 1 and meta["deadband"] == 0.1
    assert len(meta["s_mean"]) == len(meta["s_std"]) == 11 and len(meta["a_mean"]) == 7
    assert meta["ula_version"]


@pytest.mark.parametrize("kwargs", [{"latent_dim": 3}, {"latent_dim": 0}, {"epochs": 0}, {"batch_size": 0},
                                    {"deadband": 1.0}, {"deadband": -0.1}, {"learning_rate": 0.0}])
def test_latent_config_validation(kwargs):
    with pytest.raises(ConfigError):
        LatentConfig(**kwargs)


def test_output_is_never_above_the_pandas_limits(opening_env, decoder_factory, state):
    from ula.envs import robot

    decoder = decoder_factory(opening_env, scale=1e3, qd_limit=np.full(7, 10.0))
    a = decoder(np.linspace(-1, 1, 41)[:, None], state)
    assert np.all(np.abs(a) <= robot.QD_MAX)


@pytest.mark.parametrize("name", sorted(n for n, t in envs.TASKS.items() if t.comparison))
def test_every_task_ships_its_documented_decoder_and_it_fits_the_env(name):
    from ula.decoders import bundled

    env_id = envs.env_id(name)
    path = bundled(env_id)
    assert path is not None and path.is_file()
    # The decoder of the default preset's committed seed with the lowest mean final error, byte for byte.
    runs = (Path(__file__).resolve().parents[1] / "docs" / "results" / "default").glob(f"{name}_s*/results.json")
    errors = {r.parent: json.loads(r.read_text())["methods"]["ours"]["mean_final_error"] for r in runs
              if r.parent.name[len(name) + 2:].isdigit()}
    assert len(errors) >= 3
    assert path.read_bytes() == (min(errors, key=errors.get) / "ours.pt").read_bytes()
    env = envs.make(name)
    try:
        decoder = Decoder.load(path, env_id, env.unwrapped.layout)  # refuses a stale layout
        obs, _ = env.reset(seed=0)
        a = decoder(np.ones((1, decoder.latent_dim)), obs)
        assert np.all(np.abs(a) <= env.unwrapped.qd_limit) and np.abs(a).max() > 0
    finally:
        env.close()


def test_order_labels_point_where_the_rollout_takes_the_variable(synthetic_dataset):
    """A pair's label is the sign and size of the task variable's change over the next steps of its own episode;
    steps after which nothing moves get none."""
    from ula.latent import order_labels

    n = 30
    obs = np.zeros((n, synthetic_dataset.observations.shape[1]))
    lo = synthetic_dataset.layout.error_slice[0]
    # episode 0 (pairs 0-14): still for 5 steps, then the variable rises by 0.01 a step; episode 1: it falls
    var = np.r_[np.zeros(5), 0.01 * np.arange(1, 11), 0.3 - 0.02 * np.arange(15)]
    obs[:, lo] = var
    nxt = obs.copy()
    nxt[:-1, lo] = var[1:]
    nxt[14, lo], nxt[29, lo] = var[14] + 0.01, var[29] - 0.02
    episode = np.r_[np.zeros(15, int), np.ones(15, int)]
    data = dataclasses.replace(synthetic_dataset, observations=obs, next_observations=nxt, actions=np.zeros((n, 7)),
                               episode=episode, off_table=None)
    labels, moves = order_labels(data, 1, horizon=4)
    assert not moves[0] and moves[1:].all()  # still steps that lead into the rise within 4 steps take its sign
    assert np.all(labels[1:15, 0] > 0) and np.all(labels[15:, 0] < 0)
    assert labels[1, 0] < labels[5, 0]  # one step of change ahead, against four
    assert np.abs(labels).max() <= 1.0
    obs[:15, lo] = 0.0
    nxt[:15, lo] = 0.0  # episode 0 still throughout: no label, and episode 1 is not reached across the boundary
    labels, moves = order_labels(data, 1, horizon=4)
    assert not moves[:15].any() and moves[15:].all()


def test_training_with_the_ordering_term_records_it_and_without_it_is_unchanged(synthetic_dataset):
    cfg = LatentConfig(epochs=3, hidden=(16, 16), batch_size=64)
    ordered, stats = train(synthetic_dataset, dataclasses.replace(cfg, order_weight=1.0, order_horizon=5),
                           np.full(7, 1.0))
    assert np.isfinite(stats["train_loss"]) and ordered.meta["config"]["order_weight"] == 1.0
    plain, _ = train(synthetic_dataset, cfg, np.full(7, 1.0))
    again, _ = train(synthetic_dataset, dataclasses.replace(cfg, order_horizon=50), np.full(7, 1.0))
    z, s = np.array([[0.7]]), synthetic_dataset.observations[:1]
    np.testing.assert_array_equal(plain(z, s), again(z, s))  # weight 0: the horizon changes nothing
    assert not np.array_equal(plain(z, s), ordered(z, s))
