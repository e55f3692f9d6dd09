"""The safety envelope (ula.envs.envelope): batched, the same as teleop's safety layer, and on the simulated arm."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ula import decoders, envs
from ula.envs import robot
from ula.envs.arm import ArmKinematics
from ula.envs.envelope import LIMITS, Envelope, EnvelopeConfig
from ula.errors import ConfigError
from ula.teleop.backend import SimBackend
from ula.teleop.ee_control import EndEffectorMapping
from ula.teleop.safety import SafetyConfig, SafetyLayer

FLOOR = robot.WORKSPACE_MIN[2]


def random_rows(n: int, seed: int) -> tuple[np.ndarray, ...]:
    """Commands, joints (some at or near their limits), previous commands, and the hands and Jacobians of the
    joints (some hands put outside the box)."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.Q_MIN, robot.Q_MAX, (n, 7))
    edge, high = rng.random((n, 7)) < 0.1, rng.random((n, 7)) < 0.5
    q = np.where(edge & high, robot.Q_MAX, np.where(edge, robot.Q_MIN, q))
    qd = rng.normal(0.0, 1.5, (n, 7))
    prev = rng.uniform(-1, 1, (n, 7))
    ee, jac = robot.fingertip_kinematics(q)
    ee = ee + rng.normal(0.0, 0.05, (n, 3)) * (rng.random((n, 1)) < 0.3)
    return qd, q, prev, ee, jac


def test_a_batch_is_its_rows_one_at_a_time_as_teleop_filters_them():
    qd, q, prev, ee, jac = random_rows(300, seed=0)
    envelope = Envelope()
    batch, acted = envelope.filter(qd, q, prev, 0.02, ee, jac)
    assert acted[:, 1:].any(axis=0).all()  # every limit acted somewhere
    for i in range(len(q)):
        layer = SafetyLayer(SafetyConfig())
        layer.prev = prev[i].copy()
        out, names = layer.filter(qd[i], q[i], ee[i], jac[i], 0.02)
        np.testing.assert_allclose(out, batch[i], rtol=0, atol=1e-12)
        assert names == tuple(n for n, hit in zip(LIMITS, acted[i], strict=True) if hit)
        row, _ = envelope.filter(qd[i:i + 1], q[i:i + 1], prev[i:i + 1], 0.02, ee[i:i + 1], jac[i:i + 1])
        np.testing.assert_allclose(row[0], batch[i], rtol=0, atol=1e-12)


def test_non_finite_rows_stop_and_the_others_do_not_notice():
    qd, q, prev, ee, jac = random_rows(6, seed=1)
    clean, _ = Envelope().filter(qd, q, prev, 0.1, ee, jac)
    qd[1, 3], q[2, 0], ee[3, 1], jac[4, 2, 5] = np.nan, np.inf, -np.inf, np.nan
    out, acted = Envelope().filter(qd, q, prev, 0.1, ee, jac)
    assert np.array_equal(out[1:5], np.zeros((4, 7))) and acted[1:5, 0].all() and not acted[[0, 5], 0].any()
    np.testing.assert_array_equal(out[[0, 5]], clean[[0, 5]])
    assert np.array_equal(Envelope().filter(np.zeros((2, 6)), q[:2], prev[:2], 0.1)[0], np.zeros((2, 7)))


def test_without_a_hand_given_the_envelope_reads_it_from_the_joints():
    qd, q, prev, _, _ = random_rows(20, seed=2)
    env = envs.make("pushing").unwrapped
    kin = ArmKinematics(env)
    ee, jac = [], []
    for row in q:
        ee.append(kin.fk(row)[0])
        jac.append(kin.jacobian(kin.scratch)[:3])
    given, _ = Envelope().filter(qd, q, prev, 0.1, np.array(ee), np.array(jac))
    read, _ = Envelope().filter(qd, q, prev, 0.1)
    # The two kinematics agree to 1e-15. Step 6's nearly undamped solve (and its exact test of which joints a limit
    # holds) can magnify that on a row pressed against a wall and a joint limit at once: commands agree to 1e-3 rad/s.
    np.testing.assert_allclose(read, given, rtol=0, atol=1e-3)


def press_down(env, steps: int, speed: float = 0.3) -> float:
    """Hold a resolved-rate command straight down (the hand pointing down, as end-effector mode does); the
    lowest fingertip centre reached."""
    base = env.unwrapped
    kin, low = ArmKinematics(base), np.inf
    for _ in range(steps):
        env.step(kin.resolved_rate(np.array([0.0, 0.0, -speed, 0.0, 0.0, 0.0])))
        low = min(low, base.ee_position()[2])
    return low


