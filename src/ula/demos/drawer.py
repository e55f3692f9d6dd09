"""A scripted drawer decoder for demos, tests and benchmarks (not the paper's method).

The hand starts hooked behind the drawer handle (fingertips between the bar and the drawer front), and a
scripted joint-velocity motion moves it straight along the drawer's axis, pulling the drawer open or pushing it
closed. The (s, a) pairs of such motions train an ordinary ``ula.latent`` autoencoder, whose 1-D decoder then
opens or closes the drawer with one stick axis. It lets a person (or a test) try a session without running the
whole pipeline; decoders made by ``ula train`` are what a study uses.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ula.data import Dataset
from ula.envs import OpeningEnv, robot
from ula.envs.arm import ArmKinematics
from ula.latent import Decoder, LatentConfig, train

PLACEMENT = {"x": 0.66, "y": 0.0, "yaw": 0.0}  # cabinet straight ahead of the robot


def hand_ik(env: OpeningEnv, target: np.ndarray, q0: np.ndarray = robot.HOME_Q, iters: int = 200) -> np.ndarray:
    """Joint positions (7,) rad that put the fingertips at ``target`` (m) with the home pose's orientation
    (:meth:`ula.envs.arm.ArmKinematics.ik` on a scratch copy of the env's data; the env itself is not changed)."""
    arm = ArmKinematics(env)
    return arm.ik((np.asarray(target, dtype=np.float64), arm.home_rot), q0, np.ones(robot.N_JOINTS), robot.HOME_Q,
                  posture_gain=0.0, iters=iters)


def hooked_reset(env: OpeningEnv, opening: float) -> dict[str, Any]:
    """Reset options that start ``env`` with the drawer ``opening`` m open and the hand hooked on its handle.

    The fingertips go midway between the drawer's front face and the handle bar, 1 cm below the bar's axis
    (read from the scene, in the drawer's frame; the cabinet stands at :data:`PLACEMENT`, unrotated).
    """
    m = env.model
    front = m.geom("drawer_front").pos[0] - m.geom("drawer_front").size[0]
    bar = m.site("handle").pos[0] + m.geom("handle_bar").size[0]
    hook = np.array([PLACEMENT["x"] - opening + 0.5 * (front + bar), PLACEMENT["y"], m.site("handle").pos[2] - 0.01])
    q = hand_ik(env, hook)
    return {"placement": dict(PLACEMENT), "opening": opening, "q": q}


def drawer_dataset(n_episodes: int = 8, steps: int = 25, speed: float = 0.08, seed: int = 0) -> Dataset:
    """Scripted pull / push motions from hooked starts; (s, a) pairs with a = joint velocities (rad/s).

    Args:
        n_episodes: episodes; each starts at a random opening and moves at a random signed speed.
        steps: control steps per episode (10 Hz).
        speed: largest hand speed along the drawer axis, m/s.
        seed: seed of openings and speeds.
    """
    rng = np.random.default_rng(seed)
    env = OpeningEnv()
    arm = ArmKinematics(env)
    obs_l, act_l, nxt_l, ep_l = [], [], [], []
    for ep in range(n_episodes):
        obs, _ = env.reset(seed=seed + ep, options=hooked_reset(env, float(rng.uniform(0.05, 0.2))))
        v = float(rng.uniform(0.3, 1.0)) * speed * (1.0 if ep % 2 else -1.0)
        for _ in range(steps):
            jac = arm.jacobian()
            a = jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), np.array([v, 0, 0, 0, 0, 0]))
            nxt, *_ = env.step(a)
            obs_l.append(obs), act_l.append(a), nxt_l.append(nxt), ep_l.append(ep)
            obs = nxt
    env.close()
    return Dataset(np.array(obs_l), np.array(act_l), np.array(nxt_l), np.array(ep_l, dtype=np.int32),
                   "ula/Opening-v0", env.layout, {"kind": "scripted-drawer", "seed": seed})


def drawer_decoder(epochs: int = 60, seed: int = 0) -> Decoder:
    """A 1-D decoder trained on :func:`drawer_dataset` (a few seconds on a CPU)."""
    data = drawer_dataset(seed=seed)
    config = LatentConfig(latent_dim=1, hidden=(32, 32), epochs=epochs, batch_size=64, learning_rate=1e-2,
                          seed=seed)
    decoder, _ = train(data, config, qd_limit=np.full(robot.N_JOINTS, 1.0))
    return decoder
