"""A browser view of the session, for the operator's own page only, built on MuJoCo's web viewer.

``mujoco.studio`` (mujoco >= 4) serves a WebAssembly viewer over HTTP and websockets: the page, the model, the
UI stream (/ui), the state stream (/state) and file drops (/drop), all on one port. As shipped it binds all
interfaces, answers a request whatever its Host header says, sends ``Access-Control-Allow-Origin: *``, and gives
its controller slot (whose keys drove the arm) to any page that opens its websockets, so any page open in the
operator's browser, or any machine on the network, could watch the session and drive the arm. Here only the page
opened from the URL ``ula teleop`` prints reaches the view:

* **Loopback**: :class:`LoopbackWebViewer` binds 127.0.0.1 only.
* **Host**: a request (page, model, websocket handshake) whose ``Host`` is not ``localhost``, ``127.0.0.1`` or
  ``[::1]`` with the bound port is refused (421) before anything is served: a DNS-rebinding page, whose requests
  name its own domain, gets nothing.
* **Origin**: a websocket handshake must carry the view's own ``Origin`` (``http://localhost:PORT`` or
  ``http://127.0.0.1:PORT``); any other, or none, is refused (403), and so is an HTTP request that names another
  origin. No response carries ``Access-Control-Allow-Origin``, resources are same-origin only
  (``Cross-Origin-Resource-Policy``) and the page may not be framed.
* **Token**: each view draws a secret (:func:`secrets.token_urlsafe`) and prints ``http://localhost:PORT/?token=...``
  (:attr:`WebView.url`). A request must carry it, in the query or in the cookie that the first tokened request
  sets (HttpOnly, SameSite=Strict, named after the port); without it the answer is 403. Cookies do not tell ports
  apart, so a page of another local server would send the cookie too: the Origin check is what refuses it.
* /drop (loading a model by dropping a file onto the page) is refused: a teleop view loads no models.

The keys that drive the arm come over the view's own websocket, :data:`KEYS_PATH`, from a small script added to
the served page (:func:`_page_script`): on every key event, and every :data:`HEARTBEAT_MS` besides, it sends the
keys held, the action keys pressed since its last message, and the time by the page's own clock
(``performance.now()``, or the key event's own time stamp). :class:`PageClock` maps that clock onto
``time.monotonic()``, so a reading's age counts from when the page last saw the keys, not from when the server
got round to reading them: a page that freezes, a link that lags, a server thread that falls behind all make the
reading old, and the loop's watchdog stops the arm (``ula.teleop.safety.Watchdog``). A page that loses the focus
or is hidden reports its keys released.

How it hooks into mujoco.studio: its server builds its request handlers inside ``web_server._run_server`` and
hands them to ``websockets``' ``serve``. :class:`LoopbackWebViewer` makes its server a :class:`_GuardedServer`,
which runs that same function with one global name rebound, ``serve``, to :meth:`_Guard.serve`, which wraps mujoco's ``process_request`` (the checks above, the added
script, the cookie), ``process_response`` (the headers) and connection handler (the keys' websocket). Everything
else is mujoco.studio's own code, unchanged; the tests in ``tests/test_teleop_web_security.py`` fail if a mujoco
release stops calling the hooks.

For another machine, tunnel the port over SSH with the same number on both ends (``ssh -L PORT:localhost:PORT
host``) and open the printed URL there: the Host check wants the view's own port.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import hmac
import http.cookies
import json
import logging
import math
import secrets
import socket
import threading
import time
import types
import urllib.parse
from collections.abc import Callable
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
KEYS_PATH = "/ula/keys"
"""Websocket path of the page's stamped keys."""
HEARTBEAT_MS = 50
"""The page sends its keys at least this often (ms), so that a silent page is a stale one."""
CLOSE_TAKEN_OVER = 4010
"""Websocket close code for a keys stream that a newer page of the view took over (its script stays quiet)."""
PAGE_CLOCK_DRIFT = 1e-4
"""How fast (s/s) :class:`PageClock` lets its offset grow, so that a page clock running slow against the server's
(another machine, at most this rate) is not slowly judged stale; a late message still ages at once."""

