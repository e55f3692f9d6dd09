"""Only the operator's own page reaches the browser view, and its keys age from when the page saw them.

Requests go over plain sockets and ``http.client`` (no browser needed, so they run in CI): a foreign Host, a foreign
or missing Origin on a websocket handshake, and a missing or wrong token are refused before anything is served. In
headless Chromium (skipped where none is installed), a page of another local origin, in the same browser as the
operator's page and so with its cookie, opens no websocket, reads nothing and cannot move the arm.
"""

from __future__ import annotations

import dataclasses
import http.client
import http.server
import json
import socket
import subprocess
import threading
import time

import pytest
from chromium import Chromium, chromium_executable
from helpers import assert_one_line_error

pytest.importorskip("mujoco.studio", reason="the browser view needs mujoco.studio (mujoco >= 4); this mujoco has none")

from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from ula import envs
from ula.cli import main
from ula.teleop.backend import SimBackend
from ula.teleop.devices import KEY_HELP, Action, InputSample
from ula.teleop.ee_control import EndEffectorMapping
from ula.teleop.loop import TeleopConfig, run_session
from ula.teleop.web import CLOSE_TAKEN_OVER, KEYS_PATH, BrowserKeyboardDevice, PageClock, WebView

WS_KEY = "dGhlIHNhbXBsZSBub25jZQ=="  # RFC 6455's sample key: the server only echoes a hash of it


@pytest.fixture(scope="module")
def session():
    """A simulated arm and its browser view, shared by this module's tests (each leaves the view as it found it)."""
    backend = SimBackend(envs.make("opening").unwrapped, {}, seed=0)
    view = WebView(fps=20)
    view.open(backend.model, backend.data)
    yield backend, view
    view.close()
    backend.close()


