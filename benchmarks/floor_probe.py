"""End-effector mode held down toward the table through the safety layer: how far below the workspace box's floor
the fingertip centre goes, and why (a check, not a timing).

    python benchmarks/floor_probe.py [--env pushing] [--seconds 6]

Drives the simulated arm as the teleop loop's inner steps do (50 Hz): the end-effector mapping in its linear-z mode
with the stick held fully down, every command through ``ula.teleop.safety.SafetyLayer``. Prints the lowest
fingertip centre against the floor, and, from the moment the hand reaches the floor, the hand's vertical velocity
the layer sent (J qd_sent) against the one the arm made (J qd), and the joints at their torque limit.
"""

from __future__ import annotations

import argparse

import numpy as np

from ula import envs
from ula.envs import robot
from ula.teleop.backend import SimBackend
from ula.teleop.ee_control import EndEffectorMapping
from ula.teleop.safety import SafetyLayer

DT = 0.02  # the loop's inner period


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="pushing")
    parser.add_argument("--seconds", type=float, default=6.0)
    args = parser.parse_args()
    env = envs.make(args.env).unwrapped
    backend = SimBackend(env, seed=0)
    mapping = EndEffectorMapping()
    mapping.toggle()  # linear-z: stick up/down is the hand's vertical velocity
    layer = SafetyLayer()
    floor = robot.WORKSPACE_MIN[2]
    rows = []
    for k in range(round(args.seconds / DT)):
        state = backend.state()
        sent, acted = layer.filter(mapping.command(np.array([0.0, -1.0]), state), state.q, state.ee, state.jac[:3], DT)
        backend.send(sent)
        backend.advance(DT)
        force = env.data.actuator_force[env.arm_ctrl]
        saturated = [i + 1 for i in range(robot.N_JOINTS) if abs(force[i]) >= 0.999 * env.servo.force_max[i]]
        rows.append((k * DT, state.ee[2], (state.jac[:3] @ sent)[2], (state.jac[:3] @ state.qd)[2], acted, saturated))
    z = np.array([r[1] for r in rows])
    print(f"{args.env}: lowest fingertip centre {100 * z.min():.2f} cm, the box's floor {100 * floor:.2f} cm "
          f"({1000 * (floor - z.min()):.1f} mm below it) after {args.seconds:g} s of full stick down")
    calm = next((i for i, r in enumerate(rows) if r[5]), len(rows))  # until a joint first reaches its torque limit
    print(f"  before any joint reached its torque limit ({rows[calm - 1][0]:.2f} s): lowest "
          f"{100 * z[:calm].min():.2f} cm ({1000 * (floor - z[:calm].min()):.1f} mm below the floor)")
    first = int(np.argmax(z < floor + 0.005))
    print("   t (s)   z (cm)   vz sent   vz made (m/s)   limits acted      joints at their torque limit")
    for t, zk, vs, vm, acted, sat in rows[first::max(1, len(rows[first:]) // 20)]:
        print(f"  {t:6.2f}  {100 * zk:7.2f}  {vs:8.4f}  {vm:8.4f}        {','.join(acted):<16}  {sat}")


if __name__ == "__main__":
    main()