_log = logging.getLogger(__name__)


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
        from mujoco.studio.web import web_server
    except ImportError as exc:
        raise ViewerError(f"this mujoco ({mujoco.__version__}) has no web viewer (mujoco.studio, mujoco >= 4); "
                          "use --viewer native or none") from exc
    return launch_thread, messages, plugin, viewer_protocol, web_viewer, web_server


_launch_thread, _messages, _plugin, _viewer_protocol, _web_viewer, _web_server = _studio()
from mujoco.studio.dear_imgui import dear_imgui as imgui
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response


class PageClock:
    """Maps one page's clock onto ``time.monotonic()``, from the messages of one keys stream.

    The offset is the least (arrival time - page time) seen: the clocks' difference plus the fastest delivery. A
    message that arrives later than the fastest one maps to a time before its arrival by just that much, so it
    counts as that much older. The offset may grow by :data:`PAGE_CLOCK_DRIFT` per second (clock drift); mapped
    times never lie after their arrival.
    """

    def __init__(self) -> None:
        self.offset: float | None = None
        self._last = 0.0

    def to_monotonic(self, page_s: float, received: float) -> float:
        """The ``time.monotonic()`` time of page time ``page_s`` (s) of a message that arrived at ``received``."""
        lag = received - page_s
        if self.offset is None:
            self.offset = lag
        else:
            self.offset = min(self.offset + PAGE_CLOCK_DRIFT * max(0.0, received - self._last), lag)
        self._last = received
        return page_s + self.offset


