"""A virtual SDL joystick: a gamepad made in software, seen by pygame like a plugged-in one.

pygame's bundled SDL2 (2.28) has ``SDL_JoystickAttachVirtual``; this module reaches it through ctypes. Axes and
buttons set here arrive as real SDL joystick events, so the whole input path (:class:`GamepadDevice`, the
control loop) runs unchanged in tests, benchmarks and headless demos. Works with ``SDL_VIDEODRIVER=dummy``.

Example::

    pad = VirtualGamepad()          # looks like an F310 in XInput mode: 6 axes, 11 buttons, 1 hat
    pad.set_stick(0.0, 1.0)         # left stick fully up
    pad.press(5)                    # RB pressed and released
    pad.unplug()
"""

from __future__ import annotations

import ctypes
import glob
import os
from typing import Any

from ula.errors import DeviceError
from ula.teleop.gamepad import GamepadConfig, import_pygame

_SDL_JOYSTICK_TYPE_GAMECONTROLLER = 1
F310_XINPUT = {"a": "b0", "b": "b1", "x": "b2", "y": "b3", "leftshoulder": "b4", "rightshoulder": "b5", "back": "b6",
               "start": "b7", "guide": "b8", "leftstick": "b9", "rightstick": "b10", "leftx": "a0", "lefty": "a1",
               "lefttrigger": "a2", "rightx": "a3", "righty": "a4", "righttrigger": "a5"}
"""SDL's game-controller mapping of a Logitech F310 in XInput mode on Linux (its raw indices are
:class:`GamepadConfig`'s defaults)."""


def _sdl_library(pygame: Any) -> ctypes.CDLL:
    """The SDL2 shared library pygame itself loaded (so that both see the same joysticks)."""
    paths: list[str] = []
    try:
        with open("/proc/self/maps") as f:
            paths = sorted({line.split()[-1] for line in f if "libSDL2-2" in line and ".so" in line})
    except OSError:
        pass
    if not paths:
        libs = os.path.join(os.path.dirname(pygame.__file__), os.pardir, "pygame.libs")
        paths = sorted(glob.glob(os.path.join(libs, "libSDL2-2*.so*")))
    if not paths:
        raise DeviceError("could not find pygame's SDL2 library for a virtual joystick (Linux pygame wheels "
                          "ship it in pygame.libs/)")
    lib = ctypes.CDLL(paths[0])
    if not hasattr(lib, "SDL_JoystickAttachVirtual"):
        raise DeviceError("this SDL2 has no SDL_JoystickAttachVirtual (needs SDL >= 2.0.14)")
    lib.SDL_JoystickAttachVirtual.restype = ctypes.c_int
    lib.SDL_JoystickAttachVirtual.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int]
    lib.SDL_JoystickOpen.restype = ctypes.c_void_p
    lib.SDL_JoystickOpen.argtypes = [ctypes.c_int]
    lib.SDL_JoystickClose.argtypes = [ctypes.c_void_p]
    lib.SDL_JoystickSetVirtualAxis.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int16]
    lib.SDL_JoystickSetVirtualButton.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]
    lib.SDL_JoystickDetachVirtual.argtypes = [ctypes.c_int]
    lib.SDL_JoystickGetDeviceInstanceID.argtypes = [ctypes.c_int]
    lib.SDL_JoystickGetDeviceInstanceID.restype = ctypes.c_int
    lib.SDL_NumJoysticks.restype = ctypes.c_int
    return lib


class VirtualGamepad:
    """A software gamepad attached to SDL; its controls follow :class:`GamepadConfig`'s defaults.

    Args:
        n_axes: axes of the pad (F310 in XInput mode: 6).
        n_buttons: buttons of the pad (F310 in XInput mode: 11).
        layout: which axes are the stick (for :meth:`set_stick`).
        mapping: the SDL game-controller mapping to register for the pad (control name -> raw ``bN`` / ``aN``),
            as a mapping database entry would; every virtual pad shares one SDL GUID, so the latest pad's
            mapping holds for all.
    """

    def __init__(self, n_axes: int = 6, n_buttons: int = 11, layout: GamepadConfig | None = None,
                 mapping: dict[str, str] | None = None) -> None:
        self._pg = import_pygame(headless_ok=True)
        self._lib = _sdl_library(self._pg)
        self.layout = layout or GamepadConfig()
        self.device_index = self._lib.SDL_JoystickAttachVirtual(_SDL_JOYSTICK_TYPE_GAMECONTROLLER, n_axes,
                                                               n_buttons, 1)
        if self.device_index < 0:
            raise DeviceError("SDL refused to attach a virtual joystick")
        self._joy = self._lib.SDL_JoystickOpen(self.device_index)
        if not self._joy:
            raise DeviceError("SDL could not open the virtual joystick it attached")
        self.instance_id = self._lib.SDL_JoystickGetDeviceInstanceID(self.device_index)
        from pygame._sdl2 import controller

        controller.init()
        controller.Controller(self.device_index).set_mapping(F310_XINPUT if mapping is None else mapping)
        self._pg.event.pump()

    @property
    def attached(self) -> bool:
        return self._joy is not None

    def set_axis(self, axis: int, value: float) -> None:
        """Set an axis, value in [-1, 1] as SDL reports it (down is + on vertical axes)."""
        v = max(-1.0, min(1.0, float(value)))
        self._lib.SDL_JoystickSetVirtualAxis(self._joy, axis, round(v * 32767))

    def set_stick(self, right: float, up: float) -> None:
        """Set the stick in the loop's convention (right +, up +)."""
        self.set_axis(self.layout.axis_x, right)
        self.set_axis(self.layout.axis_y, -up)

    def set_button(self, button: int, pressed: bool) -> None:
        self._lib.SDL_JoystickSetVirtualButton(self._joy, button, 1 if pressed else 0)

    def press(self, button: int) -> None:
        """Press and release a button (both edges reach the event queue)."""
        self.set_button(button, True)
        self._pg.event.pump()
        self.set_button(button, False)

    def unplug(self) -> None:
        """Detach the pad, as pulling its cable does."""
        if self._joy is not None:
            self._lib.SDL_JoystickClose(self._joy)
            self._joy = None
            # Device indices shift as pads come and go; find ours again by its instance id.
            for i in range(self._lib.SDL_NumJoysticks()):
                if self._lib.SDL_JoystickGetDeviceInstanceID(i) == self.instance_id:
                    self._lib.SDL_JoystickDetachVirtual(i)
                    break

    close = unplug
