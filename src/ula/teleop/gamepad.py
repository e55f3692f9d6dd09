"""Gamepad (any SDL joystick, through pygame) and keyboard input devices.

A pad SDL's game-controller mapping database knows (most common pads: Xbox, PlayStation, Switch, Logitech; more
through ``SDL_GAMECONTROLLERCONFIG`` or ``SDL_GAMECONTROLLERCONFIG_FILE``, e.g. the community's
``gamecontrollerdb.txt``) is read through that mapping: left stick, A, B, right shoulder, BACK and START by their
names, whatever its raw numbering. Any other joystick is read by raw indices, by default those of a Logitech F310
with its back switch on **X** (XInput), as SDL reports it on Linux:

=============  ==========================  ===========================================
control        SDL index                   does
=============  ==========================  ===========================================
left stick     axes 0 (right +), 1 (down +)  u: the latent input z / end-effector velocity
A              button 0                    open / close the gripper
B              button 1                    stop (latching; press again to release)
RB             button 5                    toggle latent space / end-effector mode
BACK           button 6                    reset the scene
START          button 7                    quit the session
=============  ==========================  ===========================================

For a joystick SDL has no mapping for, every index is a field of :class:`GamepadConfig` (``mapping = "indices"``
uses them even where SDL has a mapping). Keyboard fallback (:class:`KeyboardDevice`, a small desktop window;
without a desktop, :class:`ula.teleop.web.BrowserKeyboardDevice` reads the browser view's page): the keys of
:data:`ula.teleop.devices.KEY_AXES` and :data:`ula.teleop.devices.KEY_ACTIONS`.
"""

from __future__ import annotations

import os
import time
from dataclasses import field
from typing import Any, Literal

import numpy as np

from ula.errors import DeviceError
from ula.settings import NonNegative, settings
from ula.teleop.devices import (
    KEY_ACTIONS,
    KEY_AXES,
    KEY_HELP,
    Action,
    InputDevice,
    InputSample,
    StickConfig,
    apply_stick,
    keys_to_stick,
)


def import_pygame(headless_ok: bool) -> Any:
    """Import pygame and initialise its display and joystick subsystems.

    Args:
        headless_ok: without a desktop display, use SDL's dummy video driver (a gamepad needs no window).

    Returns:
        The pygame module.
    """
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    # Joystick events must arrive while another window (terminal, browser, MuJoCo viewer) has the focus.
    os.environ.setdefault("SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS", "1")
    if headless_ok and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    try:
        import pygame
    except ImportError as exc:
        raise DeviceError("pygame is not installed; `pip install pygame` (it ships its own SDL2)") from exc
    try:
        pygame.display.init()
        pygame.joystick.init()
    except pygame.error as exc:
        raise DeviceError(f"SDL could not start ({exc}); on a machine without a desktop set SDL_VIDEODRIVER=dummy "
                          "and use a gamepad") from exc
    return pygame


@settings
class GamepadConfig:
    """Which gamepad, and which of its controls does what (defaults: Logitech F310, XInput, Linux)."""

    index: NonNegative = 0
    """Joystick to use when several are plugged in (SDL device index)."""
    mapping: Literal["sdl", "indices"] = "sdl"
    """"sdl": the pad's entry in SDL's game-controller mapping database, where it has one (the index fields
    below otherwise); "indices": the index fields below, always."""
    name_contains: str = ""
    """If set, use the first joystick whose name contains this text (case-insensitive) instead of ``index``."""
    axis_x: NonNegative = 0
    """Axis read as u[0] (right +)."""
    axis_y: NonNegative = 1
    """Axis read as u[1]; SDL reports down as +, the device flips it so that up is +."""
    button_gripper: NonNegative = 0
    """A: open / close the gripper."""
    button_stop: NonNegative = 1
    """B: latching stop."""
    button_toggle: NonNegative = 5
    """RB: next latent space / end-effector mode."""
    button_reset: NonNegative = 6
    """BACK: reset the scene."""
    button_quit: NonNegative = 7
    """START: end the session."""
    stick: StickConfig = field(default_factory=StickConfig)
    """Deadband and scaling of the stick."""

    def button_actions(self) -> dict[int, Action]:
        return {self.button_gripper: Action.GRIPPER, self.button_stop: Action.STOP,
                self.button_toggle: Action.TOGGLE, self.button_reset: Action.RESET, self.button_quit: Action.QUIT}


