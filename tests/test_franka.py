"""The Franka backend through the real franky binding and libfranka's network protocol, against franky-sim.

franky-sim runs a simulated FR3 behind a libfranka server on a loopback address of this machine; the backend
connects to it as it would to a real arm. No real robot is involved. Tests that need no robot (settings,
limits, a missing extra) run without franky too.
"""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from ula import envs
from ula.envs import robot
from ula.errors import ConfigError, MissingExtraError, RobotError
from ula.teleop.devices import ScriptedDevice
from ula.teleop.ee_control import EndEffectorMapping
from ula.teleop.franka import FrankaBackend, FrankaConfig
from ula.teleop.loop import TeleopConfig, run_session
from ula.teleop.safety import SafetyConfig
from ula.teleop.session import SessionConfig
from ula.teleop.viewers import Viewer

WATCHDOG_S = 0.1
# franky plans the brake after the hold with the robot's limits times dynamics_factor: from 0.5 rad/s it needs
# well under 0.2 s. The rest is slack: franky-sim steps in this process's Python thread, and on busy cores its
# clock falls behind the wall clock.
REST_WITHIN_S = WATCHDOG_S + 0.6


@pytest.fixture(scope="module")
def sim():
    """A franky-sim server on the first free loopback address; yields its robot (hostname, simulated state)."""
    pytest.importorskip("franky", reason="the franka extra (franky-control) is not installed")
    franky_sim = pytest.importorskip("franky_sim", reason="franky-sim is not installed")
    from franky_sim.mujoco_simulator import MujocoSimulator

    with MujocoSimulator(enable_visualization=False) as simulator:
        model = simulator.add_robot()
        server = franky_sim.SimulationServer(simulator)
        try:
            server.init()
        except OSError as exc:  # libfranka's ports are fixed (TCP 1337, UDP 1338)
            pytest.skip(f"franky-sim cannot bind libfranka's ports on a loopback address: {exc}")
        server.run_async()
        model.clock = lambda: float(simulator.data.time)  # the simulator's own clock, s
        try:
            yield model
        finally:
            server.cleanup()


@pytest.fixture
def keeps_pace(sim):
    """Skip a test whose limits are in wall-clock time when franky-sim cannot keep up with it here: it steps in
    this process's threads, and on busy cores its clock falls behind (then the arm moves and brakes slower in
    wall-clock time, as no real arm would)."""
    t0, s0 = time.monotonic(), sim.clock()
    time.sleep(0.3)
    pace = (sim.clock() - s0) / (time.monotonic() - t0)
    if pace < 0.8:
        pytest.skip(f"franky-sim runs at {pace:.0%} of real time on this machine now (busy cores): wall-clock limits "
                    "cannot be checked")


@pytest.fixture(scope="module")
def env():
    e = envs.make("opening").unwrapped
    yield e
    e.close()


@pytest.fixture
def backend(sim, env):
    b = FrankaBackend(env, FrankaConfig(host=sim.hostname, watchdog_ms=round(WATCHDOG_S * 1000),
                                        home_dynamics_factor=0.5, realtime_kernel=False))
    yield b
    b.close()


def sim_q(sim) -> np.ndarray:
    """Joint positions straight from the simulator (not through the client), rad."""
    return np.asarray(sim.inner_state.q, dtype=np.float64)


def time_to_rest(read, limit_s: float, window_s: float = 0.05, tol: float = 1e-3) -> float:
    """Seconds until ``read()`` (joint positions) moves less than ``tol`` rad over ``window_s``; inf if never.

    Rest is judged on positions: franky-sim's idle hold makes joint 7 chatter at a fraction of a milliradian,
    which shows as velocity noise."""
    t0 = time.monotonic()
    prev, t_prev = read(), t0
    while time.monotonic() - t0 < limit_s:
        time.sleep(window_s)
        q, now = read(), time.monotonic()
        if np.abs(q - prev).max() < tol:
            return t_prev - t0
        prev, t_prev = q, now
    return float("inf")