def _get(port: int, target: str, host: str | None = None, **headers: str) -> tuple[int, dict[str, str], bytes]:
    """(status, headers, body) of ``GET target`` to the view, with ``Host: host`` (the view's own by default)."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        conn.request("GET", target, headers={"Host": host or f"localhost:{port}", **headers})
        response = conn.getresponse()
        return response.status, {k.lower(): v for k, v in response.getheaders()}, response.read()
    finally:
        conn.close()


def _handshake(port: int, target: str, origin: str | None = None, cookie: str | None = None,
               host: str | None = None) -> int:
    """HTTP status of a websocket opening handshake to the view (101: accepted), over a raw socket."""
    lines = [f"GET {target} HTTP/1.1", f"Host: {host or f'localhost:{port}'}", "Upgrade: websocket",
             "Connection: Upgrade", f"Sec-WebSocket-Key: {WS_KEY}", "Sec-WebSocket-Version: 13"]
    if origin is not None:
        lines.append(f"Origin: {origin}")
    if cookie is not None:
        lines.append(f"Cookie: {cookie}")
    with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        reply = b""
        while b"\r\n" not in reply:
            chunk = sock.recv(4096)
            if not chunk:
                break
            reply += chunk
    return int(reply.split(b" ", 2)[1])


def _cookie(view: WebView) -> str:
    """The cookie the tokened page sets."""
    status, headers, _ = _get(view.address[1], f"/?token={view.token}")
    assert status == 200
    return headers["set-cookie"].split(";")[0]


@pytest.mark.parametrize("host", ["evil.example", "evil.example:{port}", "localhost:{other}", "localhost",
                                  "127.0.0.1:{other}", "0.0.0.0:{port}"])
def test_a_request_naming_another_host_is_refused_before_anything_is_served(session, host):
    _, view = session
    port = view.address[1]
    host = host.format(port=port, other=port + 1)
    for target in (f"/?token={view.token}", "/model", "/web_client.js"):
        status, headers, body = _get(port, target, host=host, Cookie=_cookie(view))
        assert status == 421 and b"<html" not in body.lower() and "set-cookie" not in headers, (target, status)
    assert _handshake(port, f"/state?token={view.token}", origin=f"http://localhost:{port}", host=host) == 421
    for own in (f"localhost:{port}", f"127.0.0.1:{port}", f"LOCALHOST:{port}"):  # the view's own names are served
        status, _, body = _get(port, f"/?token={view.token}", host=own)
        assert status == 200 and b"<html" in body.lower(), own


def test_without_the_token_nothing_is_served_and_no_response_allows_other_origins(session):
    _, view = session
    port = view.address[1]
    for target in ("/", "/index.html", "/model", "/web_client.js", "/favicon.ico", "/?token=", "/?token=wrong",
                   f"/?token={view.token[:-1]}"):
        status, headers, body = _get(port, target)
        assert status == 403 and b"<html" not in body.lower() and "set-cookie" not in headers, target
        assert _get(port, target, Cookie=f"ula-token-{port}=wrong")[0] == 403
    status, headers, body = _get(port, f"/?token={view.token}")
    assert status == 200 and b"<html" in body.lower() and KEYS_PATH.encode() in body  # the page, with the keys script
    assert KEY_HELP.encode() in body  # and the list of its keys
    cookie = headers["set-cookie"]
    assert cookie.startswith(f"ula-token-{port}={view.token};") and "HttpOnly" in cookie and "SameSite=Strict" in cookie
    for target in ("/model", "/web_client.js", "/?sid=abc"):  # the page's own requests carry the cookie
        status, headers, body = _get(port, target, Cookie=cookie.split(";")[0])
        assert status == 200 and body, target
        assert "access-control-allow-origin" not in headers, headers
        assert headers["cross-origin-resource-policy"] == "same-origin" and headers["x-frame-options"] == "DENY"
    # a same-origin request may say so; another origin, even with the cookie, gets nothing
    assert _get(port, "/model", Cookie=cookie.split(";")[0], Origin=f"http://localhost:{port}")[0] == 200
    assert _get(port, "/model", Cookie=cookie.split(";")[0], Origin=f"http://localhost:{port + 1}")[0] == 403


@pytest.mark.parametrize("path", ["/state", "/ui", KEYS_PATH])
def test_a_websocket_handshake_needs_the_views_own_origin_and_its_token(session, path):
    _, view = session
    port = view.address[1]
    cookie = _cookie(view)
    own = f"http://localhost:{port}"
    for origin in ("http://evil.example", f"http://localhost:{port + 1}", f"http://127.0.0.1:{port + 1}",
                   f"https://localhost:{port}", "null", None):
        assert _handshake(port, path, origin=origin, cookie=cookie) == 403, origin
    assert _handshake(port, path, origin=own) == 403  # no token
    assert _handshake(port, path, origin=own, cookie=f"ula-token-{port}=wrong") == 403
    assert _handshake(port, f"{path}?token=wrong", origin=own) == 403
    # the view's own page, with the cookie or the token, is let in
    assert _handshake(port, path, origin=own, cookie=cookie) == 101
    assert _handshake(port, f"{path}?token={view.token}", origin=f"http://127.0.0.1:{port}") == 101


def test_a_model_dropped_on_the_page_is_refused(session):
    _, view = session
    port = view.address[1]
    assert _handshake(port, "/drop", origin=f"http://localhost:{port}", cookie=_cookie(view)) == 403


def test_the_page_clock_maps_a_late_message_to_when_the_page_sent_it():
    clock = PageClock()
    # page clock 1000 s behind the server's; deliveries of 5 ms, 2 ms, 30 ms
    assert clock.to_monotonic(0.0, 1000.005) == pytest.approx(1000.005)
    assert clock.to_monotonic(0.1, 1000.102) == pytest.approx(1000.102)  # faster: the offset shrinks
    assert clock.to_monotonic(0.2, 1000.230) == pytest.approx(1000.202)  # 28 ms later than the fastest: 28 ms old
    # a message delivered a second late (998 ms later than the fastest) maps that long before its arrival
    assert 1001.3 - clock.to_monotonic(0.3, 1001.3) == pytest.approx(0.998, abs=2e-4)
    # mapped times never lie after the arrival, and a slow page clock (drift) does not age readings without bound
    drifting = PageClock()
    for i in range(1001):  # 100 s with the page's clock 50 ppm slow
        page_s = 0.1 * i * (1 - 50e-6)
        t = drifting.to_monotonic(page_s, 5.0 + 0.1 * i)
        assert t <= 5.0 + 0.1 * i + 1e-12
    assert 5.0 + 100.0 - t < 0.001


class _Quittable(BrowserKeyboardDevice):
    """The browser keyboard, which quits the session once ``stop`` is set."""

    def __init__(self, view: WebView) -> None:
        super().__init__(view)
        self.stop = threading.Event()

    def read(self) -> InputSample:
        sample = super().read()
        return dataclasses.replace(sample, actions=(Action.QUIT,)) if self.stop.is_set() else sample


def _start_session(backend, view: WebView, duration_s: float):
    """Start a teleop session on the browser keys in a thread; returns the call that quits it, waits for it and
    gives its result."""
    device = _Quittable(view)
    device.connect()
    result: dict = {}
    worker = threading.Thread(target=lambda: result.update(res=run_session(
        backend, device, EndEffectorMapping(), view, TeleopConfig(duration_s=duration_s))), daemon=True)
    worker.start()

    def stop():
        device.stop.set()
        worker.join(10)
        return result.get("res")

    return stop


def _keys_socket(view: WebView):
    port = view.address[1]
    return connect(f"ws://127.0.0.1:{port}{KEYS_PATH}?token={view.token}", origin=f"http://127.0.0.1:{port}",
                   open_timeout=10)


def test_old_page_stamps_stop_the_arm_while_messages_still_arrive(session):
    """The page's messages keep coming, holding a key, but stamped a second before they arrive (a link that lags):
    the watchdog judges them by the page's time and stops the arm."""
    backend, view = session
    stop = _start_session(backend, view, 30)
    try:
        with _keys_socket(view) as ws:
            t0 = time.monotonic()

            def pump(seconds: float, held: list[str], behind: float) -> None:
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    ws.send(json.dumps({"t": (time.monotonic() - t0 - behind) * 1e3, "held": held, "pressed": []}))
                    time.sleep(0.05)

            pump(0.4, [], 0.0)  # released: the watchdog arms
            x0 = backend.state().ee[0]
            pump(1.0, ["down"], 0.0)  # fresh: the hand comes toward the person
            moved = x0 - backend.state().ee[0]
            n0 = view.keys.messages
            pump(0.6, ["down"], 1.0)  # still held, each message a second old
            x1 = backend.state().ee[0]
            pump(0.6, ["down"], 1.0)
            still = abs(backend.state().ee[0] - x1)
            arrived = view.keys.messages - n0
            held, _, t = view.keys.take()
            age = time.monotonic() - t
    finally:
        res = stop()
    assert moved > 0.02, moved
    assert arrived >= 10 and held == {"down"}  # messages kept arriving, holding the key
    assert age > 0.9, age  # judged by the page's stamp, not the arrival
    assert still < 0.002, still  # and the arm stood still
    assert res.reason == "quit"


