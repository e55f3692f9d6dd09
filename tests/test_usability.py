"""Held-input usability (ula.usability): the rules on synthetic trajectories, and the holds on hand-built decoders."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ula import envs
from ula.errors import ConfigError, EnvironmentSpecError, UlaError
from ula.usability import (
    Holds,
    ObjectVariable,
    UsabilityConfig,
    assignment,
    circular_median,
    end_of,
    inputs,
    judge,
    majority,
    measure,
    motion,
    reversal,
    scaling,
)

CONFIG = UsabilityConfig(resets=2)
DRAWER = ObjectVariable("opening", (7,), 0.0, 0.25, ("closes", "opens"))
T = 100


def ramp(x0: float, v: float, steps: int = T, low: float = 0.0, high: float = 0.25) -> np.ndarray:
    """x0 moving at ``v`` per step, clipped to the range."""
    return np.clip(x0 + v * np.arange(steps + 1), low, high)


def holds_1d(speed, starts=(0.0, 0.125), half=0.5, stuck=False) -> Holds:
    """Trajectories of a drawer under inputs +1, -1, +h, -h whose velocity is ``speed(z, reset)`` per step; the
    reversal holds -z from the mid-hold state (``stuck``: the drawer no longer moves then)."""
    z = inputs(1, half)[:, 0]
    x = np.empty((len(starts), 4, T + 1, 1))
    back = np.empty((len(starts), 4, T // 2 + 1, 1))
    for i, x0 in enumerate(starts):
        for j, zj in enumerate(z):
            x[i, j, :, 0] = ramp(x0, speed(zj, i))
            back[i, j, :, 0] = ramp(x[i, j, T // 2, 0], 0.0 if stuck else speed(-zj, i), T // 2)
    return Holds(inputs(1, half), x, back, [{"placement": {}, "start": {}} for _ in starts])


def test_rule_functions_on_arrays():
    assert motion([0.002, -0.002, 0.01, -0.01], 0.0025).tolist() == [0, 0, 1, -1]
    assert end_of([0.0, 0.083, 0.084, 0.166, 0.167, 0.25], 0.0, 0.25, 1 / 3).tolist() == [-1, -1, 0, 0, 1, 1]
    assert assignment([1, -1, 1, 0], [-1, 1, 1, -1]).tolist() == [1, -1, 0, 0]
    assert majority([1, 1, -1, 0]) == 1 and majority([-1, 0]) == -1 and majority([0, 0]) == 0
    assert majority([1, -1]) == 1  # a tie goes to +1: either way the same share is consistent
    # Scaling: half moves the same way and no further; nothing judged where full deflection does not move.
    judged, ok = scaling(np.zeros(4), np.array([0.2, 0.2, 0.2, 0.0]), np.array([0.1, 0.25, -0.1, 0.1]), 0.0025)
    assert judged.tolist() == [True, True, True, False] and ok.tolist() == [True, False, False, False]
    # Reversal: back by at least half of the change, along it (1-D and 2-D).
    judged, ok = reversal(np.zeros(3), np.array([0.1, 0.1, 0.001]), np.array([0.05, 0.06, 0.0]), 0.0025, 0.5)
    assert judged.tolist() == [True, True, False] and ok.tolist() == [True, False, False]
    judged, ok = reversal(np.zeros((2, 2)), np.array([[0.1, 0.0], [0.1, 0.0]]), np.array([[0.0, 0.2], [0.1, -0.2]]),
                          0.005, 0.5)
    assert judged.tolist() == [True, True] and ok.tolist() == [True, False]  # sideways is not back
    # The circular median does not split at +-pi.
    assert abs(abs(circular_median(np.array([math.pi - 0.1, -math.pi + 0.1, math.pi]))) - math.pi) < 1e-9


def test_a_decoder_that_does_nothing_scores_zero():
    r = judge(holds_1d(lambda z, i: 0.0), DRAWER, CONFIG)
    assert r.consistent == r.scaling == r.reversible == 0.0
    assert r.assignment.startswith("none") and set(r.per_direction.values()) == {0.0}


def test_a_linear_decoder_is_consistent_scales_and_reverses():
    r = judge(holds_1d(lambda z, i: 0.005 * z), DRAWER, CONFIG)
    assert r.consistent == r.scaling == r.reversible == 1.0
    assert r.assignment.startswith("+1 opens, -1 closes (2 : 0")
    assert r.per_direction == {"+1": 1.0, "-1": 1.0, "+0.5": 1.0, "-0.5": 1.0}
    flipped = judge(holds_1d(lambda z, i: -0.005 * z), DRAWER, CONFIG)
    assert flipped.consistent == 1.0 and flipped.assignment.startswith("+1 closes, -1 opens")


def test_the_assignment_is_the_majority_s_and_a_flipped_reset_is_inconsistent():
    r = judge(holds_1d(lambda z, i: 0.005 * z * (-1 if i == 2 else 1), starts=(0.0, 0.125, 0.125)), DRAWER, CONFIG)
    assert r.assignment.startswith("+1 opens") and r.consistent == pytest.approx(2 / 3)
    assert [rec["consistent"] for rec in r.records] == [True, True, False]


def test_a_folded_axis_is_not_consistent():
    # Both signs close the drawer; only the half deflection opens it (the shipped Opening decoder's pattern).
    r = judge(holds_1d(lambda z, i: 0.005 if z == 0.5 else -0.005, starts=(0.125, 0.125)), DRAWER, CONFIG)
    assert r.consistent == 0.0 and r.assignment.startswith("none")
    assert r.scaling == 0.0  # +0.5 opens where +1 closes


def test_half_deflection_that_goes_further_fails_scaling():
    r = judge(holds_1d(lambda z, i: 0.0003 * np.sign(z) if abs(z) == 1 else 0.002 * np.sign(z)), DRAWER, CONFIG)
    assert r.scaling == 0.0 and r.consistent == 0.0  # full deflection never gets near an end either


def test_an_irreversible_decoder_fails_reversibility_only():
    r = judge(holds_1d(lambda z, i: 0.005 * z, stuck=True), DRAWER, CONFIG)
    assert r.consistent == r.scaling == 1.0 and r.reversible == 0.0


def test_pouring_counts_the_majority_tilting_sign_past_the_threshold():
    cup = ObjectVariable("tilt", (14,), 0.0, math.pi, ("keeps upright", "tilts"), pour=math.pi / 2, goal_tilt=1.9)
    n = 4
    x = np.zeros((n, 4, T + 1, 1))
    x[:, 1, :, 0] = np.linspace(0.0, 2.2, T + 1)  # -1 tilts to 2.2 rad (past pouring, the goal and 2/3 pi)
    x[3, 1, :, 0] = np.linspace(0.0, 1.0, T + 1)  # ... except at one reset
    back = np.repeat(x[:, :, T // 2:T // 2 + 1], T // 2 + 1, axis=2)
    r = judge(Holds(inputs(1), x, back, [{"placement": {}, "start": {}}] * n), cup, CONFIG)
    assert r.pours == 0.75 and r.to_goal_tilt == 0.75 and r.pours_other == 0.0 and "pours with -1" in r.assignment
    assert r.consistent == 0.75 and r.assignment.startswith("+1 keeps upright, -1 tilts")


def test_2d_directions_opposites_and_scaling():
    ball = ObjectVariable("ball_x, ball_y", (7, 8), 0.3, 0.8, ("lowers ball_x", "raises ball_x"))
    rng = np.random.default_rng(0)
    n = 6
    full = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    x = np.zeros((n, 8, T + 1, 2))
    steps = np.linspace(0.0, 1.0, T + 1)[:, None]
    for i in range(n):
        turn = rng.uniform(-0.3, 0.3)  # each reset's directions turned by up to 17 deg
        rot = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
        for j in range(8):
            x[i, j] = 0.5 + steps * (0.1 if j < 4 else 0.05) * (rot @ full[j % 4])
    x[5, 2] = x[5, 0]  # at one reset (0,+1) moves the ball like (+1,0)
    x[4, 7] = 0.5  # at another the half of (0,-1) does nothing
    back = np.repeat(x[:, :, T // 2:T // 2 + 1], T // 2 + 1, axis=2)
    r = judge(Holds(np.concatenate([full, 0.5 * full]), x, back, [{"placement": {}, "start": {}}] * n), ball, CONFIG)
    assert r.per_direction == {"(+1,0)": 1.0, "(-1,0)": 1.0, "(0,+1)": pytest.approx(5 / 6), "(0,-1)": 1.0}
    assert r.opposite == {"1": 1.0, "2": pytest.approx(5 / 6)}
    assert r.consistent == pytest.approx(5 / 6) and r.scaling == pytest.approx(4 / 6)
    assert r.reversible == 0.0  # nothing came back
    assert abs(r.directions_deg["(+1,0)"] - 0.0) < 20 or abs(r.directions_deg["(+1,0)"] - 360) < 20


def _linear_decoder(decoder_factory, env, velocity):
    """A decoder whose output is a fixed joint velocity times z (the same motion everywhere)."""
    decoder = decoder_factory(env, hidden=(), deadband=0.05)
    with torch.no_grad():
        layer = decoder.net.decoder[-1]
        layer.weight.zero_()
        layer.bias.zero_()
        layer.weight[:, 0] = torch.as_tensor(velocity, dtype=torch.float32)
    return decoder


def test_holds_on_an_env_a_base_turning_decoder_moves_the_hand_along_the_cups(decoder_factory):
    env = envs.make("reaching")
    decoder = _linear_decoder(decoder_factory, env, [0.3, 0, 0, 0, 0, 0, 0])  # joint 1: the hand swings sideways
    env.close()
    r = measure("reaching", decoder, UsabilityConfig(resets=2, hold_s=3.0))
    assert r.n_resets == 2 and r.holds.x.shape == (2, 4, 31, 1) and r.holds.back.shape == (2, 4, 16, 1)
    assert np.array_equal(r.holds.back[:, :, 0], r.holds.x[:, :, 15])  # the reversal starts at the mid-hold state
    assert r.consistent == r.scaling == r.reversible == 1.0
    assert r.assignment.startswith("+1 goes to cup 3")


def test_a_zero_decoder_on_the_drawer_scores_zero(decoder_factory, opening_env):
    decoder = decoder_factory(opening_env, zero=True)
    r = measure("opening", decoder, UsabilityConfig(resets=2, hold_s=1.0))
    assert r.n_resets == 2 and [rec["start"] for rec in r.records] == [{"opening": 0.0}, {"opening": 0.125}]
    assert r.consistent == r.scaling == r.reversible == 0.0 and r.assignment.startswith("none")


def test_settings_are_checked():
    with pytest.raises(ConfigError, match="hold_s"):
        UsabilityConfig(hold_s=0.3).steps(0.1)
    with pytest.raises(ConfigError):
        UsabilityConfig(resets=0)
    assert issubclass(ConfigError, UlaError)


def test_a_task_without_a_variable_to_judge_is_refused():
    env = envs.make("household")  # 2-D latent, one error entry (the bowl's y)
    with pytest.raises(EnvironmentSpecError, match="two error entries"):
        ObjectVariable.of(env.unwrapped)
    env.close()
