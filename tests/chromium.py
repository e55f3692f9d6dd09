"""Headless Chromium driven over its DevTools protocol: the browser view's tests and benchmarks/bench_web_latency.py.

A real browser is what the view serves, so the tests that the page draws the scene, that its keys drive the arm and
that a page of another origin gets nowhere run in one (they skip where none is installed; Debian: ``apt-get install
-y chromium``).
"""

from __future__ import annotations

import base64
import io
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--disable-background-networking", "--disable-component-update", "--no-first-run"]

KEY_CODES = {"ArrowUp": 38, "ArrowDown": 40, "ArrowLeft": 37, "ArrowRight": 39, "Space": 32, "Tab": 9,
             "Escape": 27}
"""Windows virtual key codes of the non-letter keys the tests press."""


def chromium_executable() -> str | None:
    """A Chromium on PATH, or None."""
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


class Page:
    """One page (tab) of the browser, over its DevTools websocket."""

    def __init__(self, ws_url: str) -> None:
        from websockets.sync.client import connect

        self.ws = connect(ws_url, max_size=64 * 2**20)
        self._id = 0

    def call(self, method: str, **params: Any) -> dict:
        """A DevTools command; its result (events arriving meanwhile are dropped)."""
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv(timeout=30))
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page (promises awaited)."""
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def screenshot(self) -> np.ndarray:
        """(h, w, 3) int16 RGB of the page."""
        from PIL import Image

        data = base64.b64decode(self.call("Page.captureScreenshot", format="png", captureBeyondViewport=False)["data"])
        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB")).astype(np.int16)

    def click(self, x: float, y: float) -> None:
        """A left click, as a person gives the page the focus."""
        for kind in ("mousePressed", "mouseReleased"):
            self.call("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1)

    def key(self, kind: str, key: str) -> None:
        """``kind`` "keyDown" or "keyUp" of ``key`` (a DOM key name such as "ArrowDown", or a letter)."""
        code = KEY_CODES.get(key, ord(key.upper()) if len(key) == 1 else 0)
        self.call("Input.dispatchKeyEvent", type=kind, key=" " if key == "Space" else key,
                  code=key if len(key) > 1 else f"Key{key.upper()}", windowsVirtualKeyCode=code,
                  nativeVirtualKeyCode=code)

    def close(self) -> None:
        self.ws.close()


class Chromium:
    """A headless Chromium with its first page on ``url`` (opened on the page itself: navigating there from another
    page would swap the page's process, and the DevTools connection with it)."""

    def __init__(self, exe: str, url: str, window: tuple[int, int] = (960, 640)) -> None:
        self._dir = tempfile.mkdtemp(prefix="ula-chromium-")
        self.pages: list[Page] = []
        self.proc = subprocess.Popen([exe, *CHROMIUM_FLAGS, "--remote-debugging-port=0", f"--user-data-dir={self._dir}",
                                      f"--window-size={window[0]},{window[1]}", url],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        try:
            self.port = self._devtools_port()
            targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{self.port}/json/list", timeout=10))
            self.page = self._attach(next(t for t in targets if t.get("type") == "page")["webSocketDebuggerUrl"])
        except BaseException:
            self.close()
            raise

    def _devtools_port(self) -> int:
        port_file = Path(self._dir) / "DevToolsActivePort"
        deadline = time.monotonic() + 30
        while not (port_file.exists() and port_file.read_text().strip()):
            if time.monotonic() > deadline or self.proc.poll() is not None:
                raise RuntimeError("chromium did not start")
            time.sleep(0.1)
        return int(port_file.read_text().split()[0])

    def _attach(self, ws_url: str) -> Page:
        page = Page(ws_url)
        self.pages.append(page)
        return page

    def open(self, url: str) -> Page:
        """A new tab on ``url``, in the same browser (same cookies)."""
        version = json.load(urllib.request.urlopen(f"http://127.0.0.1:{self.port}/json/version", timeout=10))
        browser = Page(version["webSocketDebuggerUrl"])
        try:
            target = browser.call("Target.createTarget", url=url)["targetId"]
        finally:
            browser.close()
        return self._attach(f"ws://127.0.0.1:{self.port}/devtools/page/{target}")

    def close(self) -> None:
        for page in self.pages:
            page.close()
        self.pages = []
        # Chromium's GPU and renderer children outlive a terminated parent: end the whole process group.
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(self.proc.pid, sig)
                self.proc.wait(10)
                break
            except (ProcessLookupError, subprocess.TimeoutExpired):
                continue
        shutil.rmtree(self._dir, ignore_errors=True)


def scene_drawn(img: np.ndarray) -> bool:
    """Whether a screenshot of the view shows the scene (bright pixels over much of its middle), not a blank page."""
    h, w, _ = img.shape
    return float((img[int(0.15 * h):int(0.85 * h), int(0.25 * w):int(0.9 * w)].sum(axis=-1) > 150).mean()) > 0.3


def wait_for_scene(page: Page, timeout_s: float) -> np.ndarray:
    """Screenshots until the scene shows (page load and WebAssembly start) or ``timeout_s`` passes; the last one."""
    deadline = time.monotonic() + timeout_s
    img = page.screenshot()
    while not scene_drawn(img) and time.monotonic() < deadline:
        time.sleep(0.5)
        img = page.screenshot()
    return img