def test_a_newer_page_takes_the_keys_from_an_older_one(session):
    _, view = session
    with _keys_socket(view) as first:
        first.send(json.dumps({"t": 0.0, "held": ["left"], "pressed": []}))
        deadline = time.monotonic() + 5
        while view.keys.take()[0] != {"left"} and time.monotonic() < deadline:
            time.sleep(0.02)
        assert view.keys.take()[0] == {"left"}
        with _keys_socket(view) as second:
            with pytest.raises(ConnectionClosed) as closed:
                first.recv(timeout=5)
            assert closed.value.rcvd is not None and closed.value.rcvd.code == CLOSE_TAKEN_OVER
            second.send(json.dumps({"t": 0.0, "held": ["right"], "pressed": ["g"]}))
            while view.keys.take()[0] != {"right"} and time.monotonic() < deadline:
                time.sleep(0.02)
            assert view.keys.take()[0] == {"right"}
    deadline = time.monotonic() + 5
    while view.keys.take()[0] and time.monotonic() < deadline:  # the page went away: nothing is held
        time.sleep(0.02)
    assert view.keys.take()[0] == frozenset()


def test_a_keys_socket_of_another_origin_is_refused_by_the_client_library_too(session):
    _, view = session
    port = view.address[1]
    with pytest.raises(InvalidStatus) as refused:
        connect(f"ws://127.0.0.1:{port}{KEYS_PATH}?token={view.token}", origin="http://evil.example", open_timeout=10)
    assert refused.value.response.status_code == 403