class BrowserKeys:
    """The browser page's keys, as its latest message gave them (thread-safe).

    ``held``: keys of :data:`ula.teleop.devices.KEY_AXES` down; ``pressed``: presses of
    :data:`ula.teleop.devices.KEY_ACTIONS` since the last :meth:`take`; ``t``: when the page saw them, by its
    clock mapped to ``time.monotonic()`` (None before a page connected). A page that closes, freezes or lags
    leaves ``t`` behind, so the readings go stale and the loop's watchdog stops the arm.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._held: frozenset[str] = frozenset()
        self._pressed: list[str] = []
        self._t: float | None = None
        self.messages = 0
        """Messages taken in (tests and benchmarks watch it)."""

    def update(self, t: float, held: frozenset[str], pressed: list[str]) -> None:
        """A message of the page: keys held and pressed as of ``t`` (``time.monotonic()`` clock)."""
        with self._lock:
            self._held, self._t = held, t
            self._pressed += pressed
            self.messages += 1

    def release(self) -> None:
        """The page went away: no key is held (its time stays, so the reading ages)."""
        with self._lock:
            self._held = frozenset()

    def take(self) -> tuple[frozenset[str], list[str], float | None]:
        """(held keys, presses since the previous call, time of the latest message)."""
        with self._lock:
            pressed, self._pressed = self._pressed, []
            return self._held, pressed, self._t


def _reading(message: str | bytes) -> tuple[float, frozenset[str], list[str]] | None:
    """(page time s, held keys, pressed keys) of a keys message, or None if it is not one."""
    if not isinstance(message, str) or len(message) > 4096:
        return None
    try:
        data = json.loads(message)
    except ValueError:
        return None
    if not isinstance(data, dict):
        return None
    t, held, pressed = data.get("t"), data.get("held"), data.get("pressed", [])
    if (isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t)
            or not isinstance(held, list) or not isinstance(pressed, list)):
        return None
    return (t / 1000.0, frozenset(k for k in held if isinstance(k, str) and k in KEY_AXES),
            [k for k in pressed if isinstance(k, str) and k in KEY_ACTIONS])


def _page_script() -> bytes:
    """The script added to the served page: lists the keys in a corner of the page, and sends the keys held and
    pressed, stamped with the page's clock, to :data:`KEYS_PATH`."""
    config = json.dumps({"axes": sorted(KEY_AXES), "actions": sorted(KEY_ACTIONS), "path": KEYS_PATH,
                         "heartbeat": HEARTBEAT_MS, "takenOver": CLOSE_TAKEN_OVER,
                         "help": f"keys: {KEY_HELP} (click the page first)"})
    return f"""<script>
/* ula teleop: the keys held and pressed in this page, stamped with the page's own clock, to the teleop loop. */
(() => {{
  const C = {config};
  const AXES = new Set(C.axes), ACTIONS = new Set(C.actions);
  const NAMES = {{ArrowUp: "up", ArrowDown: "down", ArrowLeft: "left", ArrowRight: "right", Tab: "tab",
                 Space: "space", Escape: "escape"}};
  const held = new Set();
  let pressed = [], ws = null;
  const keyName = (e) => NAMES[e.code] || (/^Key[A-Z]$/.test(e.code) ? e.code.slice(3).toLowerCase() : null);
  const stamp = (e) => {{
    const now = performance.now();
    return e && Number.isFinite(e.timeStamp) && e.timeStamp > 0 && e.timeStamp <= now ? e.timeStamp : now;
  }};
  function send(t) {{
    if (!ws || ws.readyState !== WebSocket.OPEN) return;
    ws.send(JSON.stringify({{t: t, held: [...held], pressed: pressed}}));
    pressed = [];
  }}
  window.addEventListener("keydown", (e) => {{
    const name = keyName(e);
    if (name === null) return;
    if (AXES.has(name)) held.add(name);
    if (ACTIONS.has(name) && !e.repeat) pressed.push(name);
    send(stamp(e));
  }}, true);
  window.addEventListener("keyup", (e) => {{
    const name = keyName(e);
    if (name !== null && held.delete(name)) send(stamp(e));
  }}, true);
  const releaseAll = () => {{ held.clear(); send(performance.now()); }};
  window.addEventListener("blur", releaseAll);
  window.addEventListener("pagehide", releaseAll);
  document.addEventListener("visibilitychange", () => {{ if (document.hidden) releaseAll(); }});
  function connect() {{
    const socket = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + C.path);
    socket.onopen = () => {{ ws = socket; pressed = []; send(performance.now()); }};
    socket.onclose = (e) => {{
      if (ws === socket) ws = null;
      if (e.code !== C.takenOver) setTimeout(connect, 1000);
    }};
  }}
  connect();
  setInterval(() => send(performance.now()), C.heartbeat);
  const legend = () => {{
    const box = document.createElement("div");
    box.id = "ula-keys";
    box.textContent = C.help;
    box.style.cssText = "position:fixed;right:8px;top:8px;z-index:10;padding:4px 8px;pointer-events:none;" +
      "background:rgba(0,0,0,0.6);color:#fff;font:13px monospace;border-radius:4px";
    document.body.appendChild(box);
  }};
  if (document.body) legend(); else document.addEventListener("DOMContentLoaded", legend);
}})();
</script>
""".encode()


def _split(target: str) -> tuple[str, str]:
    """(path, query) of a request target."""
    path, _, query = target.partition("?")
    return path, query


def _is_upgrade(request: Request) -> bool:
    return any(opt.strip().lower() == "upgrade"
               for value in request.headers.get_all("Connection") for opt in value.split(","))


def _plain(status: int, reason: str, text: str) -> Response:
    body = (text + "\n").encode()
    return Response(status, reason, Headers([("Content-Type", "text/plain; charset=utf-8"),
                                             ("Content-Length", str(len(body))), ("Cache-Control", "no-store")]),
                    body)


def _drop_header(headers: Headers, name: str) -> None:
    with contextlib.suppress(KeyError):
        del headers[name]


