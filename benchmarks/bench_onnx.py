"""One-sample latency of a decoder exported to ONNX (onnxruntime) against the torch decoder, side by side.

    python benchmarks/bench_onnx.py [--decoder docs/results/default/opening_s0/ours.pt] [--rounds 40]

Contenders, each called with one z and one state, as the teleoperation loop calls them at 10 Hz:

* ``torch Decoder``: ``ula.latent.Decoder.__call__`` (input checks, normalisation, torch forward, clipping,
  deadband), one torch thread, as ``ula teleop`` and the evaluation run it;
* ``onnxruntime OnnxDecoder``: ``ula.onnx_decoder.OnnxDecoder.__call__`` on the exported graph (the same input
  checks in Python, then one ``session.run`` that does the rest), one onnxruntime thread;
* ``onnxruntime session.run``: the graph alone, as a controller that already holds float64 arrays calls it.

The export is checked against the torch decoder on 10^4 random inputs first (``ula.onnx_decoder.export``).
Contenders are timed in alternating blocks (``timing.interleaved``); p50 / p99 are over all calls, and the
ratios are torch's over each contender's, from this run.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from timing import interleaved

from ula import onnx_decoder
from ula.latent import Decoder

GOAL_P99_US = 50.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--decoder", type=Path, default=Path("docs/results/default/opening_s0/ours.pt"))
    parser.add_argument("--rounds", type=int, default=40, help="blocks per contender")
    parser.add_argument("--per-round", type=int, default=500, help="calls per block")
    args = parser.parse_args()
    torch.set_num_threads(1)

    decoder = Decoder.load(args.decoder)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "decoder.onnx"
        check = onnx_decoder.export(decoder, path, source=args.decoder)
        exported = onnx_decoder.OnnxDecoder.load(path)
        z, states = onnx_decoder.random_inputs(decoder, 4096, seed=1)
        z = np.clip(z, -1.0, 1.0)
        states = np.nan_to_num(states, nan=0.0, posinf=0.0, neginf=0.0)
        k = {"i": 0}

        def sample() -> tuple[np.ndarray, np.ndarray]:
            k["i"] = (k["i"] + 1) % len(z)
            return z[k["i"]: k["i"] + 1], states[k["i"]: k["i"] + 1]

        session = exported.session

        def raw() -> None:
            zi, si = sample()
            session.run(None, {"z": zi, "state": si})

        contenders = {
            "torch Decoder": lambda: decoder(*sample()),
            "onnxruntime OnnxDecoder": lambda: exported(*sample()),
            "onnxruntime session.run": raw,
        }
        for fn in contenders.values():
            for _ in range(200):
                fn()
        start = time.time()
        times = interleaved(contenders, args.rounds, args.per_round)
        wall = time.time() - start

    print(f"decoder {args.decoder}: {decoder.env_id}, latent {decoder.latent_dim}, hidden {decoder.meta['hidden']}; "
          f"export equal within {check['max_abs_diff']:.1g} rad/s on {check['inputs']} random inputs; "
          f"{args.rounds} x {args.per_round} calls per contender, {wall:.1f} s")
    anchor = times["torch Decoder"]
    print(f"{'contender':28s} {'p50 us':>8s} {'p99 us':>8s} {'torch p50 / p50':>16s} {'torch p99 / p99':>16s}")
    for name, t in times.items():
        p50, p99 = np.percentile(t, [50, 99])
        print(f"{name:28s} {p50 * 1e6:8.1f} {p99 * 1e6:8.1f} {np.median(anchor) / p50:16.2f} "
              f"{np.percentile(anchor, 99) / p99:16.2f}")
    p99 = np.percentile(times["onnxruntime OnnxDecoder"], 99) * 1e6
    print(f"goal: OnnxDecoder p99 at most {GOAL_P99_US:.0f} us: {'met' if p99 <= GOAL_P99_US else 'not met'} "
          f"({p99:.1f} us)")


if __name__ == "__main__":
    main()
