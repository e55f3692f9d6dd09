"""Control-loop timing of a teleoperation session, without and with a viewer, side by side in one run.

Prints, per viewer: p99 jitter (deviation of the time between successive decisions from the 100 ms period),
p99 lateness against the absolute schedule, and the share of the period spent in the decoder + safety layer
(all inner steps of a decision). Sessions of each kind alternate (none, web, none, web, ...) so that a load
change on the machine hits both alike.

    python benchmarks/bench_teleop.py [--seconds 8] [--rounds 2] [--decoder FILE] [--no-browser]

The web viewer runs with a headless Chromium connected (when ``chromium`` is installed), which is what makes it
work: without a browser the viewer thread idles. Uses the scripted drawer decoder unless ``--decoder`` is given.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

from ula import envs
from ula.demos.drawer import drawer_decoder, hooked_reset
from ula.latent import Decoder
from ula.teleop.backend import SimBackend
from ula.teleop.devices import ScriptedDevice
from ula.teleop.loop import SessionResult, TeleopConfig, run_session
from ula.teleop.mappings import LatentMapping
from ula.teleop.safety import SafetyLayer
from ula.teleop.viewers import Viewer

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--disable-background-networking", "--disable-component-update", "--no-first-run",
                  "--window-size=960,640"]


def one_session(decoder: Decoder, viewer: Viewer, seconds: float, browser: bool) -> tuple[SessionResult, float]:
    env = envs.make("opening").unwrapped
    backend = SimBackend(env, hooked_reset(env, 0.12), seed=0)
    mapping = LatentMapping([decoder], backend.env_id, backend.layout)
    steps = int(seconds * 10)
    t = np.arange(steps) / 10.0
    sticks = [(0.0, 0.0)] * 2 + [(0.0, float(0.8 * np.sin(2 * np.pi * x / 4.0))) for x in t[2:]]
    chrome, profile = None, None
    viewer.open(backend.model, backend.data)
    if browser and getattr(viewer, "url", None) and shutil.which("chromium"):
        profile = tempfile.mkdtemp(prefix="ula-bench-")
        chrome = subprocess.Popen(["chromium", *CHROMIUM_FLAGS, f"--user-data-dir={profile}", viewer.url],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        time.sleep(6.0)  # page load and WebAssembly start, before timing begins
    try:
        cpu0 = time.process_time()
        res = run_session(backend, ScriptedDevice(sticks=sticks), mapping, viewer, TeleopConfig(max_steps=steps))
        cpu = (time.process_time() - cpu0) / (steps / 10.0)
    finally:
        viewer.close()
        if chrome is not None:
            os.killpg(chrome.pid, signal.SIGKILL)  # with its GPU and renderer children
            chrome.wait(10)
            shutil.rmtree(profile, ignore_errors=True)
        env.close()
    return res, cpu


def decision_cost(decoder: Decoder, n: int = 2000) -> float:
    """Mean time of one decoder call plus five safety-layer calls (one decision at 50 Hz inner rate), s."""
    env = envs.make("opening").unwrapped
    backend = SimBackend(env, hooked_reset(env, 0.12), seed=0)
    st = backend.state()
    layer = SafetyLayer()
    z = np.array([[0.5]])
    t0 = time.perf_counter()
    for _ in range(n):
        qd = decoder(z, st.obs[None])[0]
        for _ in range(5):
            layer.filter(qd, st.q, st.ee, st.jac[:3], 0.02)
    return (time.perf_counter() - t0) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0, help="length of each timed session, s")
    ap.add_argument("--rounds", type=int, default=2, help="alternating rounds (none, web) x rounds")
    ap.add_argument("--decoder", type=Path, default=None, help="decoder file (default: scripted drawer decoder)")
    ap.add_argument("--no-browser", action="store_true", help="web viewer without a connected browser")
    args = ap.parse_args()
    decoder = Decoder.load(args.decoder) if args.decoder else drawer_decoder()
    from ula.teleop.web import WebView

    results: dict[str, list[tuple[SessionResult, float]]] = {"none": [], "web": []}
    for _ in range(args.rounds):
        results["none"].append(one_session(decoder, Viewer(), args.seconds, False))
        results["web"].append(one_session(decoder, WebView(fps=30), args.seconds, not args.no_browser))
    browser = "" if args.no_browser or not shutil.which("chromium") else " + headless chromium"
    print(f"teleop loop, 10 Hz decisions, 50 Hz inner steps, {args.rounds} x {args.seconds:.0f} s per viewer")
    print(f"{'viewer':<26} {'steps':>5} {'jitter p99':>10} {'late p99':>9} {'late max':>9} {'dec+safety':>10} "
          f"{'dec+safety':>10} {'proc CPU':>8} {'frames/s':>8}")
    print(f"{'':<26} {'':>5} {'ms':>10} {'ms':>9} {'ms':>9} {'mean %':>10} {'p99 %':>10} {'% core':>8} {'':>8}")
    for name, runs in results.items():
        late = np.concatenate([r.late for r, _ in runs])
        jitter = np.concatenate([np.abs(np.diff(r.late)) for r, _ in runs]) * 1e3
        share = np.concatenate([r.compute / r.period for r, _ in runs]) * 100
        steps = sum(r.steps for r, _ in runs)
        frames = sum(r.frames for r, _ in runs) / (steps / 10.0)
        cpu = np.mean([c for _, c in runs]) * 100
        label = name + (browser if name == "web" else "")
        print(f"{label:<26} {steps:>5} {np.percentile(jitter, 99):>10.2f} {np.percentile(late, 99) * 1e3:>9.2f} "
              f"{late.max() * 1e3:>9.2f} {share.mean():>10.2f} {np.percentile(share, 99):>10.2f} {cpu:>8.1f} "
              f"{frames:>8.1f}")
    cost = decision_cost(decoder)
    print(f"decoder + 5 safety-layer calls, tight loop: {cost * 1e6:.0f} us per decision "
          f"({cost / 0.1 * 100:.2f}% of the period)")


if __name__ == "__main__":
    main()