def test_teleop_on_a_taken_port_is_one_line(capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        code = main(["teleop", "opening", "--viewer", "web", "--port", str(port), "--mode", "end-effector",
                     "--device", "keyboard", "--no-log"])
    captured = capsys.readouterr()
    assert_one_line_error(subprocess.CompletedProcess([], code, captured.out, captured.err),
                          f"port {port} is taken", "--port")


_PROBE_JS = """
async function probe(target, paths) {
  const results = {};
  await Promise.all(paths.map((path) => new Promise((done) => {
    const r = results[path] = {opened: false, closed: null};
    const ws = new WebSocket("ws://" + target + path);
    ws.onopen = () => {
      r.opened = true;
      ws.send("request_control");
      ws.send(JSON.stringify({t: performance.now(), held: ["down"], pressed: []}));
      setTimeout(() => ws.close(), 1500);
    };
    ws.onclose = (e) => { r.closed = e.code; done(); };
    setTimeout(done, 8000);
  })));
  try {
    const bytes = await (await fetch("http://" + target + "/model", {credentials: "include"})).arrayBuffer();
    results.model = "read " + bytes.byteLength;
  } catch (e) {
    results.model = "blocked";
  }
  return results;
}
"""


class _OtherSite(http.server.BaseHTTPRequestHandler):
    """A page of another origin (another port of localhost): it only defines ``probe``."""

    def do_GET(self) -> None:
        body = f"<!doctype html><html><body><script>{_PROBE_JS}</script></body></html>".encode()
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args: object) -> None:
        pass


# ~25 s: Chromium start, WebAssembly load, the two pages' probes (skips without Chromium; slow, as the browser tests
# of tests/test_teleop_web.py)
@pytest.mark.slow
def test_a_page_of_another_origin_gets_no_connection_and_cannot_move_the_arm(session):
    exe = chromium_executable()
    if exe is None:
        pytest.skip("chromium is not installed (Debian: apt-get install -y chromium)")
    backend, view = session
    port = view.address[1]
    other = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _OtherSite)
    threading.Thread(target=other.serve_forever, daemon=True).start()
    stop = _start_session(backend, view, 120)
    chrome = Chromium(exe, view.url)  # the operator's page: its cookie is now in this browser
    try:
        deadline = time.monotonic() + 45
        while view.keys.take()[2] is None and time.monotonic() < deadline:  # its keys script connected
            time.sleep(0.2)
        assert view.keys.take()[2] is not None, "the operator's page never sent its keys"
        evil = chrome.open(f"http://localhost:{other.server_address[1]}/")
        while evil.evaluate("typeof probe") != "function" and time.monotonic() < deadline:
            time.sleep(0.2)
        x0 = backend.state().ee.copy()
        theirs = evil.evaluate(f"probe('localhost:{port}', ['/state', '/ui', '{KEYS_PATH}', '/drop'])")
        moved = float(abs(backend.state().ee - x0).max())
        ours = chrome.page.evaluate(f"{_PROBE_JS}; probe('localhost:{port}', ['/state'])")  # the same, from the view
        operator_keys_alive = time.monotonic() - view.keys.take()[2] < 0.5
    finally:
        res = stop()
        chrome.close()
        other.shutdown()
    for path in ("/state", "/ui", KEYS_PATH, "/drop"):
        assert theirs[path]["opened"] is False, (path, theirs)
    assert theirs["model"] == "blocked", theirs
    assert moved < 1e-3, moved
    assert ours["/state"]["opened"] is True and ours["model"].startswith("read "), ours  # the check is the origin
    assert operator_keys_alive  # the other page did not take the keys from the operator's
    assert res.reason == "quit"
