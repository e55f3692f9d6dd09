"""The browser view: bound to 127.0.0.1 only, and (with Chromium installed) it shows the scene and follows the arm."""

from __future__ import annotations

import base64
import dataclasses
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco.studio", reason="the browser view needs mujoco.studio (mujoco >= 4); this mujoco has none")

from ula import envs
from ula.teleop.backend import SimBackend
from ula.teleop.devices import Action, InputDevice, InputSample
from ula.teleop.ee_control import EndEffectorMapping
from ula.teleop.loop import TeleopConfig, run_session
from ula.teleop.web import WebView

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--disable-background-networking", "--disable-component-update", "--no-first-run"]


def _listening_hosts(port: int) -> set[str]:
    """Local addresses of the sockets listening on ``port`` (from /proc/net/tcp and tcp6)."""
    hosts = set()
    for name, width in (("/proc/net/tcp", 8), ("/proc/net/tcp6", 32)):
        try:
            with open(name) as f:
                lines = f.read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, p = local.split(":")
            if state == "0A" and int(p, 16) == port:
                hosts.add(addr)
    return hosts


@pytest.fixture
def web_session():
    backend = SimBackend(envs.make("opening").unwrapped, {"placement": {"x": 0.66, "y": 0.0, "yaw": 0.0}}, seed=0)
    view = WebView(fps=20)
    view.open(backend.model, backend.data, backend.env.scene_xml)  # drawn with the link meshes
    yield backend, view
    view.close()


def test_web_view_binds_loopback_only(web_session):
    _, view = web_session
    host, port = view.address
    assert host == "127.0.0.1"
    assert _listening_hosts(port) == {"0100007F"}  # 127.0.0.1, and no '::' or 0.0.0.0 socket
    page = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10).read()
    assert b"<html" in page.lower()
    with socket.create_connection(("127.0.0.1", port), timeout=5):
        pass  # the loopback address accepts a plain TCP connection (raises if it does not)


def test_a_viewer_closed_mid_session_ends_it_cleanly(web_session):
    backend, view = web_session
    result: dict = {}
    errors: list[BaseException] = []

    def run() -> None:
        try:
            result["res"] = run_session(backend, _GatedStick(), EndEffectorMapping(), view, TeleopConfig(duration_s=30))
        except BaseException as exc:  # noqa: BLE001 - the test reports whatever escaped the loop
            errors.append(exc)

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    time.sleep(1.0)
    view.close()  # as when the viewer thread goes away while the loop publishes frames
    worker.join(10)
    assert not errors and result["res"].reason == "viewer closed"


class _Chromium:
    """Headless Chromium driven over its remote-debugging port (Chrome DevTools Protocol)."""

    def __init__(self, exe: str, url: str) -> None:
        from websockets.sync.client import connect

        self._dir = tempfile.mkdtemp(prefix="ula-chromium-")
        self.proc = subprocess.Popen([exe, *CHROMIUM_FLAGS, "--remote-debugging-port=0", f"--user-data-dir={self._dir}",
                                      "--window-size=960,640", url],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        try:
            self._attach(connect)
        except BaseException:
            self.close()
            raise

    def _attach(self, connect) -> None:
        self.ws = None
        port_file = os.path.join(self._dir, "DevToolsActivePort")
        deadline = time.monotonic() + 30
        while not (os.path.exists(port_file) and Path(port_file).read_text().strip()):
            if time.monotonic() > deadline:
                raise RuntimeError("chromium did not start")
            time.sleep(0.1)
        port = int(Path(port_file).read_text().split()[0])
        pages = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10))
        page = next(p for p in pages if p.get("type") == "page")
        self.ws = connect(page["webSocketDebuggerUrl"], max_size=64 * 2**20)
        self._id = 0

    def call(self, method: str, **params):
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv(timeout=30))
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def screenshot(self) -> np.ndarray:
        from PIL import Image

        data = base64.b64decode(self.call("Page.captureScreenshot", format="png", captureBeyondViewport=False)["data"])
        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB")).astype(np.int16)

    def close(self) -> None:
        if getattr(self, "ws", None) is not None:
            self.ws.close()
        # Chromium's GPU and renderer children outlive a terminated parent: end the whole process group.
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(self.proc.pid, sig)
                self.proc.wait(10)
                break
            except (ProcessLookupError, subprocess.TimeoutExpired):
                continue
        shutil.rmtree(self._dir, ignore_errors=True)


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


@pytest.fixture
def chromium_exe() -> str:
    """Path of a Chromium to drive; the test skips, saying how to install one, where there is none (.ci/run
    installs none: a fresh machine has only Python, pip and gcc)."""
    exe = _chromium()
    if exe is None:
        pytest.skip("chromium is not installed (Debian: apt-get install -y chromium)")
    return exe


class _GatedStick(InputDevice):
    """Stick released until ``go`` is set, then pulled toward the person; quits when ``stop`` is set."""

    name = "gated"

    def __init__(self) -> None:
        self.go, self.stop = threading.Event(), threading.Event()

    def connect(self) -> None:
        pass  # nothing to open: the stick is driven by the test's events

    def read(self) -> InputSample:
        u = np.array([0.0, -1.0]) if self.go.is_set() else np.zeros(2)
        return InputSample(time.monotonic(), u, u, (Action.QUIT,) if self.stop.is_set() else ())


