"""The browser view: bound to 127.0.0.1 only, and (with Chromium installed) it shows the scene, follows the arm and
takes the page's keys (its checks of who may connect: tests/test_teleop_web_security.py)."""

from __future__ import annotations

import dataclasses
import socket
import threading
import time
import urllib.request

import numpy as np
import pytest
from chromium import Chromium, chromium_executable, scene_drawn, wait_for_scene

pytest.importorskip("mujoco.studio", reason="the browser view needs mujoco.studio (mujoco >= 4); this mujoco has none")

from ula import envs
from ula.teleop.backend import SimBackend
from ula.teleop.devices import Action, InputDevice, InputSample
from ula.teleop.ee_control import EndEffectorMapping
from ula.teleop.loop import TeleopConfig, run_session
from ula.teleop.web import WebView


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
    page = urllib.request.urlopen(view.url.replace("localhost", "127.0.0.1"), timeout=10).read()  # with its token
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


@pytest.fixture
def chromium_exe() -> str:
    """Path of a Chromium to drive; the test skips, saying how to install one, where there is none (.ci/run
    installs none: a fresh machine has only Python, pip and gcc)."""
    exe = chromium_executable()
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


# ~13 s: Chromium start, WebAssembly load, a 1.5 s motion (skips without Chromium). Slow: one CI run on 2 cores
# hung in these two tests (cause not found), so CI leaves them out; `pytest -m slow` runs them.
@pytest.mark.slow
def test_browser_shows_the_scene_and_follows_the_arm(web_session, chromium_exe):
    backend, view = web_session
    device = _GatedStick()
    worker = threading.Thread(target=run_session, daemon=True,
                              args=(backend, device, EndEffectorMapping(), view, TeleopConfig(duration_s=60)))
    worker.start()
    chrome = Chromium(chromium_exe, view.url)  # the printed URL, token and all
    try:
        deadline = time.monotonic() + 45
        before = wait_for_scene(chrome.page, 45)  # page load + WebAssembly start
        assert scene_drawn(before), "the page never showed the scene"
        assert chrome.page.evaluate("document.querySelectorAll('canvas').length") >= 1
        x0 = backend.state().ee[0]
        device.go.set()
        while backend.state().ee[0] > x0 - 0.12 and time.monotonic() < deadline + 10:
            time.sleep(0.1)
        assert backend.state().ee[0] < x0 - 0.1  # the arm did move
        time.sleep(1.0)  # let the browser catch up
        after = chrome.page.screenshot()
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
    chrome = Chromium(chromium_exe, view.url)
    try:
        deadline = time.monotonic() + 45
        wait_for_scene(chrome.page, 45)
        chrome.page.click(480, 320)  # focus the page, as a person clicks it
        x0 = backend.state().ee[0]
        chrome.page.key("keyDown", "ArrowDown")  # stick down: the hand comes toward the person (-x)
        while backend.state().ee[0] > x0 - 0.08 and time.monotonic() < deadline + 10:
            time.sleep(0.1)
        moved = x0 - backend.state().ee[0]
        chrome.page.key("keyUp", "ArrowDown")
        released = time.monotonic() + 5.0
        while view.keys.take()[0] and time.monotonic() < released:  # the page's next message carries the key-up
            time.sleep(0.05)
        release_seen = not view.keys.take()[0]
        time.sleep(0.5)  # the arm brakes
        x1 = backend.state().ee[0]
        time.sleep(0.5)
        held_still = abs(backend.state().ee[0] - x1)
        chrome.close()  # the page goes away: no more messages, so the readings go stale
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


# ~5 s: Chromium start and the page's script; the scene need not be drawn (skips without Chromium; slow, as above)
@pytest.mark.slow
def test_a_page_that_loses_the_focus_reports_its_keys_released(web_session, chromium_exe):
    _, view = web_session
    chrome = Chromium(chromium_exe, view.url)
    try:
        deadline = time.monotonic() + 30
        while view.keys.take()[2] is None and time.monotonic() < deadline:  # the page's keys script connected
            time.sleep(0.1)
        chrome.page.click(480, 320)
        chrome.page.key("keyDown", "ArrowLeft")
        while view.keys.take()[0] != {"left"} and time.monotonic() < deadline:
            time.sleep(0.02)
        held = view.keys.take()[0]
        # the window goes to the background (no key-up ever comes): the page's blur handler lets go of the keys
        chrome.page.evaluate("window.dispatchEvent(new Event('blur'))")
        while view.keys.take()[0] and time.monotonic() < deadline:
            time.sleep(0.02)
        after = view.keys.take()[0]
    finally:
        view.close()
        chrome.close()
    assert held == {"left"} and after == frozenset(), (held, after)
