"""Nothing ula reads back runs code: crafted snapshots, checkpoints and decoders are refused before any of their
code could run, and the data-only formats hold what the pickles held (an episode goes on bit for bit)."""

from __future__ import annotations

import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from ula import envs
from ula.checkpoint import env_state, set_env_state
from ula.data import sac_policy
from ula.envs.base import DERIVED_FIELDS
from ula.errors import ArtifactError
from ula.files import load_data, save_data
from ula.latent import Decoder
from ula.pretrain import PretrainConfig, Pretrainer, SACConfig, make_training_env

TINY = PretrainConfig(total_steps=400, checkpoint_every=100, progress=False,
                      sac=SACConfig(hidden=(16, 16), batch_size=32, learning_starts=100))


class _Payload:
    """Unpickling this runs a shell command that leaves a marker file: what a crafted file in a run folder does."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def crafted(marker: Path) -> dict:
    return {"state_dict": {}, "meta": _Payload(marker), "format": _Payload(marker)}


def write_torch_payload(path: Path, marker: Path) -> None:
    torch.save(crafted(marker), path)  # torch.save pickles the payload as it is


def test_the_payload_does_run_code_when_unpickled(tmp_path):
    """The check of the tests below: their crafted files are live (an unsafe load runs the command)."""
    marker = tmp_path / "ran"
    path = tmp_path / "p.pt"
    write_torch_payload(path, marker)
    torch.load(path, weights_only=False)
    assert marker.exists()


def test_save_data_round_trips_plain_data_and_refuses_objects(tmp_path):
    tree = {"a": np.arange(6, dtype=np.uint32).reshape(2, 3), "b": (1, 2.5, "x", None, True), "c": [np.float64(3.0)],
            "d": {0: torch.ones(2)}, "big": 2 ** 100}
    back = load_data(save_data(tmp_path / "t.pt", tree))
    np.testing.assert_array_equal(back["a"], tree["a"])
    assert back["a"].dtype == np.uint32 and back["b"] == tree["b"] and back["c"] == [3.0] and back["big"] == 2 ** 100
    assert torch.equal(back["d"][0], torch.ones(2))
    with pytest.raises(TypeError, match="not plain data"):
        save_data(tmp_path / "o.pt", {"x": object()})
    assert not (tmp_path / "o.pt").exists()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("safe") / "pretrain"
    Pretrainer(TINY, out).run()
    return out


def copy(run_dir: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "pretrain"
    shutil.copytree(run_dir, dst)
    return dst


@pytest.mark.parametrize("name", ["sac.pt", "envs.pt"])
def test_a_crafted_checkpoint_runs_no_code(run_dir, tmp_path, name):
    out, marker = copy(run_dir, tmp_path), tmp_path / "ran"
    write_torch_payload(out / "checkpoint" / name, marker)
    with pytest.raises(ArtifactError, match="not only data"):
        Pretrainer(TINY, out).run()
    assert not marker.exists()


@pytest.mark.parametrize("name", ["state.pkl", "replay.pkl", "model.zip"])
def test_an_older_pickled_checkpoint_is_refused_unread(run_dir, tmp_path, name):
    out, marker = copy(run_dir, tmp_path), tmp_path / "ran"
    (out / "checkpoint" / name).write_bytes(pickle.dumps(_Payload(marker)))
    with pytest.raises(ArtifactError, match=rf"\({name}\) was written by an older ula as a pickle"):
        Pretrainer(TINY, out).run()
    assert not marker.exists()


def test_a_crafted_replay_buffer_runs_no_code(run_dir, tmp_path):
    out, marker = copy(run_dir, tmp_path), tmp_path / "ran"
    path = out / "checkpoint" / "replay.npz"
    saved = dict(np.load(path))
    saved["observations"] = np.array([_Payload(marker)], dtype=object)  # an object array is a pickle inside
    with open(path, "wb") as f:
        np.savez(f, **saved)
    with pytest.raises(ArtifactError, match="corrupt"):
        Pretrainer(TINY, out).run()
    assert not marker.exists()


def test_a_crafted_snapshot_runs_no_code(run_dir, tmp_path):
    marker = tmp_path / "ran"
    path = tmp_path / "policy_00000100.pt"
    write_torch_payload(path, marker)
    with pytest.raises(ArtifactError, match="not only data"):
        sac_policy(path, deterministic=True)
    assert not marker.exists()


def test_a_crafted_snapshot_stops_ula_rollout_before_it_runs(run_dir, tmp_path):
    """The probe's case: a snapshot in a run folder, read by ``ula rollout``; one line, status 2, no command."""
    out, marker = tmp_path / "run", tmp_path / "ran"
    shutil.copytree(run_dir, out / "pretrain")
    write_torch_payload(out / "pretrain" / "snapshots" / "policy_00000400.pt", marker)
    proc = subprocess.run([sys.executable, "-m", "ula.cli", "rollout", "opening", "--out", str(out),
                           "--rollout.n-pairs", "20"], capture_output=True, text=True, check=False)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and proc.stderr.startswith("ula: error: "), proc.stderr
    assert "not only data" in proc.stderr
    assert not marker.exists()


