"""Pre-training: the reward wrapper, checkpoints, resuming, and damaged checkpoints."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from ula import envs, seeds
from ula.errors import ArtifactError, ConfigError
from ula.files import load_data
from ula.pretrain import (
    IntrinsicRewardWrapper,
    PretrainConfig,
    Pretrainer,
    SACConfig,
    make_training_env,
    make_training_vec_env,
)
from ula.reward import RewardConfig, entropy_term

# Same settings as the session's tiny run (conftest.TINY_*), so a copy of it can be resumed.
SAC_TINY = SACConfig(hidden=(16, 16), batch_size=32, learning_starts=100)


def tiny(total_steps: int, checkpoint_every: int = 100, sac: SACConfig = SAC_TINY, **kwargs) -> PretrainConfig:
    return PretrainConfig(total_steps=total_steps, checkpoint_every=checkpoint_every, progress=False, sac=sac,
                          **kwargs)


def copy_run(src: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "pretrain"
    shutil.copytree(src, dst)
    return dst


def test_wrapper_reward_is_entropy_minus_distance():
    cfg = RewardConfig(k=1, buffer_size=50, distance_weight=2.0)
    env = make_training_env(PretrainConfig(reward=cfg))
    assert isinstance(env, IntrinsicRewardWrapper)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    openings = []
    for _ in range(20):
        obs, reward, _, _, info = env.step(rng.uniform(-1, 1, 7))
        assert np.isfinite(reward)
        assert reward == pytest.approx(info["entropy"] - 2.0 * info["distance"])
        assert info["distance"] == pytest.approx(info["ee_to_object"])
        assert info["object_moved"] >= 0.0
        openings.append(obs[7])
    # The entropy term is the kNN distance of the opening against the openings before it.
    last = openings[-1]
    d = np.min(np.abs(np.array(openings[:-1]) - last))
    assert info["entropy"] == pytest.approx(float(entropy_term(d, cfg.log_eps)))
    assert env.reward_fn.count == 20
    env.close()


def saved_reward(ckpt: Path) -> dict:
    """The intrinsic reward's state (kNN buffer, count) held by a checkpoint."""
    return load_data(ckpt / "envs.pt")["reward"]


def saved_sac(ckpt: Path) -> dict:
    """A checkpoint's SAC state (networks, optimisers, counters)."""
    return load_data(ckpt / "sac.pt")


def saved_replay(ckpt: Path) -> dict[str, np.ndarray]:
    """A checkpoint's replay buffer rows."""
    with np.load(ckpt / "replay.npz", allow_pickle=False) as f:
        return dict(f)


def test_tiny_run_writes_checkpoints_and_snapshots(pretrain_dir):
    ckpt = pretrain_dir / "checkpoint"
    assert sorted(p.name for p in ckpt.iterdir()) == ["envs.pt", "progress.json", "replay.npz", "sac.pt"]
    progress = json.loads((ckpt / "progress.json").read_text())
    assert progress["steps"] == 300
    assert progress["config"]["env"] == "opening" and progress["config"]["total_steps"] == 300
    snaps = sorted(p.name for p in (pretrain_dir / "snapshots").glob("policy_*.pt"))
    assert snaps == ["policy_00000100.pt", "policy_00000200.pt", "policy_00000300.pt"]
    assert (pretrain_dir / "policy.pt").exists()
    assert sorted(p.name for p in pretrain_dir.iterdir()) == ["checkpoint", "policy.pt", "snapshots", "tb"]
    assert any((pretrain_dir / "tb").rglob("events.out.tfevents.*"))
    assert saved_reward(ckpt)["count"] == 300
    sac = saved_sac(ckpt)
    assert sac["num_timesteps"] == 300
    assert sac["n_updates"] == 300 - 100  # one update per step after learning_starts
    assert len(saved_replay(ckpt)["observations"]) == 300


