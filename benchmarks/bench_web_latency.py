"""Key-to-arm and release-to-stop latency of the browser view (``ula teleop --viewer web``), in headless Chromium.

A session runs as ``ula teleop`` runs it (simulated arm, end-effector mapping, the browser keyboard, the control
loop in real time) with a headless Chromium on the printed URL, the scene drawn by its WebAssembly viewer. Each
press: an arrow key goes down in the page (DevTools ``Input.dispatchKeyEvent``), is held, and goes up; the keys
alternate down and up, so the hand goes to and fro along x, with rests of random length between presses (so that
the key events fall at any phase of the loop's 100 ms decision period). Times are on the host's monotonic clock,
from the moment the key event is sent to the page:

- key-to-command: until the first nonzero joint-velocity command leaves the loop for the robot
  (``RobotBackend.send``);
- release-to-stop: from the key-up until the first zero command (zeros sent, or a stop).

Also printed: how long the page took to take each key event (the DevTools call's round trip, included in both
figures), and the age of the readings as the loop judged them (now minus the page's stamp, mapped to the server's
clock: ``ula.teleop.web.PageClock``); the watchdog stops the arm when it exceeds 0.25 s.

    python benchmarks/bench_web_latency.py [--presses 20] [--hold 0.6] [--rest 0.6] [--load "CMD"] [--warmup 20]

``--load CMD`` starts CMD in the background first (e.g. ``"ula pretrain opening --out /tmp/bench_load"``, a
training run that keeps both cores busy), waits ``--warmup`` s for it to get going, and stops it (its process
group) at the end; the output names it. Needs Chromium (Debian: ``apt-get install -y chromium``).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the DevTools driver the tests use

import mujoco
from chromium import Chromium, chromium_executable, wait_for_scene

from ula import envs
from ula.teleop.backend import SimBackend
from ula.teleop.devices import Action, InputSample
from ula.teleop.ee_control import EndEffectorMapping
from ula.teleop.loop import TeleopConfig, run_session
from ula.teleop.web import BrowserKeyboardDevice, WebView


class RecordingBackend(SimBackend):
    """The simulator, noting when each command leaves the loop and whether it moves the arm."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.commands: list[tuple[float, bool]] = []

    def send(self, qd: np.ndarray) -> None:
        self.commands.append((time.monotonic(), bool(np.any(qd))))
        super().send(qd)

    def stop(self) -> None:
        self.commands.append((time.monotonic(), False))
        super().stop()


class TimedKeys(BrowserKeyboardDevice):
    """The browser keyboard, noting each reading's age as the loop sees it; quits once ``quit`` is set."""

    def __init__(self, view: WebView) -> None:
        super().__init__(view)
        self.quit = threading.Event()
        self.ages: list[float] = []

    def read(self) -> InputSample:
        sample = super().read()
        if np.isfinite(sample.t):
            self.ages.append(time.monotonic() - sample.t)
        if self.quit.is_set():
            return dataclasses.replace(sample, actions=(Action.QUIT,))
        return sample


def first_after(commands: list[tuple[float, bool]], t: float, moving: bool, timeout_s: float) -> float | None:
    """Seconds from ``t`` to the first command at or after it that moves (``moving``) or does not; None if none
    came within ``timeout_s`` (waits for it)."""
    deadline = t + timeout_s
    seen = 0
    while True:
        snapshot = commands[seen:]
        for when, nonzero in snapshot:
            if when >= t and nonzero == moving:
                return when - t
        seen += len(snapshot)
        if time.monotonic() > deadline:
            return None
        time.sleep(0.002)


