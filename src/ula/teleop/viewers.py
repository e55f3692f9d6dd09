"""Viewers of a teleoperation session: none, the MuJoCo desktop viewer, or a browser page (``ula.teleop.web``).

The control loop calls :meth:`Viewer.publish` at its inner rate; a viewer passes at most ``fps`` frames a
second on and drops the rest, and the drawing itself happens on another thread (the MuJoCo viewer's render
thread, or the browser), so a slow display never slows the loop. Each frame carries an :class:`Overlay`:
mode, latent / stick values, gripper state, elapsed time and any stop. Given the scene file, a viewer draws a
mirror of the loop's model with the Panda's link meshes (:mod:`ula.envs.display`) instead of its capsules.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import mujoco

from ula.envs.display import Mirror
from ula.errors import ViewerError


@dataclass(frozen=True)
class Overlay:
    """What the overlay shows.

    Attributes:
        mapping: "latent" or "end-effector".
        mode: current mode (decoder label or end-effector mode).
        u: input the mapping uses (z, or the stick), in [-1, 1].
        gripper_open: gripper state.
        elapsed: session time, s.
        stopped: stop button latched.
        blocked: why the watchdog blocks motion ("" when it does not).
    """

    mapping: str = ""
    mode: str = ""
    u: tuple[float, ...] = ()
    gripper_open: bool = False
    elapsed: float = 0.0
    stopped: bool = False
    blocked: str = ""

    def lines(self) -> list[tuple[str, str]]:
        name = "z" if self.mapping == "latent" else "stick"
        rows = [("mode", f"{self.mapping}: {self.mode}"), (name, " ".join(f"{x:+.2f}" for x in self.u)),
                ("gripper", "open" if self.gripper_open else "closed"), ("time", f"{self.elapsed:.1f} s")]
        if self.stopped:
            rows.append(("STOP", "press stop again to release"))
        elif self.blocked:
            rows.append(("hold", self.blocked))
        return rows

    def text(self) -> str:
        return "\n".join(f"{k:<8}{v}" for k, v in self.lines())


class Viewer:
    """Base viewer: shows nothing. Subclasses override :meth:`open`, :meth:`_show` and :meth:`close`.

    Args:
        fps: most frames per second passed to the display.
    """

    name = "none"

    def __init__(self, fps: float = 30.0) -> None:
        self.fps = fps
        self._next = 0.0
        self._mirror: Mirror | None = None
        self.frames = 0
        self.dropped = 0

    def open(self, model: mujoco.MjModel, data: mujoco.MjData, scene_xml: str | Path | None = None) -> None:
        """Start showing ``model`` and ``data`` (the loop's own; the viewer only reads them), drawn with the Panda's
        link meshes where the scene file they were compiled from is given; :attr:`model` and :attr:`data` are
        then the display's."""
        self._mirror = Mirror(model, data, scene_xml) if scene_xml is not None else None
        self.model, self.data = (self._mirror.model, self._mirror.data) if self._mirror else (model, data)

    def publish(self, overlay: Overlay) -> None:
        """Offer a frame; shown if one is due, dropped otherwise. Never blocks."""
        now = time.monotonic()
        if now < self._next:
            self.dropped += 1
            return
        self._next = max(self._next + 1.0 / self.fps, now)
        if self._mirror is not None:
            self._mirror.sync()
        self._show(overlay)
        self.frames += 1

    def _show(self, overlay: Overlay) -> None:
        pass

    def is_running(self) -> bool:
        """False once the person has closed the viewer (the session then ends)."""
        return True

    def close(self) -> None:
        pass


class NativeViewer(Viewer):
    """The MuJoCo desktop viewer (``mujoco.viewer.launch_passive``); needs a display."""

    name = "native"

    def open(self, model: mujoco.MjModel, data: mujoco.MjData, scene_xml: str | Path | None = None) -> None:
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or os.name == "nt"
                or os.uname().sysname == "Darwin"):
            raise ViewerError("the native viewer needs a desktop display; use --viewer web on a headless machine")
        import mujoco.viewer

        super().open(model, data, scene_xml)
        try:
            self._handle = mujoco.viewer.launch_passive(self.model, self.data, show_left_ui=False,
                                                        show_right_ui=False)
        except Exception as exc:  # GLFW raises several types when no GL context can be made
            raise ViewerError(f"the MuJoCo viewer could not open ({exc}); try --viewer web") from exc
        cam = self._handle.cam
        cam.lookat[:] = (0.45, 0.0, 0.15)
        cam.distance, cam.azimuth, cam.elevation = 1.7, 60.0, -25.0

    def _show(self, overlay: Overlay) -> None:
        text = overlay.lines()
        self._handle.set_texts((mujoco.mjtFont.mjFONT_NORMAL, mujoco.mjtGridPos.mjGRID_TOPLEFT,
                                "\n".join(k for k, _ in text), "\n".join(v for _, v in text)))
        self._handle.sync()

    def is_running(self) -> bool:
        return self._handle.is_running()

    def close(self) -> None:
        handle = getattr(self, "_handle", None)
        if handle is not None:
            handle.close()
            self._handle = None
