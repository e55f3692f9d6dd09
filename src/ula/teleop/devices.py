"""The input-device interface: what a device reports each control step, and the stick's deadband and scaling.

Every device (gamepad, keyboard, a replayed session) implements :class:`InputDevice`: ``connect()`` once,
``read()`` every control step (never blocks), ``close()`` at the end. A read returns an :class:`InputSample`:
the 2-D stick after deadband and scaling, the raw stick, the button presses since the previous read, and
whether the device is still connected. The control loop, not the device, decides what a press means for the
robot (see ``ula.teleop.loop``).

Stick convention (every device): ``u[0]`` is right (+) / left (-), ``u[1]`` is up / away (+) / down (-), both
in [-1, 1].
"""

from __future__ import annotations

import enum
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Annotated, Self

import numpy as np
from pydantic import Field

from ula.settings import PositiveFloat, settings


class Action(str, enum.Enum):
    """Discrete commands a device can send (a button press or a key press)."""

    TOGGLE = "toggle"
    """Switch to the next latent space (latent mode) or the next end-effector mode (linear x-y, z, angular)."""
    GRIPPER = "gripper"
    """Open the gripper if closed, close it if open."""
    RESET = "reset"
    """Put the scene back to its initial state."""
    QUIT = "quit"
    """End the session."""
    STOP = "stop"
    """Latching stop: the arm holds still until stop is pressed again (and the stick is released)."""


@settings
class StickConfig:
    """Deadband and scaling applied to the raw stick, the same for every device."""

    deadband: Annotated[float, Field(ge=0, lt=1)] = 0.1
    """Radial deadband: ||raw|| at or below this reads as exactly zero (stick released)."""
    rescale: bool = False
    """Stretch the range outside the deadband back to [0, 1] (otherwise u equals raw outside the deadband,
    which is what the decoders and the simulated human were built with)."""
    scale: PositiveFloat = 1.0
    """Gain multiplied onto u after the deadband; the result is clipped to [-1, 1]."""
    invert_x: bool = False
    """Flip the horizontal axis."""
    invert_y: bool = False
    """Flip the vertical axis."""


def apply_stick(raw: np.ndarray, config: StickConfig) -> np.ndarray:
    """Map a raw stick reading to the command input u.

    Args:
        raw: (2,) raw axes in [-1, 1] (right, up); non-finite entries read as zero.
        config: deadband and scaling.

    Returns:
        (2,) u in [-1, 1]; exactly zero inside the deadband.
    """
    u = np.nan_to_num(np.asarray(raw, dtype=np.float64).reshape(2), nan=0.0, posinf=0.0, neginf=0.0)
    u = np.clip(u, -1.0, 1.0)
    if config.invert_x:
        u[0] = -u[0]
    if config.invert_y:
        u[1] = -u[1]
    norm = float(np.hypot(u[0], u[1]))
    if norm <= config.deadband:
        return np.zeros(2)
    if config.rescale:
        u = u * (min(norm, 1.0) - config.deadband) / (1.0 - config.deadband) / norm
    return np.clip(u * config.scale, -1.0, 1.0)


@dataclass(frozen=True)
class InputSample:
    """One reading of a device.

    Attributes:
        t: time of the reading, s (``time.monotonic()`` clock).
        u: (2,) stick after deadband and scaling, in [-1, 1] (right, up).
        raw: (2,) stick as the device reported it, before deadband (right, up).
        actions: button presses since the previous read, in order.
        connected: False once the device is gone (unplugged, window closed); the loop then stops the arm.
    """

    t: float
    u: np.ndarray
    raw: np.ndarray
    actions: tuple[Action, ...] = ()
    connected: bool = True


class InputDevice:
    """Base class of input devices. Subclasses implement :meth:`connect`, :meth:`read` and :meth:`close`."""

    name: str = "device"
    controls: str = ""
    """What each control does, as the session announces it."""

    def connect(self) -> None:
        """Open the device; raises :class:`ula.errors.DeviceError` with a fix if it cannot."""
        raise NotImplementedError

    def read(self) -> InputSample:
        """Return the latest reading without blocking."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the device; safe to call twice."""

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class ScriptedDevice(InputDevice):
    """A device that plays back a fixed sequence of stick values and presses, one entry per read.

    Useful to replay a logged session or to drive the loop from a notebook. After the script ends the stick
    reads zero; with ``disconnect_at_end`` the device then reports itself disconnected.
    """

    sticks: Sequence[Sequence[float]] = ()
    """Raw stick value (right, up) of each read."""
    actions: Sequence[Sequence[Action]] = ()
    """Presses of each read (missing entries: none)."""
    stick: StickConfig = field(default_factory=StickConfig)
    """Deadband and scaling."""
    disconnect_at_end: bool = False
    """Report ``connected=False`` once the script is exhausted."""
    name: str = "scripted"

    def __post_init__(self) -> None:
        self._i = 0

    def connect(self) -> None:
        self._i = 0

    def read(self) -> InputSample:
        i, self._i = self._i, self._i + 1
        done = i >= len(self.sticks)
        raw = np.zeros(2) if done else np.asarray(self.sticks[i], dtype=np.float64)
        acts = tuple(self.actions[i]) if i < len(self.actions) else ()
        return InputSample(t=time.monotonic(), u=apply_stick(raw, self.stick), raw=raw, actions=acts,
                           connected=not (done and self.disconnect_at_end))


KEY_AXES = {"up": (1, 1.0), "w": (1, 1.0), "down": (1, -1.0), "s": (1, -1.0),
            "right": (0, 1.0), "d": (0, 1.0), "left": (0, -1.0), "a": (0, -1.0)}
"""Keys that move the stick while held: key name -> (axis, direction). Every keyboard device uses these."""
KEY_ACTIONS = {"tab": Action.TOGGLE, "m": Action.TOGGLE, "g": Action.GRIPPER, "space": Action.STOP,
               "r": Action.RESET, "escape": Action.QUIT, "q": Action.QUIT}
"""Keys that send an action when pressed."""
KEY_HELP = "arrows/WASD move, Tab mode, G gripper, Space stop, R reset, Esc quit"


def keys_to_stick(held: set[str] | frozenset[str]) -> np.ndarray:
    """The raw stick (right, up) that the held keys of :data:`KEY_AXES` make: full deflection per axis."""
    raw = np.zeros(2)
    for key in held:
        if key in KEY_AXES:
            axis, sign = KEY_AXES[key]
            raw[axis] += sign
    return np.clip(raw, -1.0, 1.0)

