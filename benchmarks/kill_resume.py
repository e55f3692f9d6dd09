"""Kill ``ula run`` and ``ula reproduce`` with SIGKILL at random moments, rerun, and compare with a run never killed.

    python benchmarks/kill_resume.py [--kills 20] [--reproduce-kills 5] [--seed 0] [--out DIR]

First each command runs once uninterrupted (on small settings: a longer ``quick`` pre-training with
checkpoints, every stage of the method and its ablation worker; ``ula reproduce --preset quick`` on Opening),
which gives its reference output and its duration T. Then, for every trial, the same command starts in a fresh
directory, gets ``kill -9`` (the main process only: its workers die with it) after a time drawn uniformly from
(0, T), so that the kills land across pre-training, rollouts, training, evaluation and the ablation's worker,
and runs again to the end. A trial matches when the rerun's output equals the reference: ``results.json``
without its timings for ``ula run``; every cell's metrics and the report's ``claims.json`` for
``ula reproduce``. Prints, per trial, where the kill landed and whether it matched, then the count.
"""

from __future__ import annotations

import argparse
import json
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

PRESET = {"base": "quick", "pretrain": {"total_steps": 2400, "checkpoint_every": 600},
          "rollout": {"n_pairs": 1200}, "latent": {"epochs": 20}}
"""The run each ``ula run`` trial makes: every stage, pre-training long enough to checkpoint four times."""


def run_command(out: Path, preset: Path) -> list[str]:
    return [sys.executable, "-m", "ula.cli", "run", "opening", "--preset", str(preset), "--out", str(out)]


def reproduce_command(out: Path, preset: Path) -> list[str]:
    return [sys.executable, "-m", "ula.cli", "reproduce", "--preset", "quick", "--envs", "opening", "--seeds", "1",
            "--jobs", "2", "--out", str(out)]


def run_output(out: Path) -> dict:
    results = json.loads((out / "results.json").read_text())
    results.pop("timings_s")
    return results


def reproduce_output(out: Path) -> dict:
    cells = {}
    for path in sorted((out / "cells").rglob("result.json")):
        cells[str(path.relative_to(out))] = _without_times(json.loads(path.read_text()))
    return {"cells": cells, "claims": _without_times(json.loads((out / "claims.json").read_text()))}


def _without_times(record):
    """``record`` less the wall-clock fields (the only ones a kill may change)."""
    if isinstance(record, dict):
        return {k: _without_times(v) for k, v in record.items() if not ("time" in k or k.endswith("_s")
                                                                         or k == "seconds")}
    if isinstance(record, list):
        return [_without_times(v) for v in record]
    return record


def stage_of(out: Path) -> str:
    """Where a killed ``ula run`` had got to, read from the files it had finished."""
    done = [name for name, rel in (("pretrain", "pretrain/policy.pt"), ("rollout", "datasets/ours.h5"),
                                   ("train", "decoders/ours.pt"), ("eval", "results.json")) if (out / rel).exists()]
    ablation = "ablation done" if (out / "decoders" / "random.pt").exists() else "ablation running"
    if not done:
        steps = out / "pretrain" / "checkpoint" / "progress.json"
        at = json.loads(steps.read_text())["steps"] if steps.exists() else 0
        return f"pre-training (checkpoint at {at} steps), {ablation}"
    following = {"pretrain": "rollouts", "rollout": "training", "train": "evaluation", "eval": "finished"}
    return f"{following[done[-1]]}, {ablation}"


def trial(command, output, out: Path, preset: Path, delay: float, reference: dict) -> tuple[bool | None, str]:
    """Kill after ``delay`` s and rerun; None where the command had finished before the kill (no trial)."""
    proc = subprocess.Popen(command(out, preset), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    time.sleep(delay)
    if proc.poll() is not None:
        return None, "finished before the kill"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    where = stage_of(out) if command is run_command else f"{len(list((out / 'cells').rglob('result.json')))} cells done"
    rerun = subprocess.run(command(out, preset), capture_output=True, text=True, check=False)
    if rerun.returncode != 0:
        return False, f"{where}; rerun failed: {rerun.stderr.strip().splitlines()[-1:]}"
    return output(out) == reference, where


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kills", type=int, default=20, help="trials of `ula run`")
    parser.add_argument("--reproduce-kills", type=int, default=5, help="trials of `ula reproduce`")
    parser.add_argument("--seed", type=int, default=0, help="seed of the kill times")
    parser.add_argument("--out", type=Path, default=None, help="working directory (default: a temporary one)")
    args = parser.parse_args()
    root = args.out or Path(tempfile.mkdtemp(prefix="ula-kill-"))
    root.mkdir(parents=True, exist_ok=True)
    preset = root / "preset.json"
    preset.write_text(json.dumps(PRESET))
    rng = np.random.default_rng(args.seed)
    matched = total = 0
    for name, command, output, n in (("ula run", run_command, run_output, args.kills),
                                     ("ula reproduce", reproduce_command, reproduce_output, args.reproduce_kills)):
        if n == 0:
            continue
        ref_dir = root / f"{name.split()[1]}_reference"
        timing = ref_dir / "wall_s.txt"
        if not timing.exists():  # a reference from an earlier call of this script in the same --out is kept
            shutil.rmtree(ref_dir, ignore_errors=True)
            start = time.perf_counter()
            subprocess.run(command(ref_dir, preset), check=True, capture_output=True)
            timing.write_text(f"{time.perf_counter() - start:.3f}")
        duration = float(timing.read_text())
        reference = output(ref_dir)
        print(f"{name}: uninterrupted in {duration:.1f} s; {n} kills uniformly in (0, {duration:.1f}) s", flush=True)
        i = 0
        while i < n:
            delay = float(rng.uniform(0.0, duration))
            out = root / f"{name.split()[1]}_kill{i:02d}"
            shutil.rmtree(out, ignore_errors=True)
            same, where = trial(command, output, out, preset, delay, reference)
            if same is None:  # the machine got less busy and the run was faster: draw again, from a shorter span
                print(f"  (at {delay:5.1f} s the run had finished; drawn again from (0, {delay:.1f}) s)", flush=True)
                duration = delay
                continue
            i += 1
            matched += same
            total += 1
            print(f"  kill {i:2d} at {delay:5.1f} s ({where}): {'same result' if same else 'DIFFERENT'}", flush=True)
            if same:
                shutil.rmtree(out, ignore_errors=True)
    print(f"{matched} of {total} killed runs finished with results equal to the uninterrupted run's")


if __name__ == "__main__":
    main()