class _Guard:
    """The checks every request to the view passes, and the view's keys websocket.

    Args:
        port: the port the view is bound to.
        token: the session's secret.
        keys: where the page's keys go.
    """

    def __init__(self, port: int, token: str, keys: BrowserKeys) -> None:
        names = ("localhost", "127.0.0.1", "[::1]")
        self.hosts = frozenset([f"{name}:{port}" for name in names] + (list(names) if port == 80 else []))
        self.origins = frozenset(f"http://{host}" for host in self.hosts)
        self.token = token
        self.cookie = f"ula-token-{port}"
        self.keys = keys
        self._active: Any = None  # the keys stream that drives the arm (server thread only)
        self._tasks: set[asyncio.Task[Any]] = set()
        self._logged: set[str] = set()

    def _token_ok(self, request: Request, query: str) -> bool:
        given = urllib.parse.parse_qs(query).get("token", [])
        cookies = http.cookies.SimpleCookie()
        for header in request.headers.get_all("Cookie"):
            with contextlib.suppress(http.cookies.CookieError):
                cookies.load(header)
        if self.cookie in cookies:
            given.append(cookies[self.cookie].value)
        expected = self.token.encode()
        return any(hmac.compare_digest(value.encode(), expected) for value in given)

    def refusal(self, request: Request) -> Response | None:
        """The answer to a request that may not reach the view, or None if it may."""
        hosts = request.headers.get_all("Host")
        if len(hosts) != 1 or hosts[0].strip().lower() not in self.hosts:
            return self._refuse(421, "Misdirected Request", "host", "this view answers to localhost only")
        if not request.path.startswith("/"):
            return self._refuse(400, "Bad Request", "target", "absolute request targets are not served")
        origins = request.headers.get_all("Origin")
        if len(origins) > 1 or (origins and origins[0].strip().lower() not in self.origins) or (
                not origins and _is_upgrade(request)):
            return self._refuse(403, "Forbidden", "origin", "only the view's own page may connect")
        path, query = _split(request.path)
        if not self._token_ok(request, query):
            return self._refuse(403, "Forbidden", "token",
                                "missing or wrong token: open the URL that `ula teleop` printed (.../?token=...)")
        if path == "/drop":
            return self._refuse(403, "Forbidden", "drop", "a teleop view loads no models")
        return None

    def _refuse(self, status: int, reason: str, kind: str, text: str) -> Response:
        if kind not in self._logged:  # once per kind: a probing page must not flood the terminal
            self._logged.add(kind)
            _log.warning("ula teleop browser view: refused a request (%s): %s", kind, text)
        return _plain(status, reason, text)

    def process_request(self, inner: Callable[..., Response | None] | None) -> Callable[..., Response | None]:
        """mujoco's ``process_request`` behind the checks, with the keys script added to the page."""

        def process(connection: Any, request: Request) -> Response | None:
            refused = self.refusal(request)
            if refused is not None:
                return refused
            path, query = _split(request.path)
            if path == KEYS_PATH:
                return None if _is_upgrade(request) else _plain(426, "Upgrade Required", "websocket only")
            response = inner(connection, request) if inner is not None else None
            if response is None or response.status_code != 200:
                return response
            if path in ("/", "/index.html") and response.headers.get("Content-Type", "").startswith("text/html"):
                response = _with_script(response)
            if "token" in urllib.parse.parse_qs(query):
                response.headers["Set-Cookie"] = f"{self.cookie}={self.token}; Path=/; HttpOnly; SameSite=Strict"
            return response

        return process

    @staticmethod
    def process_response(inner: Callable[..., Response | None] | None) -> Callable[..., Response]:
        """mujoco's ``process_response``, then no cross-origin access and no framing on any response."""

        def process(connection: Any, request: Request, response: Response) -> Response:
            out = (inner(connection, request, response) if inner is not None else None) or response
            for name in ("Access-Control-Allow-Origin", "Cross-Origin-Resource-Policy", "X-Frame-Options",
                         "Content-Security-Policy", "Referrer-Policy"):
                _drop_header(out.headers, name)
            out.headers["Cross-Origin-Resource-Policy"] = "same-origin"
            out.headers["X-Frame-Options"] = "DENY"
            out.headers["Content-Security-Policy"] = "frame-ancestors 'none'"
            out.headers["Referrer-Policy"] = "no-referrer"
            return out

        return process

    def handler(self, inner: Callable[[Any], Any]) -> Callable[[Any], Any]:
        """mujoco's websocket handler, with :data:`KEYS_PATH` answered here."""

        async def handle(ws: Any) -> None:
            if ws.request is not None and _split(ws.request.path)[0] == KEYS_PATH:
                await self._keys_stream(ws)
            else:
                await inner(ws)

        return handle

    async def _keys_stream(self, ws: Any) -> None:
        """One page's keys; the newest page takes over from an older one (which is closed)."""
        previous, self._active = self._active, ws
        if previous is not None:  # closed in the background: a frozen page must not hold up this one
            task = asyncio.ensure_future(previous.close(CLOSE_TAKEN_OVER, "another page of this view took the keys"))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)
        clock = PageClock()
        try:
            async for message in ws:
                received = time.monotonic()
                if ws is not self._active:
                    break
                reading = _reading(message)
                if reading is not None:
                    page_s, held, pressed = reading
                    self.keys.update(clock.to_monotonic(page_s, received), held, pressed)
        except ConnectionClosed:
            pass
        finally:
            if self._active is ws:
                self._active = None
                self.keys.release()

    def serve(self, handler: Callable[[Any], Any], *args: Any, process_request: Any = None,
              process_response: Any = None, **kwargs: Any) -> Any:
        """``websockets.asyncio.server.serve`` as mujoco.studio calls it, with its hooks wrapped."""
        return _web_server.serve(self.handler(handler), *args, process_request=self.process_request(process_request),
                                 process_response=self.process_response(process_response), **kwargs)


