"""The fixed-rate teleoperation loop: device -> mapping -> safety layer -> robot, in real time.

Timing (defaults): a **decision** every ``1 / control_hz`` = 100 ms reads the device, handles its buttons and
maps the stick through the decoder (or the end-effector controller) to a target joint velocity. The period is
split into ``inner_hz / control_hz`` = 5 **inner steps** of 20 ms; each re-reads the device for the stop button
and disconnection (so a stop acts within 20 ms, not 100), passes the target through the safety layer with the
latest state (the acceleration limit ramps toward it), sends the command, advances the robot by 20 ms (the
simulator runs its own physics substeps, 5 x 4 ms) and offers a frame to the viewer. Deadlines are absolute
(``t0 + k * period``), so lateness never accumulates; a step later than a whole period re-anchors the schedule
and counts as an overrun.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ula.envs import robot
from ula.errors import ConfigError
from ula.settings import Positive, PositiveFloat, settings
from ula.teleop.backend import RobotBackend, RobotState
from ula.teleop.devices import Action, InputDevice, InputSample
from ula.teleop.mappings import Mapping
from ula.teleop.safety import SafetyConfig, SafetyLayer, Watchdog
from ula.teleop.session_log import SessionLog
from ula.teleop.viewers import Overlay, Viewer


@settings
class TeleopConfig:
    """Settings of the control loop."""

    control_hz: PositiveFloat = 10.0
    """Decision rate: device read, mapping (decoder), Hz. Decoders are trained at the env's 10 Hz."""
    inner_hz: PositiveFloat = 50.0
    """Rate of stop/disconnect checks, safety-filtered commands, robot time steps and viewer frames, Hz
    (rounded to a whole multiple of ``control_hz``)."""
    duration_s: PositiveFloat | None = None
    """End the session after this long, s (None: until quit)."""
    max_steps: Positive | None = None
    """End the session after this many decisions (None: no limit)."""
    realtime: bool = True
    """Pace the loop to the wall clock; False runs as fast as it can (replays, batch checks)."""
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    """Limits of the safety layer and the watchdog timeout."""

    def __post_init__(self) -> None:
        if self.inner_hz < self.control_hz:
            raise ConfigError(f"need inner_hz >= control_hz, got {self.inner_hz} < {self.control_hz}")

    @property
    def period(self) -> float:
        """Decision period, s."""
        return 1.0 / self.control_hz

    @property
    def n_inner(self) -> int:
        """Inner steps per decision."""
        return max(1, round(self.inner_hz / self.control_hz))


@dataclass
class SessionResult:
    """What a session did.

    Attributes:
        reason: why it ended ("quit", "duration", "max_steps", "viewer closed", "interrupted").
        steps: decisions made.
        log_path: the session log (None if not logged).
        late: (steps,) how late each decision started against its deadline, s.
        compute: (steps,) time spent in the mapping and the safety layer per decision (all inner steps), s.
        period: decision period, s.
        overruns: decisions later than a whole period (the schedule was re-anchored).
        frames: viewer frames shown; dropped: frames skipped to keep the rate.
    """

    reason: str
    steps: int
    log_path: Path | None
    late: np.ndarray
    compute: np.ndarray
    period: float
    overruns: int = 0
    frames: int = 0
    dropped: int = 0


TickHook = Callable[[int, int], None]


