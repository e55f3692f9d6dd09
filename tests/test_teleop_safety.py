"""Safety layer, watchdog, stick processing, end-effector control, logs and metrics (no device, no viewer)."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis.extra.numpy import arrays as st_arrays
from hypothesis.strategies import floats as st_floats
from hypothesis.strategies import sampled_from as st_sampled

from ula import envs
from ula.envs import arm, robot
from ula.errors import ArtifactError, ConfigError
from ula.teleop.backend import SimBackend
from ula.teleop.devices import InputSample, StickConfig, apply_stick
from ula.teleop.ee_control import EEConfig, EndEffectorMapping, stick_to_twist
from ula.teleop.metrics import format_table, metrics_of_logs, session_metrics
from ula.teleop.safety import SafetyConfig, SafetyLayer, Watchdog
from ula.teleop.session_log import CutLogWarning, SessionLog, read_log

DT = 0.02


def _twist_to_qd(jac, twist, q, cfg: EEConfig):
    """The end-effector baseline's resolved rate with its settings."""
    return arm.twist_to_joint_velocity(jac, twist, q, cfg.dt, cfg.damping, cfg.limit_margin)


@pytest.fixture(scope="module")
def backend() -> SimBackend:
    return SimBackend(envs.make("opening").unwrapped, {"placement": {"x": 0.66, "y": 0.0, "yaw": 0.0}}, seed=0)


# ----- stick -----
def test_deadband_zeroes_small_inputs_and_keeps_large_ones():
    cfg = StickConfig(deadband=0.1)
    assert np.array_equal(apply_stick(np.array([0.05, -0.08]), cfg), np.zeros(2))
    assert np.allclose(apply_stick(np.array([0.0, 0.5]), cfg), [0.0, 0.5])
    resc = StickConfig(deadband=0.2, rescale=True)
    assert np.allclose(apply_stick(np.array([0.0, 0.6]), resc), [0.0, 0.5])  # (0.6 - 0.2) / 0.8
    assert np.allclose(apply_stick(np.array([1.0, 0.0]), StickConfig(scale=0.5)), [0.5, 0.0])
    assert np.array_equal(apply_stick(np.array([np.nan, np.inf]), cfg), np.zeros(2))
    with pytest.raises(ConfigError):
        StickConfig(deadband=1.0)


# ----- safety layer, hand-computed cases -----
def test_velocity_and_acceleration_limits(backend):
    st = backend.state()
    layer = SafetyLayer(SafetyConfig(max_joint_speed=1.0))
    out, acted = layer.filter(np.full(7, 50.0), st.q, st.ee, st.jac[:3], DT)
    # From rest, the first command can only reach QDD_MAX * dt per joint (e.g. joint 2: 7.5 * 0.02 = 0.15).
    assert np.all(np.abs(out) <= robot.QDD_MAX * DT + 1e-12)
    assert "velocity" in acted and "acceleration" in acted
    for _ in range(200):
        out, _ = layer.filter(np.full(7, 50.0), st.q, st.ee, st.jac[:3], DT)
    assert np.all(np.abs(out) <= 1.0 + 1e-12)


def test_nonfinite_command_or_state_stops(backend):
    st = backend.state()
    layer = SafetyLayer()
    layer.filter(np.full(7, 0.1), st.q, st.ee, st.jac[:3], DT)
    for bad in (np.full(7, np.nan), np.array([0, 0, np.inf, 0, 0, 0, 0.0]), np.zeros(6)):
        out, acted = layer.filter(bad, st.q, st.ee, st.jac[:3], DT)
        assert np.array_equal(out, np.zeros(7)) and acted == ("nonfinite",)
    out, acted = layer.filter(np.zeros(7), st.q * np.nan, st.ee, st.jac[:3], DT)
    assert acted == ("nonfinite",)


def test_joint_limits_are_never_crossed():
    layer = SafetyLayer(SafetyConfig(workspace_min=(-9, -9, -9), workspace_max=(9, 9, 9)))
    q = robot.Q_MAX - 0.001
    layer.prev = np.full(7, 1.0)
    out, acted = layer.filter(np.full(7, 1.0), q, np.zeros(3), np.zeros((3, 7)), DT)
    assert np.all(q + out * DT <= robot.Q_MAX + 1e-12) and "position" in acted
    out, _ = layer.filter(np.full(7, -1.0), q, np.zeros(3), np.zeros((3, 7)), DT)
    assert np.all(out < 0)  # moving away from the limit is allowed