def _with_script(response: Response) -> Response:
    """The page with :func:`_page_script` added before ``</body>``."""
    body = bytes(response.body)
    script = _page_script()
    at = body.rfind(b"</body>")
    body = body[:at] + script + body[at:] if at >= 0 else body + script
    headers = Headers([(k, v) for k, v in response.headers.raw_items() if k.lower() != "content-length"])
    headers["Content-Length"] = str(len(body))
    return dataclasses.replace(response, headers=headers, body=body)


class _GuardedServer(_web_server.WebServer):
    """mujoco.studio's web server, run with :class:`_Guard`'s hooks (see the module's docstring)."""

    guard: _Guard

    def start(self) -> None:
        if not self.static_files_dir:  # the base class says why and serves nothing
            super().start()
            return
        run = types.FunctionType(_web_server._run_server.__code__, {**vars(_web_server), "serve": self.guard.serve},
                                 "_run_server")
        self._stop_event.clear()
        self._thread = threading.Thread(target=run, args=(self, self._stop_event), daemon=True)
        self._thread.start()


class LoopbackWebViewer(_web_viewer.WebViewer):
    """MuJoCo's web viewer, bound to 127.0.0.1 only and served through :class:`_Guard`.

    The base class sets ``self._host = '::'`` and binds its socket to it inside ``__init__``; this property
    ignores that assignment, so the bind (and the printed URL banner) use the loopback address.

    Args:
        token: the session's secret, which every request must carry.
        keys: where the page's stamped keys go.
        (the rest as ``mujoco.studio.web_viewer.WebViewer``)
    """

    def __init__(self, config: Any, endpoint: Any, *, token: str, keys: BrowserKeys, plugins: list[Any]) -> None:
        self._token, self._keys = token, keys
        super().__init__(config, endpoint, plugins=plugins)

    @property
    def _host(self) -> str:
        return LOOPBACK

    @_host.setter
    def _host(self, value: str) -> None:
        pass  # the base class's '::' never reaches the socket

    def _create_server(self) -> _web_server.WebServer:
        """The base class's server, as :class:`_GuardedServer` (same construction)."""
        server = super()._create_server()
        server.__class__ = _GuardedServer
        server.guard = _Guard(self._http_sock.getsockname()[1], self._token, self._keys)
        return server

    @property
    def bound_address(self) -> tuple[str, int]:
        """(host, port) the HTTP/websocket server listens on."""
        return self._http_sock.getsockname()[:2]