class _Controls:
    """What a session carries from step to step besides the schedule: the stop latch, the gripper, buttons read
    between decisions, and the safety layer and watchdog every command passes.

    Args:
        backend: the robot the commands go to.
        mapping: the stick's mapping (its mode toggles here).
        config: loop settings (the safety layer's and the watchdog's limits).
    """

    def __init__(self, backend: RobotBackend, mapping: Mapping, config: TeleopConfig) -> None:
        self.backend, self.mapping = backend, mapping
        self.safety = SafetyLayer(config.safety, backend.limits)
        self.watchdog = Watchdog(config.safety.watchdog_timeout_s)
        self.gripper = backend.state().gripper_open
        self.stopped = False
        self.resting = False
        self.pending: list[Action] = []

    def collect(self, actions: tuple[Action, ...]) -> list[Action]:
        """A decision's buttons: those held over from the inner steps since the last decision, then ``actions``."""
        collected, self.pending = [*self.pending, *actions], []
        return collected

    def press(self, actions: list[Action]) -> bool:
        """Carry out a decision's buttons; True if one of them was QUIT."""
        quit_now = False
        for action in actions:
            if action is Action.QUIT:
                quit_now = True
            elif action is Action.STOP:
                self.toggle_stop()
            elif action is Action.TOGGLE:
                self.mapping.toggle()
            elif action is Action.GRIPPER:
                self.gripper = not self.gripper
                self.backend.set_gripper(self.gripper)
            elif action is Action.RESET:
                self.backend.reset()
                self.backend.set_gripper(self.gripper)
                self.safety.stop()
                self.watchdog.disarm("reset: let go of the stick")
        return quit_now

    def press_between(self, actions: tuple[Action, ...]) -> None:
        """Buttons read at an inner step: the stop acts at once, the others wait for the next decision."""
        for action in actions:
            if action is Action.STOP:
                self.toggle_stop()
            else:
                self.pending.append(action)

    def toggle_stop(self) -> None:
        self.stopped = not self.stopped
        self.watchdog.disarm("stop released: let go of the stick")

    def decide(self, sample: InputSample, state: RobotState, dt: float
               ) -> tuple[bool, np.ndarray, np.ndarray, tuple[str, ...]]:
        """A decision's command: whether motion is allowed (watchdog, stop latch), the mapping's target joint
        velocity, and the safety-filtered command with the limits that shaped it."""
        allowed = self.watchdog.allows(sample, time.monotonic()) and not self.stopped
        if not allowed:
            return False, np.zeros(robot.N_JOINTS), self.safety.stop(), ("stop",)
        qd_cmd = self.mapping.command(sample.u, state)
        qd, limits = self.safety.filter(qd_cmd, state.q, state.ee, state.jac[:3], dt)
        return True, qd_cmd, qd, tuple(limits)

    def hold(self, qd_cmd: np.ndarray, allowed: bool, sample: InputSample, dt: float) -> tuple[bool, np.ndarray]:
        """An inner step's command: the decision's target through the safety layer with the latest state, or a
        stop once the stop latch, the watchdog or an earlier inner step forbids motion."""
        if allowed and not self.stopped and self.watchdog.allows(sample, time.monotonic()):
            st = self.backend.state()
            qd, _ = self.safety.filter(qd_cmd, st.q, st.ee, st.jac[:3], dt)
            return True, qd
        return False, self.safety.stop()

    def send(self, qd: np.ndarray, allowed: bool) -> None:
        """Send a command; on the step motion becomes blocked, brake the arm to rest."""
        if allowed:
            self.backend.send(qd)
            self.resting = False
            return
        if not self.resting:
            self.backend.stop()
        else:
            self.backend.send(qd)
        self.resting = True

    def finish(self) -> None:
        """Leave the arm at rest."""
        self.safety.stop()
        self.backend.stop()