CONTROLLER_ACTIONS = {"A": Action.GRIPPER, "B": Action.STOP, "RIGHTSHOULDER": Action.TOGGLE, "BACK": Action.RESET,
                      "START": Action.QUIT}
"""What the named buttons of an SDL game controller do (the same as the F310's indices above)."""


def _events(pg: Any) -> list[Any] | None:
    """pygame's pending events, or None where pygame fails on an event of a game controller it has already let go
    (seen once after one pad was unplugged and another plugged in; the batch is then lost)."""
    try:
        return pg.event.get()
    except (KeyError, SystemError):
        return None


def _lost() -> InputSample:
    """A read whose events were lost counts as a disconnection: the arm stops, and the watchdog waits for the
    stick to be released before it moves again."""
    return InputSample(t=time.monotonic(), u=np.zeros(2), raw=np.zeros(2), actions=(), connected=False)


class GamepadDevice(InputDevice):
    """Any SDL joystick through pygame. Survives unplugging: it reports ``connected=False`` until a pad is back."""

    name = "gamepad"
    controls = "stick moves, RB toggles, A gripper, B stop, BACK reset, START quits"

    def __init__(self, config: GamepadConfig | None = None) -> None:
        self.config = config or GamepadConfig()
        self._pg: Any = None
        self._joy: Any = None
        self._controller: Any = None
        """The pad as an SDL game controller (its mapping), or None: read by raw indices."""
        self._buttons = self.config.button_actions()
        self._named: dict[int, Action] = {}

    def connect(self) -> None:
        self._pg = import_pygame(headless_ok=True)
        if self.config.mapping == "sdl":
            from pygame._sdl2 import controller

            controller.init()
            self._named = {getattr(self._pg, f"CONTROLLER_BUTTON_{k}"): a for k, a in CONTROLLER_ACTIONS.items()}
        self._pg.event.pump()
        self._joy = self._open()
        if self._joy is None:
            names = [self._pg.joystick.Joystick(i).get_name() for i in range(self._pg.joystick.get_count())]
            found = f"found: {', '.join(names)}" if names else "no joystick found"
            raise DeviceError(f"gamepad {self.config.name_contains or self.config.index} not available ({found}); "
                              "plug one in, pick another with the device config, or use --device keyboard (with the "
                              "browser view, the page's keys)")

    def available(self) -> bool:
        """Whether the configured pad is plugged in now (without connecting to it)."""
        self._pg = import_pygame(headless_ok=True)
        self._pg.event.pump()
        return self._open() is not None

    @property
    def joystick_name(self) -> str:
        return self._joy.get_name() if self._joy is not None else ""

    @property
    def layout(self) -> str:
        """How the connected pad is read: "SDL mapping" or "button indices"."""
        return "SDL mapping" if self._controller is not None else "button indices"

    def _open(self) -> Any:
        pg = self._pg
        count = pg.joystick.get_count()
        want = self.config.name_contains.lower()
        index = next((i for i in range(count) if want and want in pg.joystick.Joystick(i).get_name().lower()),
                     None if want or self.config.index >= count else self.config.index)
        if index is None:
            return None
        self._controller = None
        if self._named:
            from pygame._sdl2 import controller

            if controller.is_controller(index):
                self._controller = controller.Controller(index)
        return pg.joystick.Joystick(index)

    def read(self) -> InputSample:
        pg = self._pg
        actions: list[Action] = []
        events = _events(pg)
        if events is None:
            return _lost()
        for ev in events:
            if self._joy is not None and getattr(ev, "instance_id", None) != self._joy.get_instance_id():
                continue
            if ev.type == pg.JOYDEVICEREMOVED and self._joy is not None:
                self._joy = self._controller = None
            elif ev.type == pg.JOYBUTTONDOWN and self._joy is not None and self._controller is None:
                if ev.button in self._buttons:
                    actions.append(self._buttons[ev.button])
            elif ev.type == pg.CONTROLLERBUTTONDOWN and self._controller is not None and ev.button in self._named:
                actions.append(self._named[ev.button])
            elif ev.type == pg.JOYDEVICEADDED and self._joy is None:
                self._joy = self._open()
        now = time.monotonic()
        if self._joy is None:
            return InputSample(t=now, u=np.zeros(2), raw=np.zeros(2), actions=tuple(actions), connected=False)
        if self._controller is not None:  # SDL reports -32768 .. 32767, down + on the vertical axis
            c = self._controller
            raw = np.clip(np.array([c.get_axis(pg.CONTROLLER_AXIS_LEFTX), -c.get_axis(pg.CONTROLLER_AXIS_LEFTY)])
                          / 32767.0, -1.0, 1.0)
        else:
            raw = np.array([self._axis(self.config.axis_x), -self._axis(self.config.axis_y)])
        return InputSample(t=now, u=apply_stick(raw, self.config.stick), raw=raw, actions=tuple(actions))

    def _axis(self, i: int) -> float:
        return float(self._joy.get_axis(i)) if i < self._joy.get_numaxes() else 0.0

    def close(self) -> None:
        self._joy = self._controller = None