def start_load(cmd: str, warmup_s: float) -> subprocess.Popen:
    print(f"load: `{cmd}` started in the background by this script, {warmup_s:.0f} s before the presses", flush=True)
    proc = subprocess.Popen(shlex.split(cmd), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    time.sleep(warmup_s)
    if proc.poll() is not None:
        raise SystemExit(f"the load `{cmd}` ended early (status {proc.returncode})")
    return proc


def group_cpu_s(pgid: int) -> float:
    """CPU seconds (user + system) used so far by the live processes of process group ``pgid`` (Linux /proc)."""
    total = 0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid:  # fields after the name: state, ppid, pgrp, ..., utime (12), stime (13)
            total += int(fields[11]) + int(fields[12])
    return total / os.sysconf("SC_CLK_TCK")


def cpu_times() -> tuple[int, int]:
    """(idle, total) clock ticks of all CPUs since boot (Linux /proc/stat)."""
    values = [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    return values[3] + values[4], sum(values)  # idle + iowait


def stop_load(proc: subprocess.Popen) -> None:
    for sig in (signal.SIGTERM, signal.SIGKILL):  # its own process group: the command and its workers
        try:
            os.killpg(proc.pid, sig)
            proc.wait(15)
            return
        except (ProcessLookupError, subprocess.TimeoutExpired):
            continue


def summary(name: str, values: list[float | None], what: str = "presses") -> str:
    got = np.array([v for v in values if v is not None]) * 1e3
    missed = sum(v is None for v in values)
    if not len(got):
        return f"{name:<34} no measurement ({missed} timed out)"
    return (f"{name:<34} median {np.median(got):7.1f} ms   p90 {np.percentile(got, 90):7.1f} ms   "
            f"max {got.max():7.1f} ms   ({len(got)} {what}{f', {missed} timed out' if missed else ''})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presses", type=int, default=20, help="key presses (alternately down and up)")
    ap.add_argument("--hold", type=float, default=0.6, help="how long each key is held, s")
    ap.add_argument("--rest", type=float, default=0.6, help="pause after each release, s")
    ap.add_argument("--load", default="", help="command to run in the background meanwhile (e.g. a training run)")
    ap.add_argument("--warmup", type=float, default=20.0, help="seconds the load runs before the presses start")
    args = ap.parse_args()
    exe = chromium_executable()
    if exe is None:
        raise SystemExit("needs Chromium (Debian: apt-get install -y chromium)")
    version = subprocess.run([exe, "--version"], capture_output=True, text=True, check=False).stdout.strip()
    print(f"browser view latency: {args.presses} presses, held {args.hold:.1f} s, rest {args.rest:.1f} s; "
          f"{os.cpu_count()} CPUs, {version}, mujoco {mujoco.__version__}", flush=True)
    load = start_load(args.load, args.warmup) if args.load else None
    if load is None:
        print("load: none started by this script", flush=True)
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
    backend = RecordingBackend(envs.make("opening").unwrapped, {"placement": {"x": 0.66, "y": 0.0, "yaw": 0.0}},
                               seed=0)
    view = WebView(fps=30)
    logging.getLogger("WebServer").setLevel(logging.WARNING)  # mujoco.studio's connect/disconnect notes
    view.open(backend.model, backend.data, backend.env.scene_xml)
    device = TimedKeys(view)
    device.connect()
    worker = threading.Thread(target=run_session, daemon=True,
                              args=(backend, device, EndEffectorMapping(), view, TeleopConfig(duration_s=3600)))
    worker.start()
    chrome = None
    down: list[float | None] = []
    up: list[float | None] = []
    dispatch: list[float] = []
    try:
        chrome = Chromium(exe, view.url)
        t0 = time.monotonic()
        wait_for_scene(chrome.page, 120)
        while view.keys.take()[2] is None and time.monotonic() < t0 + 120:
            time.sleep(0.1)
        print(f"page ready (scene drawn, keys connected) after {time.monotonic() - t0:.1f} s", flush=True)
        chrome.page.click(480, 320)
        time.sleep(1.0)
        device.ages.clear()
        load_cpu0, wall0, machine0 = (group_cpu_s(load.pid) if load else 0.0), time.monotonic(), cpu_times()
        rng = np.random.default_rng(0)  # rests of random length: key events fall at any phase of the loop's period
        for i in range(args.presses):
            key = "ArrowDown" if i % 2 == 0 else "ArrowUp"
            t_down = time.monotonic()
            chrome.page.key("keyDown", key)
            dispatch.append(time.monotonic() - t_down)
            down.append(first_after(backend.commands, t_down, True, 5.0))
            time.sleep(max(0.0, t_down + args.hold - time.monotonic()))
            t_up = time.monotonic()
            chrome.page.key("keyUp", key)
            dispatch.append(time.monotonic() - t_up)
            up.append(first_after(backend.commands, t_up, False, 5.0))
            time.sleep(max(0.0, t_up + args.rest + rng.uniform(0.0, 0.1) - time.monotonic()))
        idle, total = (b - a for a, b in zip(machine0, cpu_times()))
        print(f"machine: {100 * (1 - idle / total):.0f}% of its {os.cpu_count()} CPUs busy during the presses (the load, "
              "Chromium, this session and anything else running)", flush=True)
        if load is not None:
            busy = (group_cpu_s(load.pid) - load_cpu0) / (time.monotonic() - wall0)
            print(f"load: used {busy:.2f} CPU-s per s during the presses", flush=True)
    finally:
        device.quit.set()
        worker.join(10)
        view.close()  # the viewer stops before its browser goes (docs/teleop.md, "Web viewer")
        if chrome is not None:
            chrome.close()
        print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
        if load is not None:
            stop_load(load)
    print(summary("key-down -> first nonzero command", down))
    print(summary("key-up -> first zero command", up))
    print(summary("page took the key event (DevTools)", dispatch, "key events"))
    ages = np.array(device.ages) * 1e3
    if len(ages):
        print(f"{'reading age at the loop':<34} median {np.median(ages):7.1f} ms   p99 {np.percentile(ages, 99):7.1f} ms"
              f"   max {ages.max():7.1f} ms   ({len(ages)} reads; > 250 ms: {int((ages > 250).sum())})")
    stops = [v for v in up if v is not None]
    met = bool(stops) and len(stops) == len(up) and max(stops) <= 0.3
    worst = f"max {max(stops) * 1e3:.0f} ms" if stops else "no stop measured"
    print(f"target, release-to-stop within 300 ms of the key-up: {'met' if met else 'NOT met'} ({worst})")

if __name__ == "__main__":
    main()
