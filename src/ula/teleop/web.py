"""A browser view of the session, served on 127.0.0.1 only, built on MuJoCo's web viewer.

``mujoco.studio`` (mujoco >= 4) serves a WebAssembly viewer over HTTP and websockets. As shipped it binds all
interfaces ('::') and its ``ViewerConfig`` has no host option, so anyone on the network could watch (and take
control of) the session. :class:`LoopbackWebViewer` pins the bound host to 127.0.0.1; :class:`WebView` launches
it on a viewer thread, streams the loop's state to it (latest wins, so a slow browser never slows the loop) and
draws the overlay with ImGui. Open the printed ``http://localhost:PORT/`` in a browser on the same machine (for
another machine, tunnel the port over SSH: ``ssh -L PORT:localhost:PORT host``).
"""

from __future__ import annotations

import dataclasses
import socket
import threading
import time
from pathlib import Path
from typing import Any

import mujoco

from ula.errors import DeviceError, ViewerError
from ula.teleop.devices import (
    KEY_ACTIONS,
    KEY_AXES,
    KEY_HELP,
    InputDevice,
    InputSample,
    StickConfig,
    apply_stick,
    keys_to_stick,
)
from ula.teleop.viewers import Overlay, Viewer

LOOPBACK = "127.0.0.1"


def _wait_listening(address: tuple[str, int], timeout_s: float) -> bool:
    """Wait until a TCP connection to ``address`` succeeds (the server binds before it listens)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(address, timeout=1.0):
                return True
        except OSError:
            time.sleep(0.05)
    return False


def _studio() -> Any:
    try:
        from mujoco.studio import launch_thread, messages, plugin, viewer_protocol, web_viewer
    except ImportError as exc:
        raise ViewerError(f"this mujoco ({mujoco.__version__}) has no web viewer (mujoco.studio, mujoco >= 4); "
                          "use --viewer native or none") from exc
    return launch_thread, messages, plugin, viewer_protocol, web_viewer


_launch_thread, _messages, _plugin, _viewer_protocol, _web_viewer = _studio()
from mujoco.studio.dear_imgui import dear_imgui as imgui


class LoopbackWebViewer(_web_viewer.WebViewer):
    """MuJoCo's web viewer, bound to 127.0.0.1 only.

    The base class sets ``self._host = '::'`` and binds its socket to it inside ``__init__``; this property
    ignores that assignment, so the bind (and the printed URL banner) use the loopback address.
    """

    @property
    def _host(self) -> str:
        return LOOPBACK

    @_host.setter
    def _host(self, value: str) -> None:
        pass  # the base class's '::' never reaches the socket

    @property
    def bound_address(self) -> tuple[str, int]:
        """(host, port) the HTTP/websocket server listens on."""
        return self._http_sock.getsockname()[:2]


@dataclasses.dataclass(frozen=True)
class OverlaySnapshot(_messages.Snapshot):
    """The overlay's content, sent from the loop to the viewer thread (latest wins)."""

    overlay: Overlay = dataclasses.field(default_factory=Overlay)


_IMGUI_KEYS = {"up": "UpArrow", "down": "DownArrow", "left": "LeftArrow", "right": "RightArrow", "tab": "Tab",
               "space": "Space", "escape": "Escape"}
"""imgui's names of the keys whose names differ from the devices' (the letters are the same, upper case)."""


class BrowserKeys:
    """The keys of the browser page, as the viewer thread last saw them (thread-safe).

    ``held``: keys of :data:`ula.teleop.devices.KEY_AXES` down in the latest UI frame; ``pressed``: presses of
    :data:`ula.teleop.devices.KEY_ACTIONS` since the last :meth:`take`; ``t``: when the latest UI frame came
    (``time.monotonic()``; None before a browser connected): a page that closes or freezes stops sending frames,
    so the readings go stale and the loop's watchdog stops the arm.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._held: frozenset[str] = frozenset()
        self._pressed: list[str] = []
        self._t: float | None = None
        self._keys = {name: getattr(imgui.Key, _IMGUI_KEYS.get(name, name.upper()))
                      for name in (*KEY_AXES, *KEY_ACTIONS)}

    def poll(self) -> None:
        """Read imgui's key state (call inside a UI frame, on the viewer thread)."""
        held = frozenset(n for n in KEY_AXES if imgui.IsKeyDown(self._keys[n]))
        pressed = [n for n in KEY_ACTIONS if imgui.IsKeyPressed(self._keys[n], False)]
        with self._lock:
            self._held, self._t = held, time.monotonic()
            self._pressed += pressed

    def take(self) -> tuple[frozenset[str], list[str], float | None]:
        """(held keys, presses since the previous call, time of the latest frame)."""
        with self._lock:
            pressed, self._pressed = self._pressed, []
            return self._held, pressed, self._t


