"""The intrinsic reward against hand-computed values."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from ula.errors import ConfigError, UlaError
from ula.reward import IntrinsicReward, RewardConfig, distances, entropy_term, knn_distance, knn_distance_in_batch

# 1-D buffer: distances from 0 are 1, 3, 2, 10.
POINTS = np.array([[1.0], [3.0], [-2.0], [10.0]])


@pytest.mark.parametrize("k, expected", [(1, 1.0), (2, 2.0), (3, 3.0), (4, 10.0)])
def test_knn_kth_neighbour(k, expected):
    np.testing.assert_allclose(knn_distance(np.array([[0.0]]), POINTS, k), [expected])


@pytest.mark.parametrize("k, expected", [(1, 1.0), (2, 1.5), (3, 2.0), (4, 4.0)])
def test_knn_mean_of_k_nearest(k, expected):
    np.testing.assert_allclose(knn_distance(np.array([[0.0]]), POINTS, k, mode="mean"), [expected])


def test_knn_euclidean_in_several_dimensions_and_batches():
    points = np.array([[3.0, 4.0], [1.0, 0.0], [0.0, -2.0]])
    query = np.array([[0.0, 0.0], [3.0, 4.0]])
    # From (0,0): 5, 1, 2 -> 2nd is 2. From (3,4): 0, sqrt(20), sqrt(45) -> 2nd is sqrt(20).
    np.testing.assert_allclose(knn_distance(query, points, 2), [2.0, np.sqrt(20.0)])
    # A single 1-D query is accepted.
    np.testing.assert_allclose(knn_distance(np.array([0.0, 0.0]), points, 1), [1.0])


def test_knn_with_fewer_points_than_k_uses_what_there_is():
    points = np.array([[1.0], [3.0]])
    np.testing.assert_allclose(knn_distance(np.array([[0.0]]), points, 5), [3.0])  # farthest available
    np.testing.assert_allclose(knn_distance(np.array([[0.0]]), points, 5, mode="mean"), [2.0])


def test_knn_with_an_empty_buffer_is_zero():
    out = knn_distance(np.array([[0.0], [5.0]]), np.zeros((0, 1)), 5)
    np.testing.assert_array_equal(out, [0.0, 0.0])


def test_knn_in_batch_excludes_the_point_itself():
    points = np.array([[0.0], [1.0], [3.0], [7.0]])
    np.testing.assert_allclose(knn_distance_in_batch(points, 1), [1.0, 1.0, 2.0, 4.0])
    np.testing.assert_allclose(knn_distance_in_batch(points, 2), [3.0, 2.0, 3.0, 6.0])
    np.testing.assert_allclose(knn_distance_in_batch(points, 2, mode="mean"), [2.0, 1.5, 2.5, 5.0])
    # Duplicates are other points, so their distance 0 counts; the point itself never does.
    dup = np.array([[0.0], [0.0], [4.0]])
    np.testing.assert_allclose(knn_distance_in_batch(dup, 1), [0.0, 0.0, 4.0])
    # k beyond N - 1 takes the farthest other point.
    np.testing.assert_allclose(knn_distance_in_batch(points, 10), [7.0, 6.0, 4.0, 7.0])


def test_entropy_term_is_guarded_against_log_zero():
    assert entropy_term(0.0, 1e-3) == pytest.approx(np.log(1e-3))
    assert np.isfinite(entropy_term(0.0, 1e-3))
    np.testing.assert_allclose(entropy_term(np.array([0.0, 1.0]), 1.0), [0.0, np.log(2.0)])
    np.testing.assert_allclose(entropy_term(np.array([0.05]), 1e-3), [np.log(0.051)])


def test_intrinsic_reward_scores_before_adding_then_fifo():
    reward = IntrinsicReward(RewardConfig(k=1, buffer_size=3, distance_weight=2.0, log_eps=1e-3), state_dim=1)
    eps = 1e-3
    # Empty buffer: distance 0.
    r, terms = reward(np.array([0.0]), 0.5)
    assert terms == {"entropy": pytest.approx(np.log(eps)), "distance": 0.5}
    assert r == pytest.approx(np.log(eps) - 2.0 * 0.5)
    # Scored against {0} before being added: distance 1, not 0 (it is not its own neighbour).
    r, terms = reward(np.array([1.0]), 0.0)
    assert terms["entropy"] == pytest.approx(np.log(eps + 1.0))
    assert r == pytest.approx(np.log(eps + 1.0))
    r, _ = reward(np.array([3.0]), 0.1)  # against {0, 1}: 2
    assert r == pytest.approx(np.log(eps + 2.0) - 0.2)
    r, _ = reward(np.array([10.0]), 0.0)  # against {0, 1, 3}: 7; then 10 overwrites the oldest (0)
    assert r == pytest.approx(np.log(eps + 7.0))
    assert reward.count == 4
    np.testing.assert_array_equal(np.sort(reward.filled[:, 0]), [1.0, 3.0, 10.0])
    r, _ = reward(np.array([-1.0]), 0.0)  # against {10, 1, 3}: 2 (it would be 1 had 0 survived)
    assert r == pytest.approx(np.log(eps + 2.0))


def test_intrinsic_reward_repeated_state_is_finite():
    reward = IntrinsicReward(RewardConfig(k=1, buffer_size=10), state_dim=2)
    for _ in range(5):
        r, terms = reward(np.array([0.1, 0.2]), 0.0)
        assert np.isfinite(r)
    assert terms["entropy"] == pytest.approx(np.log(1e-3))


def test_intrinsic_reward_mean_mode_and_partial_buffer():
    reward = IntrinsicReward(RewardConfig(k=3, mode="mean", buffer_size=10, log_eps=1.0), state_dim=1)
    reward(np.array([0.0]), 0.0)
    reward(np.array([2.0]), 0.0)
    r, _ = reward(np.array([1.0]), 0.0)  # two points, k = 3: mean of 1 and 1
    assert r == pytest.approx(np.log(2.0))


def test_intrinsic_reward_state_dict_round_trip():
    cfg = RewardConfig(k=2, buffer_size=5)
    a = IntrinsicReward(cfg, state_dim=1)
    for x in (0.0, 0.3, 0.1, 0.7, 0.2, 0.9, 0.4):
        a(np.array([x]), 0.0)
    b = IntrinsicReward(cfg, state_dim=1)
    b.load_state_dict(a.state_dict())
    assert b.count == a.count == 7
    assert a(np.array([0.5]), 0.1) == b(np.array([0.5]), 0.1)


@pytest.mark.parametrize("kwargs", [
    {"mode": "median"},
    {"k": 0},
    {"k": -3},
    {"log_eps": 0.0},
    {"log_eps": -1e-3},
    {"log_eps": float("nan")},
    {"k": 10, "buffer_size": 5},
])
def test_reward_config_validation(kwargs):
    with pytest.raises(ConfigError):
        RewardConfig(**kwargs)


def test_reward_config_defaults_and_error_root():
    cfg = RewardConfig()
    assert (cfg.k, cfg.mode, cfg.log_eps, cfg.distance_weight) == (5, "kth", 1e-3, 1.0)
    assert issubclass(ConfigError, UlaError)


def test_reward_module_imports_no_environment():
    code = "import sys, ula.reward; bad = [m for m in sys.modules if m.startswith(('ula.envs', 'mujoco'))]; print(bad)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize("dim", [1, 2, 3, 4, 7, 8, 9])
def test_distances_are_numpys_norm(dim):
    """Bit for bit up to 7 coordinates (the built-in scenes but Household), to float precision beyond."""
    rng = np.random.default_rng(dim)
    query, points = rng.normal(size=(3, dim)), rng.normal(size=(2_000, dim))
    reference = np.linalg.norm(query[:, None, :] - points[None, :, :], axis=-1)
    if dim <= 7:
        assert np.array_equal(distances(query, points), reference)
    else:
        np.testing.assert_allclose(distances(query, points), reference, rtol=1e-14)