def test_resume_continues_instead_of_starting_over(pretrain_dir, tmp_path):
    out = copy_run(pretrain_dir, tmp_path)
    saved = saved_replay(out / "checkpoint")

    run = Pretrainer(tiny(400), out)
    model = run.resume()
    assert model is not None
    assert model.num_timesteps == 300 and model._n_updates == 200
    assert model.replay_buffer.size() == 300
    np.testing.assert_array_equal(model.replay_buffer.observations[:300], saved["observations"])
    np.testing.assert_array_equal(model.replay_buffer.actions[:300], saved["actions"])
    assert run.reward_fn.count == 300
    np.testing.assert_array_equal(run.reward_fn.buffer, saved_reward(out / "checkpoint")["buffer"])

    Pretrainer(tiny(400), out).run()
    progress = json.loads((out / "checkpoint" / "progress.json").read_text())
    assert progress["steps"] == 400
    resumed = saved_sac(out / "checkpoint")
    assert resumed["num_timesteps"] == 400
    assert resumed["n_updates"] == 300  # 200 before, 100 after: learning did not wait for learning_starts again
    assert saved_reward(out / "checkpoint")["count"] == 400
    snaps = sorted(p.name for p in (out / "snapshots").glob("policy_*.pt"))
    assert snaps[-1] == "policy_00000400.pt" and len(snaps) == 4


def _weights(path: Path) -> dict:
    return load_data(path)["state_dict"]


@pytest.mark.parametrize("n_envs, every", [(1, 100), (4, 80)])
def test_a_resumed_run_is_the_run_that_never_stopped(tmp_path, n_envs, every):
    """Stopped after two checkpoints and resumed, pre-training makes the same updates on the same data: the final
    policy, the replay buffer and every snapshot on the way are equal to an uninterrupted run's."""
    total = 3 * every
    Pretrainer(tiny(total, every, n_envs=n_envs), tmp_path / "whole").run()
    Pretrainer(tiny(2 * every, every, n_envs=n_envs), tmp_path / "cut").run()
    Pretrainer(tiny(total, every, n_envs=n_envs), tmp_path / "cut").run()
    whole, cut = (_weights(tmp_path / name / "policy.pt") for name in ("whole", "cut"))
    assert all(torch.equal(whole[k], cut[k]) for k in whole)
    buffers = [saved_replay(tmp_path / name / "checkpoint") for name in ("whole", "cut")]
    for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
        np.testing.assert_array_equal(buffers[0][name], buffers[1][name])
    sacs = [saved_sac(tmp_path / name / "checkpoint") for name in ("whole", "cut")]
    assert all(torch.equal(sacs[0]["policy"][k], sacs[1]["policy"][k]) for k in sacs[0]["policy"])
    assert sacs[0]["n_updates"] == sacs[1]["n_updates"] and sacs[0]["episode_num"] == sacs[1]["episode_num"]
    # Snapshots equal, except the one the stopped run ended at: a finished run's last snapshot is its final
    # policy (after the last update), the same step of a longer run is the policy before that update.
    for snap in sorted((tmp_path / "whole" / "snapshots").iterdir()):
        a, b = _weights(snap), _weights(tmp_path / "cut" / "snapshots" / snap.name)
        assert all(torch.equal(a[k], b[k]) for k in a) == (snap.name != f"policy_{2 * every:08d}.pt"), snap.name