def drive(backend: FrankaBackend, qd: np.ndarray, seconds: float, period: float = 0.02) -> None:
    """Send ``qd`` every ``period`` for ``seconds``, as the loop's inner steps do."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        backend.send(qd)
        time.sleep(period)
        backend.advance(period)


def test_state_is_the_measured_arm_in_ulas_model(backend, env):
    s = backend.state()
    assert s.q.shape == (7,) and np.isfinite(s.q).all() and s.jac.shape == (6, 7)
    # The objects are the scene's after reset, held fixed: the robot does not measure them.
    objects = env.observation()[7:]
    assert np.array_equal(s.obs[:7], s.q) and np.array_equal(s.obs[7:], objects)
    drive(backend, np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.4]), 0.2)
    assert np.array_equal(backend.state().obs[7:], objects)


def test_velocity_moves_the_arm_in_the_commanded_direction(backend, sim, keeps_pace):
    time_to_rest(lambda: sim_q(sim), 1.0)
    q0 = sim_q(sim)
    drive(backend, np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0, -0.3]), 0.4)
    dq = sim_q(sim) - q0
    assert dq[0] > 0.02 and dq[6] < -0.02  # 0.12 rad at full simulator speed
    assert np.abs(dq[1:6]).max() < 0.02
    backend.stop()
    assert time_to_rest(lambda: sim_q(sim), 1.0) < 1.0


def test_arm_stops_by_itself_when_commands_stop(backend, sim, keeps_pace):
    """The robot-side watchdog: the sender goes quiet (process alive) and the arm comes to rest on its own."""
    drive(backend, np.array([-0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 0.3)
    assert abs(sim.inner_state.dq[0]) > 0.3  # moving when the commands stop
    assert time_to_rest(lambda: sim_q(sim), 2.0) < REST_WITHIN_S


def test_stalled_loop_stops_the_arm(backend, sim, keeps_pace):
    """A viewer that hangs the control loop (publish blocks) cannot leave the arm moving."""
    rest: list[float] = []

    class HangingViewer(Viewer):
        def publish(self, overlay) -> None:
            super().publish(overlay)
            if self.frames + self.dropped == 25 and not rest:  # 0.5 s in, with the arm moving
                assert np.abs(sim.inner_state.dq).max() > 0.05
                rest.append(time_to_rest(lambda: sim_q(sim), 2.0))

    device = ScriptedDevice(sticks=[[0.0, 0.0]] * 2 + [[1.0, 0.0]] * 100)
    result = run_session(backend, device, EndEffectorMapping(), HangingViewer(fps=1000.0),
                         TeleopConfig(duration_s=0.8, safety=SafetyConfig(max_joint_speed=0.5)))
    assert result.reason == "duration" and rest and rest[0] < REST_WITHIN_S


def test_killed_sender_process_leaves_the_arm_at_rest(sim, env, keeps_pace):
    """The process holding the connection dies mid-motion (as a native viewer crash would take it down)."""
    script = textwrap.dedent(f"""
        import os, signal, time
        import franky
        robot = franky.Robot({sim.hostname!r}, relative_dynamics_factor=0.3,
                             realtime_config=franky.RealtimeConfig.Ignore)
        for _ in range(15):
            robot.move(franky.JointVelocityMotion([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5],
                                                  duration=franky.Duration(100)), asynchronous=True)
            time.sleep(0.02)
        print("moving", flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "moving"
    assert proc.wait(timeout=30) == -9
    assert time_to_rest(lambda: sim_q(sim), 2.0) < REST_WITHIN_S


def test_safety_limits_apply_to_every_command(backend, sim):
    sent: list[np.ndarray] = []
    send = backend.send
    backend.send = lambda qd: (sent.append(np.asarray(qd).copy()), send(qd))[1]  # type: ignore[method-assign]
    device = ScriptedDevice(sticks=[[0.0, 0.0]] * 2 + [[1.0, 1.0]] * 100)
    q0 = sim_q(sim)
    run_session(backend, device, EndEffectorMapping(), None,
                TeleopConfig(duration_s=0.6, safety=SafetyConfig(max_joint_speed=0.15)))
    assert len(sent) >= 25 and max(float(np.abs(c).max()) for c in sent) <= 0.15 + 1e-12
    assert np.abs(sim_q(sim) - q0).max() > 0.003  # the commands did move the arm


def test_nonfinite_commands_never_move_the_arm(backend, sim):
    backend.stop()
    time_to_rest(lambda: sim_q(sim), 1.0)
    q0 = sim_q(sim)
    for bad in (np.full(7, np.nan), np.array([np.inf, 0, 0, 0, 0, 0, 0.0]), np.ones(6)):
        drive(backend, bad, 0.15)
    # The 6-entry command, taken as velocities, would move joints by ~0.15 rad; franky-sim's idle hold lets joint 7
    # chatter by a few mrad (5.0 seen on busy cores).
    assert np.abs(sim_q(sim) - q0).max() < 0.02


def test_reset_moves_home(backend, sim, env):
    drive(backend, np.array([0.0, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0]), 0.3)
    backend.reset()
    # franky-sim's position hold sags under gravity by about a centiradian on joints 4 and 6.
    assert np.abs(sim_q(sim) - backend.home).max() < 0.03
    assert time_to_rest(lambda: sim_q(sim), 1.0) < 1.0


def test_unreachable_robot_is_one_line_error(sim, env):
    with pytest.raises(RobotError) as err:
        FrankaBackend(env, FrankaConfig(host="127.0.99.99", realtime_kernel=False))
    assert "\n" not in str(err.value) and "127.0.99.99" in str(err.value)


def test_gripper_opens_and_grasps(backend, sim):
    backend.set_gripper(True)
    time.sleep(1.0)
    assert backend.state().gripper_open
    backend.set_gripper(False)
    time.sleep(1.0)
    assert not backend.state().gripper_open


def test_missing_extra_is_named(monkeypatch, env):
    monkeypatch.setitem(sys.modules, "franky", None)
    with pytest.raises(MissingExtraError, match="ula\\[franka\\]"):
        FrankaBackend(env, FrankaConfig(host="127.0.0.1"))


def test_session_settings_for_a_real_arm():
    with pytest.raises(ConfigError, match="real time"):
        SessionConfig(robot="franka", loop=TeleopConfig(realtime=False))
    with pytest.raises(ConfigError, match="two inner steps"):
        SessionConfig(robot="franka", franka=FrankaConfig(watchdog_ms=30))
    with pytest.raises(ConfigError, match="unknown robot"):
        SessionConfig(robot="ur5")
    with pytest.raises(ConfigError, match="watchdog_ms"):
        FrankaConfig(watchdog_ms=5000)


def test_limits_hold_for_both_arms():
    lim = FrankaBackend.limits
    for arm in (robot.PANDA, robot.FR3):
        assert np.all(lim.q_min >= arm.q_min) and np.all(lim.q_max <= arm.q_max)
        assert np.all(lim.qd_max <= arm.qd_max) and np.all(lim.qdd_max <= arm.qdd_max)
    assert lim.q_min[5] == robot.FR3_Q_MIN[5] and lim.q_max[0] == robot.FR3_Q_MAX[0]
    assert np.array_equal(lim.qd_max, robot.QD_MAX)
    # The scene's start pose is inside them, so reset can reach it.
    assert np.all(robot.HOME_Q > lim.q_min) and np.all(robot.HOME_Q < lim.q_max)
    # The guard keeps a joint inside the tighter range: joint 6 at the FR3's lower limit cannot go down.
    q = robot.HOME_Q.copy()
    q[5] = robot.FR3_Q_MIN[5]
    assert robot.guard_velocity(-np.ones(7), q, 0.1, robot.QD_MAX, lim)[5] == 0.0
    assert robot.guard_velocity(-np.ones(7), q, 0.1)[5] < 0.0  # the Panda's own range would allow it


def test_fr3_limits_are_inside_the_simulators_urdf():
    franky_sim = pytest.importorskip("franky_sim", reason="franky-sim is not installed")
    urdf = (Path(franky_sim.__file__).parent / "assets" / "fr3.urdf").read_text()
    found = [(float(lo), float(hi)) for lo, hi in re.findall(r'lower="([-\d.]+)" upper="([-\d.]+)"', urdf)[:7]]
    assert np.all(robot.FR3_Q_MIN >= np.array(found)[:, 0]) and np.all(robot.FR3_Q_MAX <= np.array(found)[:, 1])


def test_fk_agrees_with_libfranka_away_from_home(backend, sim, env):
    """ula's model of the arm (workspace box, decoders) and libfranka's own kinematics give the same hand point:
    connecting checks it, so a second connection at a pose away from home checks it there."""
    drive(backend, np.array([0.3, -0.2, 0.3, 0.2, -0.3, 0.3, 0.3]), 0.4)
    backend.close()
    time_to_rest(lambda: sim_q(sim), 1.0)
    again = FrankaBackend(env, FrankaConfig(host=sim.hostname, realtime_kernel=False))
    again.close()
