"""Fuzz the path a person's input takes to the arm: stick reading -> decoder -> safety layer.

    python benchmarks/fuzz_safety.py [--n 1000000] [--seed 0]

Inputs, drawn with a seeded generator: raw stick readings (in range, huge, denormal, NaN, inf, and arrays of the
wrong shape), joint states (uniform in the range, at a limit, a little past one, NaN), object states (in range,
huge, NaN), and decoders: the committed Opening (1-D) and Pushing (2-D) decoders, and each with every weight
scaled by 10^6 so that its outputs saturate. Each reading goes through ``apply_stick``, the latent mapping's
``input_of``, the decoder and ``SafetyLayer.filter`` (stateful, as in the control loop: the acceleration limit
sees the previous command), and each command is checked against every limit:

* finite, and a stop (all zeros) where the state was not finite;
* every joint within the layer's speed limit (and the Panda's);
* a joint inside its range stays inside after one period; one past a limit moves only back toward the range;
* the end-effector predicted after one period stays in the workspace box, or does not move further out of it.

A reading the path refuses with an error (a wrong-shaped array) sends no command: it is counted as refused.
Prints the counts; exits non-zero on any violation.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

from ula import envs
from ula.envs import robot
from ula.envs.arm import ArmKinematics
from ula.errors import UlaError
from ula.latent import Decoder
from ula.teleop.devices import StickConfig, apply_stick
from ula.teleop.safety import SafetyConfig, SafetyLayer

ROOT = Path(__file__).resolve().parent.parent
DECODERS = {"opening": ROOT / "docs/results/default/opening_s0/ours.pt",
            "pushing": ROOT / "docs/results/default/pushing_s0/ours.pt"}
DT = 0.02  # the loop's inner period (50 Hz)


def readings(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """``n`` raw stick readings, of every kind the check covers."""
    kinds = rng.integers(0, 7, n)
    out = []
    for kind in kinds:
        if kind == 0:
            out.append(rng.uniform(-1, 1, 2))
        elif kind == 1:
            out.append(rng.standard_normal(2) * 10.0 ** rng.uniform(0, 300))
        elif kind == 2:
            out.append(rng.choice([5e-324, -5e-324, 1e-310, 0.0, -0.0], 2))
        elif kind == 3:
            out.append(rng.choice([np.nan, np.inf, -np.inf, 0.5], 2))
        elif kind == 4:
            out.append(rng.uniform(-1, 1, int(rng.choice([0, 1, 3, 7]))))
        elif kind == 5:
            out.append(rng.uniform(-1, 1, (2, 2)))
        else:
            out.append(np.array([rng.choice([-1.0, 1.0]), rng.uniform(-1, 1)]))
    return out


def joint_state(rng: np.random.Generator) -> np.ndarray:
    kind = rng.integers(0, 5)
    q = rng.uniform(robot.Q_MIN, robot.Q_MAX)
    pick = rng.random(7) < 0.4
    if kind == 1:
        q[pick] = robot.Q_MAX[pick]
    elif kind == 2:
        q[pick] = robot.Q_MIN[pick]
    elif kind == 3:
        q[pick] = np.where(rng.random(pick.sum()) < 0.5, robot.Q_MAX[pick], robot.Q_MIN[pick]) + rng.uniform(
            -0.02, 0.02, pick.sum())
    elif kind == 4 and rng.random() < 0.2:
        q[rng.integers(7)] = np.nan
    return q


def object_state(rng: np.random.Generator, n: int) -> np.ndarray:
    kind = rng.integers(0, 4)
    if kind == 0:
        return rng.uniform(-0.3, 0.3, n)
    if kind == 1:
        return rng.standard_normal(n) * 1e12
    if kind == 2:
        return np.where(rng.random(n) < 0.5, np.nan, 0.1)
    return rng.uniform(-1, 1, n)


def saturated(decoder: Decoder) -> Decoder:
    net = type(decoder.net)(len(decoder.layout.names), 7, decoder.latent_dim, tuple(decoder.meta["hidden"]))
    net.load_state_dict(decoder.net.state_dict())
    with torch.no_grad():
        for p in net.parameters():
            p.mul_(1e6)
    return Decoder(net, decoder.meta)


def fuzz(n: int, seed: int, per_state: int = 500) -> dict[str, int]:
    rng = np.random.default_rng(seed)
    counts = {"inputs": 0, "commands": 0, "refused": 0, "violations": 0}
    stick = StickConfig()
    cases = []
    for name, path in DECODERS.items():
        decoder = Decoder.load(path)
        cases += [(name, decoder), (name, saturated(decoder))]
    arms = {name: ArmKinematics(envs.make(name).unwrapped) for name in DECODERS}
    while counts["inputs"] < n:
        name, decoder = cases[rng.integers(len(cases))]
        kin = arms[name]
        q = joint_state(rng)
        ee = kin.fk(np.nan_to_num(q))[0]
        jac = kin.jacobian(kin.scratch)[:3]
        obs = np.concatenate([q, object_state(rng, len(decoder.layout.names) - 7)])
        layer = SafetyLayer(SafetyConfig())
        layer.prev = np.clip(rng.standard_normal(7), -layer.qd_limit, layer.qd_limit)
        zs = []
        for raw in readings(rng, per_state):
            counts["inputs"] += 1
            try:
                u = apply_stick(raw, stick)
            except (ValueError, UlaError):  # a refusal: no command is sent
                counts["refused"] += 1
                continue
            zs.append(u[1:2] if decoder.latent_dim == 1 else u[:2])
        # One decoder call for the state's inputs (rows are independent: the same as one call each).
        for qd in decoder(np.array(zs), obs[None]) if zs else []:
            out, acted = layer.filter(qd, q, ee, jac, DT)
            counts["commands"] += 1
            counts["violations"] += not _safe(out, acted, q, ee, jac, layer)
    return counts


def _safe(out, acted, q, ee, jac, layer: SafetyLayer) -> bool:
    if not np.all(np.isfinite(out)) or out.shape != (7,):
        return False
    if not np.all(np.isfinite(q)):
        return bool(np.array_equal(out, np.zeros(7)) and acted == ("nonfinite",))
    if np.any(np.abs(out) > np.minimum(layer.qd_limit, robot.QD_MAX) + 1e-12):
        return False
    inside = (q >= robot.Q_MIN) & (q <= robot.Q_MAX)
    nxt = q + out * DT
    if np.any(nxt[inside] > robot.Q_MAX[inside] + 1e-9) or np.any(nxt[inside] < robot.Q_MIN[inside] - 1e-9):
        return False
    if np.any(out[q > robot.Q_MAX] > 0) or np.any(out[q < robot.Q_MIN] < 0):
        return False
    v = jac @ out
    pred = ee + v * DT
    return bool(np.all((pred >= layer.box_lo - 1e-9) | (v >= -1e-12))
                and np.all((pred <= layer.box_hi + 1e-9) | (v <= 1e-12)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=1_000_000, help="stick readings to try")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    start = time.perf_counter()
    c = fuzz(args.n, args.seed)
    print(f"{c['inputs']:,} fuzzed inputs -> {c['commands']:,} commands, {c['refused']:,} refused with an error; "
          f"{c['violations']} limit violations ({time.perf_counter() - start:.0f} s)")
    sys.exit(1 if c["violations"] else 0)


if __name__ == "__main__":
    main()