def test_an_older_sb3_snapshot_is_refused_in_one_line(run_dir, tmp_path):
    model = Pretrainer(TINY, tmp_path / "fresh")._new_model()
    model.policy.save(tmp_path / "old.pt")  # stable-baselines3's own (pickled) format, as ula wrote it before
    with pytest.raises(ArtifactError, match="older ula as a pickle"):
        sac_policy(tmp_path / "old.pt", deterministic=True)


def test_a_snapshot_acts_as_the_policy_that_was_saved(run_dir):
    model = Pretrainer(TINY, run_dir).resume()
    policy = sac_policy(run_dir / "policy.pt", deterministic=True)
    obs = np.random.default_rng(0).uniform(-1, 1, (5, model.observation_space.shape[0]))
    np.testing.assert_array_equal(policy(obs), model.policy.predict(obs, deterministic=True)[0])


def test_a_crafted_decoder_runs_no_code(tmp_path):
    marker = tmp_path / "ran"
    path = tmp_path / "d.pt"
    write_torch_payload(path, marker)
    with pytest.raises(ArtifactError):
        Decoder.load(path)
    assert not marker.exists()


@pytest.mark.parametrize("name", sorted(envs.TASKS))
def test_an_episode_state_goes_on_bit_for_bit_in_a_fresh_env(name, tmp_path):
    """What a checkpoint holds of a training env is all its next steps depend on: the same actions from the restored
    state give the same observations, rewards and infos as the env that went on (the household's grasp included)."""
    config = PretrainConfig(env=name)
    rng = np.random.default_rng(1)
    a = make_training_env(config)
    a.reset(seed=3)
    for _ in range(37):
        a.step(rng.uniform(-1, 1, 7))
    state = load_data(save_data(tmp_path / "episode.pt", env_state(a)))
    b = make_training_env(config)
    b.reset(seed=99)  # another episode and placement, overwritten by the state
    set_env_state(b, state)
    b.reward_fn.load_state_dict(a.reward_fn.state_dict())
    for field in DERIVED_FIELDS:  # read between steps (the household's grasp check), so kept as they were
        np.testing.assert_array_equal(getattr(a.unwrapped.data, field), getattr(b.unwrapped.data, field))
    for k in range(70):  # past the time limit: the reset that follows draws from the restored generator
        action = rng.uniform(-1, 1, 7)
        out_a, out_b = a.step(action), b.step(action)
        np.testing.assert_array_equal(out_a[0], out_b[0], err_msg=f"{name} step {k}")
        assert out_a[1:4] == out_b[1:4] and out_a[4].keys() == out_b[4].keys()
        if out_a[2] or out_a[3]:
            np.testing.assert_array_equal(a.reset()[0], b.reset()[0])