def test_workspace_box_blocks_outward_motion_only(backend):
    st = backend.state()
    lo = st.ee - np.array([0.3, 0.3, 0.001])  # floor 1 mm below the hand
    layer = SafetyLayer(SafetyConfig(workspace_min=tuple(lo), workspace_max=tuple(st.ee + 0.3)))
    down = _twist_to_qd(st.jac, np.array([0.05, 0.0, -0.2, 0, 0, 0]), st.q, EEConfig())
    for _ in range(30):  # let the acceleration ramp settle
        out, acted = layer.filter(down, st.q, st.ee, st.jac[:3], DT)
    v = st.jac[:3] @ out
    assert st.ee[2] + v[2] * DT >= lo[2] - 1e-9 and "workspace" in acted
    assert v[0] > 0.02  # the motion along the floor survives


@pytest.mark.parametrize("below", [0.0, 1e-5])
def test_a_hand_on_the_box_floor_still_moves_along_it(backend, below):
    """On the floor of the box (or a hair under it, as the physics leaves a hand pressed down), a push along the
    table with a slight downward part moves the hand along the floor: only the outward part is removed. A
    uniform scaling of the whole command would stop the arm there."""
    st = backend.state()
    lo = st.ee - np.array([0.3, 0.3, -below])  # the floor at the hand, or just above it
    layer = SafetyLayer(SafetyConfig(workspace_min=tuple(lo), workspace_max=tuple(st.ee + 0.3)))
    along = _twist_to_qd(st.jac, np.array([0.05, 0.0, -0.01, 0, 0, 0]), st.q, EEConfig())
    for _ in range(30):  # let the acceleration ramp settle
        out, acted = layer.filter(along, st.q, st.ee, st.jac[:3], DT)
        v = st.jac[:3] @ out
        assert v[2] >= 0.0  # never further out
    assert "workspace" in acted and v[0] > 0.02  # the motion along the floor survives


def test_on_the_floor_with_a_joint_at_its_limit_the_other_joints_carry_the_hand_along(backend):
    """The same with a joint pinned at its limit (as a decoder drives the wrist to it): the outward part is removed
    with the joints still free to move, and the hand keeps moving along the floor."""
    st = backend.state()
    q = st.q.copy()
    q[5] = robot.Q_MAX[5]  # the wrist at its upper limit
    lo = st.ee - np.array([0.3, 0.3, 0.0])
    layer = SafetyLayer(SafetyConfig(workspace_min=tuple(lo), workspace_max=tuple(st.ee + 0.3)))
    along = _twist_to_qd(st.jac, np.array([0.05, 0.0, -0.01, 0, 0, 0]), st.q, EEConfig())
    along[5] = 0.5  # and the command pushes it further
    for _ in range(30):
        out, acted = layer.filter(along, q, st.ee, st.jac[:3], DT)
        v = st.jac[:3] @ out
        assert v[2] >= 0.0 and out[5] <= 0.0
    assert {"workspace", "position"} <= set(acted) and v[0] > 0.02


def hand_at(model: mujoco.MjModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """End-effector position (3,) and position Jacobian (3, 7) of the arm at joint positions ``q``."""
    d = mujoco.MjData(model)
    d.qpos[[model.joint(n).qposadr[0] for n in robot.JOINT_NAMES]] = q
    mujoco.mj_kinematics(model, d)
    mujoco.mj_comPos(model, d)
    site = model.site("ee").id
    jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, d, jp, jr, site)
    return d.site_xpos[site].copy(), jp[:, [model.joint(n).dofadr[0] for n in robot.JOINT_NAMES]]


def assert_within_limits(outs: np.ndarray, q: np.ndarray, ee: np.ndarray, jac: np.ndarray, layer: SafetyLayer):
    """Commands (n, 7) sent from joint positions ``q``: finite, within the speed limit, never across a joint limit
    (past one, only back toward the range), and the predicted hand in the box or not moving further out."""
    assert np.all(np.isfinite(outs))
    assert np.all(np.abs(outs) <= layer.qd_limit + 1e-12)
    inside = (q >= robot.Q_MIN) & (q <= robot.Q_MAX)
    nxt = q + outs * DT
    assert np.all(nxt[:, inside] <= robot.Q_MAX[inside] + 1e-9)
    assert np.all(nxt[:, inside] >= robot.Q_MIN[inside] - 1e-9)
    assert np.all(outs[:, q > robot.Q_MAX] <= 0) and np.all(outs[:, q < robot.Q_MIN] >= 0)
    v = outs @ jac.T
    pred = ee + v * DT
    assert np.all((pred >= layer.box_lo - 1e-9) | (v >= -1e-12))
    assert np.all((pred <= layer.box_hi + 1e-9) | (v <= 1e-12))


