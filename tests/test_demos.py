"""Scripted demonstrators: they really move the objects toward their goals, are seeded, carry their noise and
provenance, seed pre-training's replay buffer, and run from the CLI."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from ula import demos
from ula.cli import main
from ula.data import Dataset
from ula.errors import ArtifactError, ConfigError
from ula.pretrain import PretrainConfig, Pretrainer, SACConfig

PAIRS = 500


@functools.cache
def demo(env: str, kind: str, n: int = PAIRS, seed: int = 0, sigma: float = 0.0) -> demos.DemoDataset:
    return demos.collect_demos(env, kind, n, seed=seed, sigma=sigma)


def episodes(d: Dataset):
    """(start, end, per-step next object states) of the error variables, per episode."""
    a, b = d.layout.error_slice
    for e in np.unique(d.episode):
        m = d.episode == e
        yield d.observations[m][0, a:b], d.next_observations[m][-1, a:b], d.next_observations[m][:, a:b]


def rise_and_drop(start: np.ndarray, path: np.ndarray) -> tuple[float, float]:
    """Largest increase (over a running minimum) and decrease (under a running maximum) of a 1-D variable."""
    x = np.concatenate([start[:1], path[:, 0]])
    return float(np.max(x - np.minimum.accumulate(x))), float(np.max(np.maximum.accumulate(x) - x))


@pytest.mark.parametrize("kind", demos.KINDS)
def test_opening_demos_open_and_close_the_drawer(kind):
    moves = [rise_and_drop(start, path) for start, _, path in episodes(demo("opening", kind))]
    opened, closed = [m[0] for m in moves], [m[1] for m in moves]
    assert max(opened) > 0.10 and sum(o > 0.10 for o in opened) >= 2
    assert max(closed) > 0.10 and sum(c > 0.05 for c in closed) >= 2


@pytest.mark.parametrize("kind", demos.KINDS)
def test_scooping_demos_raise_and_lower_the_lid(kind):
    # 15 episodes: in 5 (500 pairs) the best Teleop lift is ~0.5 rad, at the threshold.
    moves = [rise_and_drop(start, path) for start, _, path in episodes(demo("scooping", kind, n=1500))]
    assert max(m[0] for m in moves) > 0.5 and max(m[1] for m in moves) > 0.3


@pytest.mark.parametrize("kind", demos.KINDS)
def test_pouring_demos_tilt_the_cup_over_the_bowl(kind):
    # Entries: lip_height, mouth_dx, mouth_dy, mouth_dz; pouring = lip below 3 cm with the mouth over the bowl.
    poured = [bool(np.any((path[:, 0] < 0.03) & (np.linalg.norm(path[:, 1:3], axis=1) < 0.05)))
              for _, _, path in episodes(demo("pouring", kind))]
    assert sum(poured) >= 3


@pytest.mark.parametrize("kind", demos.KINDS)
def test_pushing_demos_push_the_ball_toward_its_goal(kind):
    d = demo("pushing", kind)
    goals = d.source["episode_goals"]
    gains = [float(np.linalg.norm(np.array(goals[i][0]) - start) - np.linalg.norm(np.array(goals[i][0]) - end))
             for i, (start, end, _) in enumerate(episodes(d))]
    assert sum(g > 0.08 for g in gains) >= 3


@pytest.mark.parametrize("kind", demos.KINDS)
def test_reaching_demos_visit_all_three_cups(kind):
    targets = np.array([[k * 0.2, 0.0, 0.0] for k in (-1, 0, 1)])
    visited = [all(np.min(np.linalg.norm(path - t, axis=1)) < 0.03 for t in targets)
               for _, _, path in episodes(demo("reaching", kind))]
    assert sum(visited) >= 3


def test_demos_are_seeded_and_deterministic():
    a = demos.collect_demos("opening", "teleop", 150, seed=3)
    b = demos.collect_demos("opening", "teleop", 150, seed=3)
    np.testing.assert_array_equal(a.observations, b.observations)
    np.testing.assert_array_equal(a.actions, b.actions)
    assert not np.allclose(demo("opening", "teleop").observations[:150], a.observations)


def test_noise_is_added_to_the_recorded_actions_only():
    clean, noisy = demo("reaching", "teleop", 300), demo("reaching", "teleop", 300, sigma=0.1)
    np.testing.assert_array_equal(clean.observations, noisy.observations)
    assert np.std(noisy.actions - clean.actions) == pytest.approx(0.1, rel=0.15)
    assert np.all(np.abs(noisy.actions) <= 1.0 + 1e-12)  # inside the action space
    assert noisy.source["sigma"] == 0.1 and clean.source["sigma"] == 0.0


def test_source_says_kind_participants_sigma_seed_and_round_trips(tmp_path):
    d = demo("opening", "kinesthetic")
    src = d.source
    assert src["demonstrator"] == "kinesthetic" and src["seed"] == 0 and src["sigma"] == 0.0
    assert src["participant_ids"] == list(range(demos.N_PARTICIPANTS))
    assert len(src["episode_participant"]) == d.episode.max() + 1
    assert len({p["style"] for p in src["participants"]}) == demos.N_PARTICIPANTS
    path = d.save(tmp_path / "kinesthetic.h5")
    loaded = Dataset.load(path)
    np.testing.assert_array_equal(loaded.actions, d.actions)
    assert loaded.source == src and loaded.layout == d.layout


def test_kinesthetic_participants_use_different_joints():
    # Share of joint motion done by the wrist (joints 5-7), per participant: "wrist kept still" vs "wrist first".
    d = demo("reaching", "kinesthetic")
    who = np.array(d.source["episode_participant"])[d.episode]
    share = [np.abs(d.actions[who == p][:, 4:]).sum() / np.abs(d.actions[who == p]).sum() for p in (1, 2)]
    assert share[1] > 1.5 * share[0]


def test_teleop_participants_differ_slightly():
    people = demos.teleop_participants()
    assert len(people) == 7 and len({p.speed for p in people}) == 7
    assert {p.one_mode_at_a_time for p in people} == {True, False}


def test_bad_arguments_raise_config_errors():
    with pytest.raises(ConfigError, match="kind"):
        demos.collect_demos("opening", "mocap", 10, seed=0)
    with pytest.raises(ConfigError):
        demos.collect_demos("opening", "teleop", 0, seed=0)


def test_seed_dataset_fills_replay_and_reward_buffers(tmp_path):
    path = demo("reaching", "teleop", 200).save(tmp_path / "teleop.h5")
    sac = SACConfig(hidden=(16, 16), batch_size=16, learning_starts=10)
    config = PretrainConfig(env="reaching", total_steps=20, checkpoint_every=100, progress=False, sac=sac,
                            seed_dataset=str(path))
    run = Pretrainer(config, tmp_path / "pretrain")
    model = run._new_model()
    assert run.seed_replay(model, path) == 200
    buf = model.replay_buffer
    assert buf.pos == 200 and run.reward_fn.count == 200
    assert np.all(np.abs(buf.actions[:200]) <= 1.0) and np.all(np.isfinite(buf.rewards[:200]))
    assert np.all(buf.rewards[:200] < 0)  # log(c + d) < 0 at centimetre distances, minus a distance
    # Each demonstration ends as a time limit does: not a terminal state, but no n-step return crosses it.
    episode = Dataset.load(path).episode
    last_steps = [np.flatnonzero(episode == e)[-1] for e in np.unique(episode)]
    assert len(last_steps) >= 2
    assert np.array_equal(np.flatnonzero(buf.dones[:200, 0]), last_steps)
    assert np.array_equal(np.flatnonzero(buf.timeouts[:200, 0]), last_steps)
    assert Pretrainer(config, tmp_path / "run").run().exists()  # seeding inside run(), then training
    other = PretrainConfig(env="opening", total_steps=20, progress=False, sac=sac)
    with pytest.raises(ArtifactError, match="ula demos"):
        Pretrainer(other, tmp_path / "other").seed_replay(model, path)


@pytest.mark.parametrize("n_envs", [3, 8])
def test_seed_dataset_fills_every_column_of_a_vectorised_replay_buffer(tmp_path, n_envs):
    """With n envs the buffer has n columns, each a stream of its own: every demonstration transition is stored (the
    last column made up with fewer than n of the first again), each column holds one contiguous run of them, and
    every run and every demonstration ends as a time limit, so no n-step return crosses into another."""
    path = demo("reaching", "teleop", 200).save(tmp_path / "teleop.h5")
    sac = SACConfig(hidden=(16, 16), batch_size=16, learning_starts=10, n_steps=3)
    config = PretrainConfig(env="reaching", total_steps=2 * n_envs, checkpoint_every=8 * n_envs, n_envs=n_envs,
                            progress=False, sac=sac, seed_dataset=str(path))
    run = Pretrainer(config, tmp_path / "pretrain")
    model = run._new_model()
    assert run.seed_replay(model, path) == 200 and run.reward_fn.count == 200
    buf, dataset = model.replay_buffer, Dataset.load(path)
    rows = -(-200 // n_envs)
    assert buf.pos == rows
    stored = buf.observations[:rows].transpose(1, 0, 2).reshape(-1, dataset.observations.shape[1])
    index = np.arange(rows * n_envs) % 200
    np.testing.assert_array_equal(stored, dataset.observations[index])  # column j: the j-th run, in order
    ends = buf.timeouts[:rows].T.reshape(-1).astype(bool)
    demo_ends = np.append(dataset.episode[1:] != dataset.episode[:-1], True)
    assert np.all(ends[demo_ends[index]])  # every demonstration's end
    assert np.all(ends.reshape(n_envs, rows)[:, -1])  # every run's end
    assert np.array_equal(buf.dones[:rows], buf.timeouts[:rows])
    assert Pretrainer(config, tmp_path / "run").run().exists()


def test_cli_demos_writes_dataset_and_prints_coverage(tmp_path, capsys):
    assert main(["demos", "reaching", "--kind", "kinesthetic", "--pairs", "80", "--sigma", "0.01",
                 "--out", str(tmp_path)]) == 0
    assert (tmp_path / "datasets" / "kinesthetic_0.01.h5").exists()
    assert "coverage of ee_along over 80 pairs" in capsys.readouterr().out
    assert main(["demos", "opening", "--kind", "teleop", "--pairs", "0", "--out", str(tmp_path)]) == 2