@dataclasses.dataclass(frozen=True)
class OverlaySnapshot(_messages.Snapshot):
    """The overlay's content, sent from the loop to the viewer thread (latest wins)."""

    overlay: Overlay = dataclasses.field(default_factory=Overlay)


class _OverlayPlugin(_plugin.ViewerPlugin):
    """Viewer-side: draws the overlay window and frames the camera on the arm."""

    def __init__(self, ready: threading.Event) -> None:
        self._ready = ready
        self.overlay = Overlay()
        self.address: tuple[str, int] | None = None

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
        imgui.SetNextWindowPos(imgui.Vec2(12, 12))
        imgui.SetNextWindowBgAlpha(0.65)
        flags = (int(imgui.WindowFlags.NoDecoration) | int(imgui.WindowFlags.AlwaysAutoResize)
                 | int(imgui.WindowFlags.NoInputs) | int(imgui.WindowFlags.NoSavedSettings))
        imgui.Begin("ula teleop", None, flags)
        for key, value in self.overlay.lines():
            imgui.Text(f"{key:<8}{value}")
        imgui.End()


class WebView(Viewer):
    """Browser view on ``http://localhost:PORT/?token=...`` (127.0.0.1 only, the operator's page only).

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
        self.token = secrets.token_urlsafe(32)
        """The session's secret: the page's URL carries it (:attr:`url`)."""
        self._keys = BrowserKeys()
        self._handle: Any = None
        self._plugin: _OverlayPlugin | None = None

    def open(self, model: mujoco.MjModel, data: mujoco.MjData, scene_xml: str | Path | None = None) -> None:
        super().open(model, data, scene_xml)
        ready = threading.Event()
        self._plugin = plugin = _OverlayPlugin(ready)
        config = _viewer_protocol.ViewerConfig(title=self.title, gfx="web", http_port=self.port)
        failed: list[str] = []

        def target(endpoint: Any) -> None:
            try:
                viewer = LoopbackWebViewer(config, endpoint, token=self.token, keys=self._keys, plugins=[plugin])
            except RuntimeError as exc:  # mujoco.studio's answer to a taken port (or every port from 8080 taken)
                failed.append(str(exc))
                ready.set()
                return
            _viewer_protocol.run_viewer_loop(viewer)

        self._handle = _launch_thread.launch_thread(target)
        deadline = time.monotonic() + 20.0
        why = "it did not come up within 20 s"
        try:
            while not ready.wait(0.05) and time.monotonic() < deadline and self._handle.is_running():
                pass
            if plugin.address is None:
                self.close()  # re-raises what ended the viewer thread, if anything did
        except Exception as exc:  # noqa: BLE001 - the viewer thread's own error, said in one line
            why = f"{type(exc).__name__}: {exc}"
        if plugin.address is None:
            self._handle = None
            if failed:
                why = (f"port {self.port} is taken; pass another --port, or --port 0 for the first free one from 8080"
                       if self.port and "in use" in failed[0] else failed[0])
            raise ViewerError(f"the web viewer did not start: {why}")
        if not _wait_listening(plugin.address, timeout_s=20.0):
            self.close()
            raise ViewerError(f"the web viewer bound {plugin.address} but never accepted connections")
        self._handle.sync(self.model, self.data)

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) the page is served on."""
        assert self._plugin is not None and self._plugin.address is not None
        return self._plugin.address

    @property
    def url(self) -> str:
        """The page's address with the session's token: the only URL that opens the view."""
        return f"http://localhost:{self.address[1]}/?token={self.token}"

    @property
    def keys(self) -> BrowserKeys:
        """The page's keyboard (after :meth:`open`)."""
        if self._plugin is None:
            raise ViewerError("the browser view is not open")
        return self._keys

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

    A reading's time is when the page last saw its keys, by the page's clock mapped to ``time.monotonic()``
    (:class:`PageClock`), so a closed, frozen or lagging page stops the arm (watchdog).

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