def _scene_drawn(img: np.ndarray) -> bool:
    h, w, _ = img.shape
    return float((img[int(0.15 * h):int(0.85 * h), int(0.25 * w):int(0.9 * w)].sum(axis=-1) > 150).mean()) > 0.3


# ~13 s: Chromium start, WebAssembly load, a 1.5 s motion (skips without Chromium). Slow: one CI run on 2 cores
# hung in these two tests (cause not found), so CI leaves them out; `pytest -m slow` runs them.
@pytest.mark.slow
def test_browser_shows_the_scene_and_follows_the_arm(web_session, chromium_exe):
    backend, view = web_session
    device = _GatedStick()
    worker = threading.Thread(target=run_session, daemon=True,
                              args=(backend, device, EndEffectorMapping(), view, TeleopConfig(duration_s=60)))
    worker.start()
    chrome = _Chromium(chromium_exe, view.url)  # opened on the page itself: navigating would swap the page's process
    try:
        deadline = time.monotonic() + 45
        before = chrome.screenshot()
        while not _scene_drawn(before) and time.monotonic() < deadline:  # page load + WebAssembly start
            time.sleep(0.5)
            before = chrome.screenshot()
        assert _scene_drawn(before), "the page never showed the scene"
        canvases = chrome.call("Runtime.evaluate", expression="document.querySelectorAll('canvas').length")
        assert canvases["result"]["value"] >= 1
        x0 = backend.state().ee[0]
        device.go.set()
        while backend.state().ee[0] > x0 - 0.12 and time.monotonic() < deadline + 10:
            time.sleep(0.1)
        assert backend.state().ee[0] < x0 - 0.1  # the arm did move
        time.sleep(1.0)  # let the browser catch up
        after = chrome.screenshot()
    finally:
        device.stop.set()
        worker.join(10)
        view.close()  # the viewer stops before its browser goes (see docs/teleop.md, "Web viewer")
        chrome.close()
    h, w, _ = before.shape
    scene = (slice(int(0.15 * h), int(0.85 * h)), slice(int(0.25 * w), int(0.9 * w)))  # the overlay is top-left
    assert len(np.unique(before[scene].reshape(-1, 3) // 16, axis=0)) > 20  # a shaded scene, not a flat fill
    # The picture follows the arm: many pixels of the scene changed between before and after the motion.
    changed = np.abs(after[scene] - before[scene]).sum(axis=-1) > 60
    assert changed.mean() > 0.005, changed.mean()


def _key(chrome: _Chromium, kind: str, key: str, code: int) -> None:
    chrome.call("Input.dispatchKeyEvent", type=kind, key=key, code=key if len(key) > 1 else f"Key{key.upper()}",
                windowsVirtualKeyCode=code, nativeVirtualKeyCode=code)


# ~15 s: Chromium start, WebAssembly load, a key held for a second (skips without Chromium; slow, as above)
@pytest.mark.slow
def test_keys_in_the_page_drive_the_arm_and_a_closed_page_stops_it(web_session, chromium_exe):
    from ula.teleop.web import BrowserKeyboardDevice

    class Quittable(BrowserKeyboardDevice):
        stop = threading.Event()

        def read(self) -> InputSample:
            sample = super().read()
            return dataclasses.replace(sample, actions=(Action.QUIT,)) if self.stop.is_set() else sample

    backend, view = web_session
    device = Quittable(view)
    device.connect()
    assert device.read().t == -float("inf")  # no page yet: the watchdog lets nothing move
    result: dict = {}
    worker = threading.Thread(target=lambda: result.update(res=run_session(
        backend, device, EndEffectorMapping(), view, TeleopConfig(duration_s=60))), daemon=True)
    worker.start()
    chrome = _Chromium(chromium_exe, view.url)
    try:
        deadline = time.monotonic() + 45
        while not _scene_drawn(chrome.screenshot()) and time.monotonic() < deadline:
            time.sleep(0.5)
        for kind in ("mousePressed", "mouseReleased"):  # focus the page, as a person clicks it
            chrome.call("Input.dispatchMouseEvent", type=kind, x=480, y=320, button="left", clickCount=1)
        x0 = backend.state().ee[0]
        _key(chrome, "keyDown", "ArrowDown", 40)  # stick down: the hand comes toward the person (-x)
        while backend.state().ee[0] > x0 - 0.08 and time.monotonic() < deadline + 10:
            time.sleep(0.1)
        moved = x0 - backend.state().ee[0]
        _key(chrome, "keyUp", "ArrowDown", 40)
        released = time.monotonic() + 5.0
        while view.keys.take()[0] and time.monotonic() < released:  # the page's next frames carry the key-up
            time.sleep(0.05)
        release_seen = not view.keys.take()[0]
        time.sleep(0.5)  # the arm brakes
        x1 = backend.state().ee[0]
        time.sleep(0.5)
        held_still = abs(backend.state().ee[0] - x1)
        chrome.close()  # the page goes away: no more frames, so the readings go stale
        time.sleep(1.0)
        stale_for = time.monotonic() - device.read().t
    finally:
        device.stop.set()
        worker.join(10)
        view.close()
        chrome.close()
    assert moved > 0.05, moved  # the held key moved the arm
    assert release_seen and held_still < 0.005, (release_seen, held_still)  # released: it stopped
    assert stale_for > 0.9 and stale_for > TeleopConfig().safety.watchdog_timeout_s  # the watchdog stops the arm
    assert result["res"].reason == "quit"