@pytest.mark.parametrize("name", ["pushing", "opening", "reaching"])
def test_an_env_with_the_envelope_keeps_the_hand_above_the_floor(name):
    """On the simulated arm at the env's 10 Hz: pressed straight down at 0.3 m/s until just before joint 6 nears its
    limit, and driven by held random joint velocities (exploration), the fingertip centre stays at or above the
    box's floor within 2 mm; without the envelope the press takes it far below. (Pressed on at 10 Hz, the hand dips
    4 mm below the floor where joint 6 stops at its limit, and in Opening the drawer's handle pushes it down:
    docs/results/envelope.)"""
    plain, guarded = envs.make(name, envelope=False), envs.make(name)
    for env in (plain, guarded):
        env.reset(seed=0)
    assert press_down(plain, 14) < FLOOR - 0.01
    assert press_down(guarded, 14) >= FLOOR - 0.002
    rng, low = np.random.default_rng(0), np.inf
    for episode in range(3):
        guarded.reset(seed=episode)
        for t in range(100):
            if t % 5 == 0:
                action = rng.uniform(-1.0, 1.0, 7)
            guarded.step(action)
            low = min(low, guarded.unwrapped.ee_position()[2])
    assert low >= FLOOR - 0.002


@pytest.mark.parametrize("name", ["pushing", "opening", "household"])
def test_end_effector_mode_held_down_keeps_the_hand_above_the_floor(name):
    """End-effector mode with the stick held fully down for 10 s, through teleoperation's safety layer on the
    simulated arm at the loop's 50 Hz: the fingertip centre stays at or above the floor within 2 mm. (In Reaching
    the middle cup stands under the hand, and the hand pressed into it goes below: docs/results/envelope.)"""
    env = envs.make(name).unwrapped
    backend, mapping, layer, low = SimBackend(env, seed=0), EndEffectorMapping(), SafetyLayer(), np.inf
    mapping.toggle()  # linear-z: the stick's vertical axis is the hand's vertical velocity
    for _ in range(500):
        state = backend.state()
        sent, _ = layer.filter(mapping.command(np.array([0.0, -1.0]), state), state.q, state.ee, state.jac[:3], 0.02)
        backend.send(sent)
        backend.advance(0.02)
        low = min(low, env.ee_position()[2])
    assert low >= FLOOR - 0.002


@pytest.mark.parametrize("name", ["pushing", "opening"])
def test_a_shipped_decoder_held_at_full_deflection_keeps_the_hand_above_the_floor(name):
    """Each of a shipped decoder's full deflections (the ends of its 1-D stick, or the 2-D stick's corners and
    axes) held for 10 s in the env, from three resets: the fingertip centre stays at or above the floor within
    2 mm; without the envelope the same holds take it more than 1 cm below. (Scooping's lid, closing on the hand,
    pushes it 11 mm below: docs/results/envelope.)"""
    lows = {}
    for envelope in (True, False):
        env = envs.make(name, envelope=envelope)
        decoder = decoders.load(decoders.bundled(env.spec.id))
        corners = [np.array(z, dtype=float) for z in itertools.product((-1.0, 0.0, 1.0), repeat=decoder.latent_dim)
                   if np.abs(z).max() == 1.0]
        low = np.inf
        for z in corners:
            for seed in range(3):
                obs, _ = env.reset(seed=seed)
                for _ in range(100):
                    obs, *_ = env.step(decoder(z[None], obs[None])[0])
                    low = min(low, env.unwrapped.ee_position()[2])
        lows[envelope] = low
    assert lows[True] >= FLOOR - 0.002 and lows[False] < FLOOR - 0.01


def test_an_env_gives_each_state_of_a_batch_what_it_gives_that_state_alone():
    """The simulated human's look-ahead steps many copies of the state through ``PandaTaskEnv.commands`` at once;
    with the envelope each row must be bit for bit what the env's own step sends for that state."""
    base = envs.make("pushing", envelope=True).unwrapped
    qd, q, prev, _, _ = random_rows(40, seed=5)
    moving = np.random.default_rng(6).normal(0.0, 0.5, (40, 7))
    setpoints = q + 0.01
    sent, points = base.commands(qd, q, setpoints, prev, moving)
    for i in range(len(q)):
        one, point = base.commands(qd[i:i + 1], q[i:i + 1], setpoints[i:i + 1], prev[i:i + 1], moving[i:i + 1])
        np.testing.assert_array_equal(one[0], sent[i])
        np.testing.assert_array_equal(point[0], points[i])


def test_the_envelope_config_refuses_an_empty_box():
    with pytest.raises(ConfigError, match="empty"):
        EnvelopeConfig(workspace_min=(0.5, 0.0, 0.0), workspace_max=(0.4, 1.0, 1.0))


def test_the_commands_sent_untouched_are_those_every_limit_leaves_as_they_are():
    """The shortcut for rows far from every limit gives what the limits' steps give them: the command itself."""
    qd, q, prev, ee, jac = random_rows(400, seed=7)
    qd = qd * 0.05
    prev = qd + np.random.default_rng(8).normal(0.0, 0.5, qd.shape)
    envelope = Envelope()
    calm = envelope._untouched(qd, q, prev, 0.1, ee, jac)
    assert 20 < calm.sum() < 350
    limited, acted = envelope._limit(qd, q, prev, 0.1, ee, jac)
    np.testing.assert_array_equal(limited[calm], qd[calm])
    assert not acted[calm].any() and acted[~calm].any(axis=1).all()
