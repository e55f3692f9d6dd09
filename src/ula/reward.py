"""Intrinsic reward: object-state entropy (kNN particle estimate) minus the end-effector's distance to objects.

``r(s) = log(c + ||s_O - s_O^k||) - min_o d(ee, o)``, the paper's reward. The first term is the particle
estimate of entropy of APT (Liu & Abbeel 2021): s_O^k is the k-th nearest neighbour of the current object
state among recently visited object states. Pure numpy; no environment imports.

The choices the paper leaves open (docs/method.md) are fields of :class:`RewardConfig`:

* ``mode="kth"`` (default, the paper's text and PEBBLE): distance to the k-th nearest neighbour.
  ``mode="mean"`` (APT's code): mean distance to the k nearest neighbours.
* ``k``: neighbour rank, default 5 (PEBBLE); APT's code uses 12.
* ``log_eps`` = c: keeps log away from log(0) when a state repeats. Default 1e-3 m: with c = 1 (APT's
  ``log(1 + d)``) the term is nearly flat at centimetre distances and nothing but reaching is learned.
* ``buffer_size``: how many recent object states the search covers (a FIFO of the last visited states).
  The current state is compared against the buffer *before* it is added, so it never counts as its own
  neighbour.
* ``distance_weight``: weight of the reach term (1 in the paper).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from ula.errors import ConfigError
from ula.settings import NonNegativeFloat, Positive, PositiveFloat, at_most, settings


@settings
class RewardConfig:
    """Settings of the intrinsic reward."""

    k: Positive = 5
    """Neighbour rank (kth) or count (mean)."""
    mode: Literal["kth", "mean"] = "kth"
    """'kth': distance to the k-th neighbour; 'mean': mean distance to the k nearest."""
    log_eps: PositiveFloat = 1e-3
    """c in log(c + d); must be > 0 so log(0) cannot happen."""
    buffer_size: at_most(1_000_000) = 10_000
    """Number of recent object states searched for neighbours."""
    distance_weight: NonNegativeFloat = 1.0
    """Weight of the end-effector-to-object distance term."""
    off_table_penalty: NonNegativeFloat = 0.0
    """Subtracted from the reward at every step, per object off the table (``PandaTaskEnv.off_table``): the
    affordance option. 0: the paper's reward, under which pushing things off the table is novelty like any other."""

    def __post_init__(self) -> None:
        if self.buffer_size < self.k:
            raise ConfigError(f"reward.buffer_size must be >= reward.k, got {self.buffer_size}")


def distances(query: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(B, N) Euclidean distances from each of the (B, D) queries to each of the (N, D) points.

    The squares are summed one coordinate at a time over all pairs, not pair by pair over the coordinates as
    ``np.linalg.norm(q[:, None] - p[None], axis=-1)`` does: an object state has few coordinates, and numpy's
    reduction over a short axis costs a loop per pair. Up to 7 coordinates the numbers are the same, bit for bit
    (numpy adds up to 7 terms in order; from 8 on it sums pairwise, so there the last bits may differ).
    """
    squares = np.zeros((len(query), len(points)))
    for j in range(points.shape[1]):
        diff = query[:, j, None] - points[None, :, j]
        squares += diff * diff
    return np.sqrt(squares)


def knn_distance(query: np.ndarray, points: np.ndarray, k: int, mode: str = "kth") -> np.ndarray:
    """Distance from each query to its k nearest points.

    Args:
        query: (B, D) query object states.
        points: (N, D) buffer of object states; when N < k the farthest available neighbour is used, and an
            empty buffer gives distance 0.
        k: neighbour rank / count.
        mode: 'kth' or 'mean'.

    Returns:
        (B,) distances, in the units of the states.
    """
    query = np.atleast_2d(query)
    if len(points) == 0:
        return np.zeros(len(query))
    dist = distances(query, points)
    kk = min(k, dist.shape[1])
    nearest = np.partition(dist, kk - 1, axis=1)[:, :kk]
    if mode == "kth":
        return nearest.max(axis=1)
    return nearest.mean(axis=1)


def knn_distance_in_batch(points: np.ndarray, k: int, mode: str = "kth") -> np.ndarray:
    """Distance from each point of a batch to its k nearest *other* points of the batch (self excluded).

    Args:
        points: (N, D) object states, N > k.
        k: neighbour rank / count.
        mode: 'kth' or 'mean'.

    Returns:
        (N,) distances.
    """
    dist = distances(points, points)
    np.fill_diagonal(dist, np.inf)
    kk = min(k, len(points) - 1)
    nearest = np.partition(dist, kk - 1, axis=1)[:, :kk]
    return nearest.max(axis=1) if mode == "kth" else nearest.mean(axis=1)


def entropy_term(distance: np.ndarray | float, log_eps: float) -> np.ndarray:
    """log(c + d): the particle entropy estimate of one state."""
    return np.log(log_eps + np.asarray(distance, dtype=np.float64))


class IntrinsicReward:
    """Stateful reward: keeps the FIFO of recent object states and scores each new state against it.

    Args:
        config: reward settings.
        state_dim: size of the object state the entropy is computed on.
    """

    def __init__(self, config: RewardConfig, state_dim: int) -> None:
        self.config = config
        self.buffer = np.zeros((config.buffer_size, state_dim))
        self.count = 0  # states ever added

    @property
    def filled(self) -> np.ndarray:
        """(N, D) the object states currently in the buffer."""
        return self.buffer[: min(self.count, self.config.buffer_size)]

    def __call__(self, object_state: np.ndarray, ee_to_object: float) -> tuple[float, dict[str, float]]:
        """Score one visited state, then remember it.

        Args:
            object_state: (D,) entropy part of s_O.
            ee_to_object: min_o d(ee, o), m.

        Returns:
            (reward, terms) with terms 'entropy' and 'distance' (the latter before its minus sign).
        """
        cfg = self.config
        d = knn_distance(object_state[None], self.filled, cfg.k, cfg.mode)[0] if self.count else 0.0
        entropy = float(entropy_term(d, cfg.log_eps))
        reward = entropy - cfg.distance_weight * float(ee_to_object)
        self.buffer[self.count % cfg.buffer_size] = object_state
        self.count += 1
        return reward, {"entropy": entropy, "distance": float(ee_to_object)}

    def state_dict(self) -> dict[str, np.ndarray | int]:
        return {"buffer": self.buffer.copy(), "count": self.count}

    def load_state_dict(self, state: dict) -> None:
        self.buffer[:] = state["buffer"]
        self.count = int(state["count"])