@pytest.mark.slow
def test_killed_anywhere_the_rerun_gives_the_same_policy(tmp_path):
    """``kill -9`` in the middle of pre-training (after its first checkpoint), then the same command again."""
    import signal
    import subprocess
    import sys
    import time

    preset = tmp_path / "p.json"
    preset.write_text(json.dumps({"base": "quick", "pretrain": {"total_steps": 2400, "checkpoint_every": 600}}))
    command = [sys.executable, "-m", "ula.cli", "pretrain", "opening", "--preset", str(preset), "--out"]
    subprocess.run([*command, str(tmp_path / "whole")], check=True, capture_output=True, timeout=600)
    proc = subprocess.Popen([*command, str(tmp_path / "cut")], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    progress = tmp_path / "cut" / "pretrain" / "checkpoint" / "progress.json"
    while not progress.exists() and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(1.0)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    subprocess.run([*command, str(tmp_path / "cut")], check=True, capture_output=True, timeout=600)
    whole, cut = (_weights(tmp_path / name / "pretrain" / "policy.pt") for name in ("whole", "cut"))
    assert all(torch.equal(whole[k], cut[k]) for k in whole)


@pytest.fixture(scope="module")
def newer_checkpoint(pretrain_dir, tmp_path_factory) -> Path:
    """The checkpoint of ``pretrain_dir`` trained on to 400 steps."""
    out = copy_run(pretrain_dir, tmp_path_factory.mktemp("newer"))
    Pretrainer(tiny(400), out).run()
    return out / "checkpoint"


@pytest.mark.parametrize("moved_aside", [False, True])  # killed before / between the two renames of the swap
def test_whole_checkpoint_written_aside_is_taken_up_after_a_kill(pretrain_dir, newer_checkpoint, tmp_path,
                                                                  moved_aside):
    out = copy_run(pretrain_dir, tmp_path)
    shutil.copytree(newer_checkpoint, out / "checkpoint.next")
    if moved_aside:
        (out / "checkpoint").rename(out / "checkpoint.old")
    model = Pretrainer(tiny(400), out).resume()
    assert model.num_timesteps == 400
    assert sorted(p.name for p in out.iterdir() if p.name.startswith("checkpoint")) == ["checkpoint"]


def test_half_written_checkpoint_is_discarded_and_the_previous_one_resumed(pretrain_dir, tmp_path):
    out = copy_run(pretrain_dir, tmp_path)
    half = out / "checkpoint.next"
    half.mkdir()
    (half / "sac.pt").write_bytes(b"killed while writing")
    model = Pretrainer(tiny(400), out).resume()
    assert model.num_timesteps == 300
    assert not half.exists()


def test_resumed_run_keeps_n_step_returns(tmp_path, recwarn):
    config = tiny(150, checkpoint_every=150, sac=dataclasses.replace(SAC_TINY, n_steps=3))
    Pretrainer(config, tmp_path).run()
    model = Pretrainer(config, tmp_path).resume()
    assert model.n_steps == 3
    assert model.replay_buffer.n_steps == 3 and model.replay_buffer.gamma == SAC_TINY.gamma
    assert not [w for w in recwarn if "n_steps" in str(w.message)]


@pytest.mark.parametrize("fused", [False, True])
def test_fused_adam_is_used_by_a_fresh_and_a_resumed_run(tmp_path, fused):
    config = tiny(150, checkpoint_every=150, sac=dataclasses.replace(SAC_TINY, fused_adam=fused))
    Pretrainer(config, tmp_path).run()
    resumed = Pretrainer(dataclasses.replace(config, total_steps=300), tmp_path).resume()
    for model in (Pretrainer(config, tmp_path / "fresh")._new_model(), resumed):
        for optimizer in (model.actor.optimizer, model.critic.optimizer):
            assert bool(optimizer.param_groups[0]["fused"]) is fused
    assert resumed.actor.optimizer.state  # the resumed optimizer keeps its moments


def test_resumed_run_has_the_replay_capacity_of_a_fresh_run(pretrain_dir, tmp_path):
    out = copy_run(pretrain_dir, tmp_path)
    resumed = Pretrainer(tiny(400), out).resume()
    fresh = Pretrainer(tiny(400), tmp_path / "fresh")._new_model()
    assert resumed.replay_buffer.buffer_size == fresh.replay_buffer.buffer_size


def test_finished_run_is_not_trained_again(pretrain_dir, tmp_path):
    out = copy_run(pretrain_dir, tmp_path)
    before = (out / "checkpoint" / "sac.pt").read_bytes()
    final = Pretrainer(tiny(300), out).run()
    assert final == out / "policy.pt" and final.exists()
    assert (out / "checkpoint" / "sac.pt").read_bytes() == before


@pytest.mark.parametrize("name, content", [
    ("sac.pt", b"not a zip file"),
    ("replay.npz", b"not an npz"),
    ("replay.npz", b""),
    ("envs.pt", b"not a torch file"),
    ("progress.json", b"{not json"),
])
def test_corrupt_checkpoint_raises_artifact_error(pretrain_dir, tmp_path, name, content):
    out = copy_run(pretrain_dir, tmp_path)
    (out / "checkpoint" / name).write_bytes(content)
    with pytest.raises(ArtifactError, match="corrupt"):
        Pretrainer(tiny(400), out).run()


def test_truncated_replay_buffer_raises_artifact_error(pretrain_dir, tmp_path):
    out = copy_run(pretrain_dir, tmp_path)
    path = out / "checkpoint" / "replay.npz"
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ArtifactError, match="corrupt"):
        Pretrainer(tiny(400), out).run()