def test_fuzz_1e5_commands_never_exceed_a_limit(backend):
    """10^5 random, huge and non-finite commands from random joint states: every output respects every limit."""
    rng = np.random.default_rng(0)
    layer = SafetyLayer(SafetyConfig())
    n_states, per_state = 200, 500
    checked = 0
    for _ in range(n_states):
        # Mostly inside the limits, some exactly at or a little past them (a real arm can overshoot).
        q = rng.uniform(robot.Q_MIN - 0.01, robot.Q_MAX + 0.01)
        pos, jac = hand_at(backend.model, q)
        scales = 10.0 ** rng.uniform(-2, 30, per_state)
        cmds = rng.standard_normal((per_state, 7)) * scales[:, None]
        bad = rng.random((per_state, 7))
        cmds[bad < 0.02] = np.nan
        cmds[(bad >= 0.02) & (bad < 0.03)] = np.inf
        cmds[(bad >= 0.03) & (bad < 0.04)] = -np.inf
        outs, prevs, free = np.empty((per_state, 7)), np.empty((per_state, 7)), np.zeros(per_state, bool)
        for i, cmd in enumerate(cmds):
            prevs[i] = layer.prev
            outs[i], acted = layer.filter(cmd, q, pos, jac, DT)
            free[i] = acted != ("nonfinite",) and "position" not in acted and "workspace" not in acted
        assert_within_limits(outs, q, pos, jac, layer)
        # Acceleration: within the ramp unless it is a stop, or position / workspace had to brake harder.
        assert np.all(np.abs(outs[free] - prevs[free]) <= layer.qdd_limit * DT + 1e-9)
        checked += per_state
    assert checked == n_states * per_state == 100_000


finite_or_not = st_floats(allow_nan=True, allow_infinity=True, allow_subnormal=True)