@settings
class KeyboardConfig:
    """Keyboard fallback settings."""

    window_size: tuple[int, int] = (360, 120)
    """Size of the small window that takes the key presses, pixels (keys reach only a focused window)."""
    stick: StickConfig = field(default_factory=StickConfig)
    """Deadband and scaling of the key-made stick (keys give 0 or full deflection)."""


class KeyboardDevice(InputDevice):
    """Keys as a stick, in a small pygame window. Keys held when the window loses the focus are released."""

    name = "keyboard"
    controls = KEY_HELP

    def __init__(self, config: KeyboardConfig | None = None) -> None:
        self.config = config or KeyboardConfig()
        self._pg: Any = None
        self._held: set[str] = set()
        self._open = False

    def connect(self) -> None:
        headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
        if headless and os.environ.get("SDL_VIDEODRIVER") != "dummy":
            raise DeviceError("the keyboard window needs a desktop (no DISPLAY here); use --viewer web, whose "
                              "browser page takes the keys, or a gamepad")
        self._pg = import_pygame(headless_ok=False)
        self._pg.display.set_mode(self.config.window_size)
        self._pg.display.set_caption(f"ula teleop: {KEY_HELP}")
        self._held.clear()
        self._open = True

    def read(self) -> InputSample:
        pg = self._pg
        actions: list[Action] = []
        events = _events(pg)
        if events is None:
            self._held.clear()  # its key releases may be among the lost events
            return _lost()
        for ev in events:
            if ev.type == pg.QUIT:
                self._open = False
            elif ev.type == pg.WINDOWFOCUSLOST:
                self._held.clear()
            elif ev.type in (pg.KEYDOWN, pg.KEYUP):
                key = pg.key.name(ev.key)
                if ev.type == pg.KEYUP:
                    self._held.discard(key)
                elif key in KEY_AXES:
                    self._held.add(key)
                elif key in KEY_ACTIONS:
                    actions.append(KEY_ACTIONS[key])
        raw = keys_to_stick(self._held)
        return InputSample(t=time.monotonic(), u=apply_stick(raw, self.config.stick), raw=raw,
                           actions=tuple(actions), connected=self._open)

    def close(self) -> None:
        if self._open and self._pg is not None:
            self._pg.display.quit()
        self._open = False
