"""Where pre-training puts the hand, against where teleoperation lets it go.

    python benchmarks/hand_reach.py --dataset RUN/datasets/ours.h5 [--dataset ...]
    python benchmarks/hand_reach.py --press pushing [--press household]

Dataset: per rollout dataset, the share of pairs with the end-effector (site ``ee``, the fingertip centre) outside
the teleop safety layer's workspace box (``SafetyConfig``; per face), below the table top (z < 0) and in the box's
bottom slab above it (0 <= z < the box's floor). The teleop loop holds the hand inside the box, so a decoder's
behaviours learned outside it are not there for a person; ``ula eval``'s simulated human steps the env without
that layer.

Press: the arm driven straight down onto an empty spot of the table at 0.3 m/s for 2 s (damped least squares on
the ee site's Jacobian, joint velocities within the Panda's limits); the deepest contact of the arm with the
table, i.e. how far the fingers sink into it (the env's envelope off, so that nothing stops the hand first).
"""

from __future__ import annotations

import argparse

import h5py
import numpy as np

from ula import envs
from ula.envs.arm import ArmKinematics
from ula.teleop.safety import SafetyConfig


def dataset(path: str) -> None:
    with h5py.File(path) as f:
        env_id, q = f.attrs["env_id"], f["observations"][:, :7]
    env = envs.make(str(env_id)).unwrapped
    box = SafetyConfig()
    lo, hi = np.array(box.workspace_min), np.array(box.workspace_max)
    kin = ArmKinematics(env)
    ee = np.array([kin.fk(row)[0] for row in q])
    env.close()
    pct = lambda x: f"{100 * np.mean(x):.1f} %"
    faces = ", ".join(f"{axis} < {lo[k]:g}: {pct(ee[:, k] < lo[k])}, {axis} > {hi[k]:g}: {pct(ee[:, k] > hi[k])}"
                      for k, axis in enumerate("xyz"))
    print(f"{path} ({env_id}, {len(q)} pairs): hand outside the teleop box {pct(((ee < lo) | (ee > hi)).any(1))} "
          f"({faces}); below the table top {pct(ee[:, 2] < 0)}; 0 <= z < {lo[2]:g} m {pct((ee[:, 2] >= 0) & (ee[:, 2] < lo[2]))}")


def press(name: str, seconds: float = 2.0, speed: float = 0.3) -> None:
    env = envs.make(name, envelope=False).unwrapped  # the table itself, with nothing to stop the hand
    env.reset(seed=0)
    m, d = env.model, env.data
    table = m.geom("table").id
    arm = {b for b in range(m.nbody) if m.body(b).name.startswith(("link", "hand", "left_finger", "right_finger"))}
    target = np.array([0.35, -0.35, -0.10])  # under an empty spot of the table
    deepest = 0.0
    kin = ArmKinematics(env)
    for _ in range(int(seconds / env.control_dt)):
        j = kin.jacobian()[:3]
        v = speed * (target - env.ee_position()) / np.linalg.norm(target - env.ee_position())
        qd = j.T @ np.linalg.solve(j @ j.T + 1e-4 * np.eye(3), v)
        env.step(np.clip(qd, -env.qd_limit, env.qd_limit))
        for c in d.contact[:d.ncon]:
            pair = (c.geom1, c.geom2)
            if table in pair and m.geom_bodyid[pair[1] if pair[0] == table else pair[0]] in arm:
                deepest = min(deepest, c.dist)
    print(f"{name}: the arm pressed down at {speed} m/s for {seconds} s sinks {100 * -deepest:.2f} cm into the table "
          f"(the fingertip centre ends at z = {100 * env.ee_position()[2]:.2f} cm)")
    env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", action="append", default=[])
    parser.add_argument("--press", action="append", default=[], help="a task with a table (pushing, household)")
    args = parser.parse_args()
    for path in args.dataset:
        dataset(path)
    for name in args.press:
        press(name)


if __name__ == "__main__":
    main()