@settings(max_examples=300, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(raw=st_arrays(np.float64, st_sampled((0, 1, 2, 3)), elements=finite_or_not),
       q_frac=st_arrays(np.float64, 7, elements=st_floats(-0.02, 1.02)),
       objects=st_arrays(np.float64, 4, elements=finite_or_not),  # Opening: opening, handle x y z
       prev=st_arrays(np.float64, 7, elements=st_floats(-3, 3)))
def test_any_stick_reading_through_decoder_and_safety_layer_respects_every_limit(backend, decoder_factory, raw,
                                                                                 q_frac, objects, prev):
    """The path a person's input takes (stick, decoder, safety layer) on any reading, joint state near or past the
    limits, and object state: no command beyond a velocity, position or workspace limit; a wrong-shaped reading
    is refused before the decoder. ``benchmarks/fuzz_safety.py`` runs 10^6 of these."""
    decoder = decoder_factory(backend.env, scale=1e6)  # saturating outputs
    q = robot.Q_MIN + q_frac * (robot.Q_MAX - robot.Q_MIN)
    ee, jac = hand_at(backend.model, q)
    layer = SafetyLayer(SafetyConfig())
    layer.prev = np.clip(prev, -layer.qd_limit, layer.qd_limit)
    if raw.shape != (2,):
        with pytest.raises(ValueError):
            apply_stick(raw, StickConfig())
        return
    u = apply_stick(raw, StickConfig())
    qd = decoder(u[1:2][None], np.concatenate([q, objects])[None])[0]
    out, _ = layer.filter(qd, q, ee, jac, DT)
    assert out.shape == (7,)
    assert_within_limits(out[None], q, ee, jac, layer)


# ----- watchdog -----
def test_watchdog_trips_on_disconnect_and_timeout_and_rearms_on_released_stick():
    dog = Watchdog(timeout_s=0.25)
    zero, push = np.zeros(2), np.array([0.0, 0.8])
    assert not dog.allows(InputSample(0.0, push, push), 0.0)  # stick pushed at start: wait for release
    assert dog.allows(InputSample(0.1, zero, zero), 0.1)
    assert dog.allows(InputSample(0.2, push, push), 0.2)
    assert not dog.allows(InputSample(0.2, push, push), 0.5)  # stale by 0.3 s > 0.25 s
    assert "no input" in dog.reason
    assert not dog.allows(InputSample(0.6, push, push), 0.6)  # fresh again, but the stick is still pushed
    assert dog.allows(InputSample(0.7, zero, zero), 0.7)
    assert not dog.allows(InputSample(0.8, push, push, connected=False), 0.8)
    assert dog.reason == "device disconnected"
    assert not dog.allows(None, 0.9)


# ----- end-effector baseline -----
def test_end_effector_modes_move_the_hand_as_documented(backend):
    st = backend.state()
    cfg = EEConfig()
    for mode, u, expect in (("linear-xy", (0.0, 1.0), [0.1, 0, 0, 0, 0, 0]),
                            ("linear-xy", (1.0, 0.0), [0, -0.1, 0, 0, 0, 0]),
                            ("linear-z", (0.0, -1.0), [0, 0, -0.1, 0, 0, 0]),
                            ("angular", (1.0, 0.0), [0, 0, 0, 0.5, 0, 0])):
        twist = stick_to_twist(np.array(u), mode, cfg)
        assert np.allclose(twist, expect)
        qd = _twist_to_qd(st.jac, twist, st.q, cfg)
        assert np.allclose(st.jac @ qd, twist, atol=0.01)  # damping costs a little accuracy
    mapping = EndEffectorMapping()
    assert [mapping.toggle() for _ in range(3)] == ["linear-z", "angular", "linear-xy"]


def test_end_effector_jacobian_matches_finite_differences(backend):
    st = backend.state()
    m, d = backend.model, mujoco.MjData(backend.model)
    d.qpos[:] = backend.data.qpos
    qadr = np.array([m.joint(n).qposadr[0] for n in robot.JOINT_NAMES])
    ee = m.site("ee").id
    eps = 1e-6
    for i in range(7):
        d.qpos[qadr] = st.q
        d.qpos[qadr[i]] += eps
        mujoco.mj_kinematics(m, d)
        assert np.allclose((d.site_xpos[ee] - st.ee) / eps, st.jac[:3, i], atol=1e-4)


def test_end_effector_locks_a_joint_at_its_limit(backend):
    st = backend.state()
    q = st.q.copy()
    q[3] = robot.Q_MAX[3] - 0.01
    twist = np.array([0.1, 0.0, 0.0, 0, 0, 0])
    qd = _twist_to_qd(st.jac, twist, q, EEConfig())
    assert not (q[3] + qd[3] * 0.1 > robot.Q_MAX[3] - 0.05 and qd[3] > 0)


# ----- logs and metrics -----
def test_log_round_trip_and_metrics_by_hand(tmp_path):
    path = tmp_path / "s.jsonl"
    log = SessionLog(path, {"env_id": "ula/Opening-v0", "mapping": "latent", "control_hz": 10.0, "deadband": 0.1})
    sticks = [(0, 0), (0, 0.5), (0, 0.6), (0, -0.4), (0.05, 0), (0, 0.9)]
    us = [[0.0], [0.5], [0.6], [-0.4], [0.0], [0.9]]
    for k, (s, u) in enumerate(zip(sticks, us)):
        log.step(k=k, t=0.1 * k, stick=np.array(s, dtype=float), u=np.array(u), mode="latent 1",
                 toggles=["toggle"] if k == 3 else [], gripper="closed")
    log.end("quit", 0.6)
    header, steps, end = read_log(path)
    assert header["format"] == "ula-teleop-log" and len(steps) == 6 and end["reason"] == "quit"
    met = session_metrics(header, steps)
    assert met.total_time == pytest.approx(0.6)
    assert met.control_time == pytest.approx(0.4)  # steps 1, 2, 3 and 5 are outside the 0.1 deadband
    # Successive non-zero pairs: (0.5, 0.6) -> +1, (0.6, -0.4) -> -1; the rest involve a zero.
    assert met.consistency == pytest.approx(0.0)
    assert met.mode_switches == 1
    assert "mean" not in format_table(metrics_of_logs([path]))
    with path.open("a") as f:
        f.write('{"type": "step", "k": 6, "t"')  # a truncated last line keeps the rest readable
    with pytest.warns(CutLogWarning, match=":9 is cut off"):
        assert len(read_log(path)[1]) == 6


def test_read_log_rejects_other_files(tmp_path):
    other = tmp_path / "x.jsonl"
    other.write_text(json.dumps({"type": "step"}) + "\n")
    with pytest.raises(ArtifactError):
        read_log(other)