def run_session(backend: RobotBackend, device: InputDevice, mapping: Mapping, viewer: Viewer | None = None,
                config: TeleopConfig | None = None, log: SessionLog | None = None,
                on_tick: TickHook | None = None, done: Callable[[RobotState], bool] | None = None) -> SessionResult:
    """Run one teleoperation session until quit, the duration or step limit, or Ctrl-C.

    Args:
        backend: the robot (simulated or real); left at rest when the session ends.
        device: a connected input device (the caller connects and closes it).
        mapping: latent actions or the end-effector baseline.
        viewer: an opened viewer, or None.
        config: loop settings.
        log: session log to append to (closed with its end record here).
        on_tick: called as ``on_tick(k, j)`` before every device read (decision k, inner step j); scripts and
            tests use it to act on the device at exact points of the schedule.
        done: called with the state at every decision; True ends the session as ``completed`` (a study trial's
            task is done).

    Returns:
        The session's result and timing figures.
    """
    cfg = config or TeleopConfig()
    viewer = viewer or Viewer()
    period, n_inner = cfg.period, cfg.n_inner
    inner_dt = period / n_inner
    controls = _Controls(backend, mapping, cfg)
    late: list[float] = []
    compute: list[float] = []
    overruns = 0
    reason = "quit"
    t0 = time.monotonic()
    k = 0
    try:
        while True:
            if cfg.max_steps is not None and k >= cfg.max_steps:
                reason = "max_steps"
                break
            deadline = t0 + k * period
            if cfg.duration_s is not None and deadline - t0 >= cfg.duration_s - 1e-9:
                reason = "duration"
                break
            if not viewer.is_running():
                reason = "viewer closed"
                break
            lateness = _wait_until(deadline) if cfg.realtime else 0.0
            if lateness > period:
                overruns += 1
                t0 += lateness
                deadline += lateness
            if on_tick is not None:
                on_tick(k, 0)
            sample = device.read()
            actions = controls.collect(sample.actions)
            if controls.press(actions):
                reason = "quit"
                break
            state = backend.state()
            if done is not None and done(state):
                reason = "completed"
                break
            c0 = time.perf_counter()
            u_used = mapping.input_of(sample.u)
            allowed, qd_cmd, qd, limits = controls.decide(sample, state, inner_dt)
            spent = time.perf_counter() - c0
            controls.send(qd, allowed)
            watchdog = "" if allowed or controls.stopped else controls.watchdog.reason
            overlay = Overlay(mapping.kind, mapping.mode_name, tuple(float(x) for x in u_used), controls.gripper,
                              deadline - t0, controls.stopped, watchdog)
            if log is not None:
                log.step(k=k, t=deadline - t0 + lateness, sim_time=state.time, stick=sample.raw, u=u_used,
                         mode=mapping.mode_name, toggles=[a.value for a in actions], gripper=_grip(controls.gripper),
                         stopped=controls.stopped, watchdog=watchdog, q=state.q, qd_cmd=qd_cmd, qd_sent=qd,
                         limits=list(limits), ee=state.ee, obs=state.obs, info=state.info, late=lateness)
            for j in range(n_inner):
                if j > 0:
                    if on_tick is not None:
                        on_tick(k, j)
                    inner = device.read()
                    controls.press_between(inner.actions)
                    c0 = time.perf_counter()
                    allowed, qd = controls.hold(qd_cmd, allowed, inner, inner_dt)
                    spent += time.perf_counter() - c0
                    controls.send(qd, allowed)
                backend.advance(inner_dt)
                viewer.publish(overlay if j == 0 else _replace_time(overlay, deadline - t0 + j * inner_dt))
                if cfg.realtime and j < n_inner - 1:
                    _wait_until(deadline + (j + 1) * inner_dt)
            late.append(lateness)
            compute.append(spent)
            k += 1
    except KeyboardInterrupt:
        reason = "interrupted"
    finally:
        controls.finish()
        if log is not None:
            log.end(reason, time.monotonic() - t0)
    return SessionResult(reason=reason, steps=k, log_path=log.path if log is not None else None,
                         late=np.array(late), compute=np.array(compute), period=period, overruns=overruns,
                         frames=viewer.frames, dropped=viewer.dropped)


def _wait_until(deadline: float) -> float:
    """Sleep until ``deadline`` (monotonic clock); return how late we are after waking, s (>= 0)."""
    now = time.monotonic()
    if deadline > now:
        time.sleep(deadline - now)
        now = time.monotonic()
    return max(0.0, now - deadline)


def _grip(open_: bool) -> str:
    return "open" if open_ else "closed"


def _replace_time(overlay: Overlay, elapsed: float) -> Overlay:
    return dataclasses.replace(overlay, elapsed=elapsed)


def timing_summary(result: SessionResult) -> dict[str, float]:
    """Jitter and compute share of a session: p50/p99/max lateness (ms) and mean/p99 compute share (%)."""
    if result.steps == 0:
        return {}
    late_ms = result.late * 1e3
    share = result.compute / result.period * 100.0
    return {"late_p50_ms": float(np.percentile(late_ms, 50)), "late_p99_ms": float(np.percentile(late_ms, 99)),
            "late_max_ms": float(late_ms.max()), "compute_mean_pct": float(share.mean()),
            "compute_p99_pct": float(np.percentile(share, 99)), "overruns": float(result.overruns)}