def test_missing_checkpoint_file_raises_artifact_error(pretrain_dir, tmp_path):
    out = copy_run(pretrain_dir, tmp_path)
    (out / "checkpoint" / "sac.pt").unlink()
    with pytest.raises(ArtifactError):
        Pretrainer(tiny(400), out).run()


def test_checkpoint_for_another_env_is_refused(pretrain_dir, tmp_path):
    out = copy_run(pretrain_dir, tmp_path)
    path = out / "checkpoint" / "progress.json"
    progress = json.loads(path.read_text())
    progress["config"]["env"] = "pushing"
    path.write_text(json.dumps(progress))
    with pytest.raises(ArtifactError, match="for env 'pushing'"):
        Pretrainer(tiny(400), out).run()


@pytest.mark.parametrize("kwargs", [{"batch_size": 0}, {"buffer_size": 0}, {"train_freq": 0},
                                    {"gradient_steps": 0}, {"gamma": 1.0}, {"gamma": 0.0},
                                    {"learning_rate": 0.0}, {"n_steps": 0}])
def test_sac_config_validation(kwargs):
    with pytest.raises(ConfigError):
        SACConfig(**kwargs)


def test_n_steps_gives_sac_an_n_step_replay_buffer(tmp_path):
    from stable_baselines3.common.buffers import NStepReplayBuffer

    config = PretrainConfig(sac=SACConfig(hidden=(16, 16), n_steps=3, gamma=0.9), progress=False)
    model = Pretrainer(config, tmp_path)._new_model()
    assert isinstance(model.replay_buffer, NStepReplayBuffer)
    assert model.replay_buffer.n_steps == 3 and model.replay_buffer.gamma == pytest.approx(0.9)


def test_vectorised_envs_share_one_reward_buffer():
    config = PretrainConfig(n_envs=4, reward=RewardConfig(buffer_size=50), progress=False)
    vec = make_training_vec_env(config)
    fns = vec.get_attr("reward_fn")
    assert len(fns) == 4 and all(f is fns[0] for f in fns)
    vec.seed(0)
    vec.reset()
    vec.step(np.zeros((4, 7)))
    assert fns[0].count == 4  # one object state per env and step, all in the same buffer