class _OverlayPlugin(_plugin.ViewerPlugin):
    """Viewer-side: draws the overlay window, frames the camera on the arm, and reads the page's keys."""

    def __init__(self, ready: threading.Event) -> None:
        self._ready = ready
        self.overlay = Overlay()
        self.address: tuple[str, int] | None = None
        self.keys = BrowserKeys()

    @_messages.handler
    def on_init(self, event: _viewer_protocol.ViewerInitEvent) -> None:
        self.address = event.viewer.bound_address
        self._ready.set()

    @_messages.handler
    def on_model(self, event: _messages.PostModelEvent) -> None:
        cam = self.viewer.camera
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = (0.45, 0.0, 0.15)
        cam.distance, cam.azimuth, cam.elevation = 1.7, 60.0, -25.0

    @_messages.handler
    def on_overlay(self, snapshot: OverlaySnapshot) -> None:
        self.overlay = snapshot.overlay

    @_messages.handler
    def on_gui(self, event: _messages.BuildGuiEvent) -> None:
        self.keys.poll()
        imgui.SetNextWindowPos(imgui.Vec2(12, 12))
        imgui.SetNextWindowBgAlpha(0.65)
        flags = (int(imgui.WindowFlags.NoDecoration) | int(imgui.WindowFlags.AlwaysAutoResize)
                 | int(imgui.WindowFlags.NoInputs) | int(imgui.WindowFlags.NoSavedSettings))
        imgui.Begin("ula teleop", None, flags)
        for key, value in self.overlay.lines():
            imgui.Text(f"{key:<8}{value}")
        imgui.End()


class WebView(Viewer):
    """Browser view on ``http://localhost:PORT/`` (127.0.0.1 only).

    Args:
        fps: most state updates per second sent to the browser.
        port: TCP port, 0 = the first free one from 8080.
        title: page title.
    """

    name = "web"

    def __init__(self, fps: float = 30.0, port: int = 0, title: str = "ula teleop") -> None:
        super().__init__(fps)
        self.port = port
        self.title = title
        self._handle: Any = None
        self._plugin: _OverlayPlugin | None = None

    def open(self, model: mujoco.MjModel, data: mujoco.MjData, scene_xml: str | Path | None = None) -> None:
        super().open(model, data, scene_xml)
        ready = threading.Event()
        self._plugin = _OverlayPlugin(ready)
        config = _viewer_protocol.ViewerConfig(title=self.title, gfx="web", http_port=self.port)

        def target(endpoint: Any) -> None:
            _viewer_protocol.run_viewer_loop(LoopbackWebViewer(config, endpoint, plugins=[self._plugin]))

        self._handle = _launch_thread.launch_thread(target)
        if not ready.wait(20.0) or self._plugin.address is None:
            self.close()
            raise ViewerError(f"the web viewer did not start (port {self.port or '8080+'} taken?)")
        if not _wait_listening(self._plugin.address, timeout_s=20.0):
            self.close()
            raise ViewerError(f"the web viewer bound {self._plugin.address} but never accepted connections")
        self._handle.sync(self.model, self.data)

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) the page is served on."""
        assert self._plugin is not None and self._plugin.address is not None
        return self._plugin.address

    @property
    def url(self) -> str:
        return f"http://localhost:{self.address[1]}/"

    @property
    def keys(self) -> BrowserKeys:
        """The page's keyboard (after :meth:`open`)."""
        if self._plugin is None:
            raise ViewerError("the browser view is not open")
        return self._plugin.keys

    def _show(self, overlay: Overlay) -> None:
        handle = self._handle
        if handle is None or not handle.is_running():  # closed or gone: the loop sees is_running() and ends
            return
        handle.send_to_viewer(OverlaySnapshot(overlay=overlay))
        handle.sync(self.model, self.data)

    def is_running(self) -> bool:
        return self._handle is not None and self._handle.is_running()

    def close(self) -> None:
        if self._handle is not None:
            handle, self._handle = self._handle, None
            handle.close()


class BrowserKeyboardDevice(InputDevice):
    """Keys pressed in the browser view's page as a stick, for a machine with neither a gamepad nor a desktop:
    the same keys as :class:`ula.teleop.gamepad.KeyboardDevice`. Click the page once so it has the focus.

    A reading's time is that of the page's latest frame, so a closed or frozen page stops the arm (watchdog).

    Args:
        view: the session's browser view (opened before the first :meth:`read`).
        stick: deadband and scaling of the key-made stick.
    """

    name = "browser keyboard"
    controls = f"{KEY_HELP} (click the page first)"

    def __init__(self, view: WebView, stick: StickConfig | None = None) -> None:
        self.view = view
        self.stick = stick or StickConfig()

    def connect(self) -> None:
        if not isinstance(self.view, WebView):
            raise DeviceError("browser keys need the browser view (--viewer web)")

    def read(self) -> InputSample:
        held, pressed, t = self.view.keys.take()
        raw = keys_to_stick(held)
        return InputSample(t=-float("inf") if t is None else t, u=apply_stick(raw, self.stick), raw=raw,
                           actions=tuple(KEY_ACTIONS[k] for k in pressed), connected=self.view.is_running())

    def close(self) -> None:
        pass