@pytest.mark.parametrize("env", ["pushing", "household"])
def test_the_envs_made_safe_in_one_batch_step_as_each_alone(env):
    """Pre-training's vector env makes its envs' actions safe in one envelope call: the same observations, bit for
    bit, as SB3's own DummyVecEnv stepping each env through its own envelope (random actions at full speed, which
    meet every limit, across episode ends)."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    config = PretrainConfig(env=env, n_envs=4, progress=False)
    batched = make_training_vec_env(config)
    first = make_training_env(config)
    plain = DummyVecEnv([lambda e=e: Monitor(e) for e in
                         [first, *(make_training_env(config, first.reward_fn) for _ in range(3))]])
    assert type(batched).__name__ == "EnvelopeVecEnv" and type(plain) is DummyVecEnv
    for vec in (batched, plain):
        vec.seed(3)
    obs = [batched.reset(), plain.reset()]
    np.testing.assert_array_equal(obs[0], obs[1])
    rng = np.random.default_rng(0)
    limited = 0
    for t in range(220):  # past the 200-step episode's end
        actions = rng.uniform(-1.5, 1.5, (4, 7))
        out = [batched.step(actions), plain.step(actions)]
        for a, b in zip(out[0][:3], out[1][:3], strict=True):
            np.testing.assert_array_equal(a, b)
        sent = np.array([e.unwrapped.data.ctrl[e.unwrapped.arm_ctrl] for e in batched.envs])
        limited += int(np.any(np.abs(sent - np.clip(actions, -1.0, 1.0)) > 1e-9))
    assert limited > 50  # the envelope did act


def test_vectorised_run_checkpoints_at_its_steps_and_refuses_another_env_count(tmp_path):
    config = tiny(160, checkpoint_every=80, n_envs=4)
    Pretrainer(config, tmp_path).run()
    snaps = sorted(p.name for p in (tmp_path / "snapshots").glob("policy_*.pt"))
    assert snaps == ["policy_00000080.pt", "policy_00000160.pt"]
    model = Pretrainer(config, tmp_path).resume()
    assert model.num_timesteps == 160 and model.n_envs == 4
    assert saved_reward(tmp_path / "checkpoint")["count"] == 160
    with pytest.raises(ArtifactError, match=r"other settings \(n_envs: 4 -> 1\)"):
        Pretrainer(dataclasses.replace(config, n_envs=1), tmp_path).run()


@pytest.mark.slow
def test_pretraining_moves_the_drawer_more_than_the_random_policy(tmp_path):
    """The behaviour pre-training is for, on a small budget: the default's settings for 24k env steps."""
    from ula import data
    from ula.config import load_preset
    from ula.pipeline import coverage_edges

    config = dataclasses.replace(load_preset("default", "opening", 0).pretrain, total_steps=24_000, progress=False)
    policy = data.sac_policy(Pretrainer(config, tmp_path).run(), deterministic=True)
    env = envs.make("opening")
    edges = coverage_edges("opening")
    ours = data.coverage(data.collect("opening", [policy], 2_000, seed=seeds.rollout_episodes(0), source={}), edges)
    rand = data.coverage(data.collect("opening", [data.random_policy(env, np.random.default_rng(0))], 2_000,
                                      seed=seeds.rollout_episodes(0), source={}), edges)
    env.close()
    moving = {"ours": data.moving_share(ours), "random": data.moving_share(rand)}
    assert moving["ours"] > 5 * moving["random"], moving
    assert data.moves_through_every_bin(ours) and not data.moves_through_every_bin(rand)


@pytest.mark.slow
def test_the_method_beats_its_random_ablation_on_a_small_budget(tmp_path):
    """The whole pipeline (``ula run``'s stages) on a fifth of the default's pre-training: the decoder learned
    from pre-trained rollouts drives the drawer to its goals at least twice as closely as the one learned from a
    random policy's rollouts. Fails if the method stops learning anywhere along the way."""
    from ula import pipeline
    from ula.config import load_preset, override

    config = override(load_preset("default", "opening", 0), {
        "pretrain": {"total_steps": 32_000, "checkpoint_every": 8_000, "progress": False},
        "rollout": {"n_pairs": 6_000, "n_snapshots": 3}, "latent": {"epochs": 100}, "eval": {"n_placements": 3}})
    results = pipeline.run(config, tmp_path, preset="test")
    ours, rand = (results["methods"][m]["mean_final_error"] for m in ("ours", "random"))
    assert ours < 0.5 * rand, (ours, rand)


@pytest.mark.parametrize("kwargs", [{"total_steps": 0}, {"total_steps": -5}, {"checkpoint_every": 0},
                                    {"n_envs": 0}, {"n_envs": 3, "checkpoint_every": 100}])
def test_pretrain_config_validation(kwargs):
    with pytest.raises(ConfigError):
        PretrainConfig(**kwargs)
