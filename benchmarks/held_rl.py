"""A lever for held-stick latents: train the stick's meaning directly, by RL on the object's motion along it.

    python benchmarks/held_rl.py [--env opening] [--steps 60000] [--resets 100] [--json OUT]

The decoders of ``ula run`` embed the pre-training policy's (state, action) pairs; what holding the stick does is
whatever the embedding made of them (docs/results/ordered_latent, aligned_latent). Here the stick's meaning is the
objective itself. A policy a = pi(s, u) is trained with SB3's SAC (its defaults) in the task env, envelope on, no
demonstration: each episode draws a held input u in {-1, -0.5, +0.5, +1} and a reset (a placement, the variable's
start uniform over its range, the arm at home with the env's noise), and each control step is rewarded for moving
the task's variable (``ula.usability.ObjectVariable``, e.g. the drawer's opening) by u times a rate that sweeps its
range in ``--sweep-s`` seconds (clipped at the range's ends), less the hand's distance to the nearest object (the
intrinsic reward's reach term, which leads the hand to the object while nothing moves yet):

    r = -|dx - clip(x + u d, low, high) + x| / d - w_reach * |hand - object|,   d = span * dt / sweep_s

The trained policy is then held as a decoder (u the stick) through ``ula.usability.measure``: consistency, scaling
and reversibility over ``--resets`` held-out resets, the figures ``ula run`` reports for its decoders.

The variable and its range are read from the task (its state error's first entry and coverage edges): the reward
uses the object state alone, no goal and no demonstration, but it is task-specific where the autoencoder is not.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from ula import decoders, envs, usability
from ula.latent import DecoderFile

HOLDS = (-1.0, -0.5, 0.5, 1.0)


class HeldInputEnv(gym.Env):
    """The task env with a held input u appended to the observation and the tracking reward above; with a
    ``decoder``, the policy's action is a latent z that the decoder turns into joint velocities, a = phi(z, s)."""

    def __init__(self, name: str, sweep_s: float, reach_weight: float, seed: int,
                 decoder: DecoderFile | None = None) -> None:
        self.env = envs.make(name)
        self.decoder = decoder
        base = self.env.unwrapped
        self.variable = usability.ObjectVariable.of(base)
        self.index = self.variable.index[0]
        self.rate = self.variable.span * base.control_dt / sweep_s
        self.reach_weight = reach_weight
        self.rng = np.random.default_rng(seed)
        low = np.append(base.observation_space.low, -1.0)
        high = np.append(base.observation_space.high, 1.0)
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float64)
        self.action_space = (base.action_space if decoder is None else
                             gym.spaces.Box(-1.0, 1.0, (decoder.latent_dim,), dtype=np.float32))
        self.start_key = base.number_options[0] if base.number_options else None  # the variable's reset option

    def _obs(self, s: np.ndarray) -> np.ndarray:
        return np.append(s, self.u)

    def reset(self, *, seed=None, options=None):
        self.u = float(self.rng.choice(HOLDS))
        start = ({} if self.start_key is None else
                 {self.start_key: float(self.rng.uniform(self.variable.low, self.variable.high))})
        s, info = self.env.reset(seed=int(self.rng.integers(2**31)), options=start)
        self.x = float(s[self.index])
        self.s = s
        return self._obs(s), info

    def step(self, action):
        if self.decoder is not None:
            action = self.decoder(np.asarray(action, dtype=np.float64)[None], self.s[None])[0]
        s, _, terminated, truncated, info = self.env.step(action)
        self.s = s
        x = float(s[self.index])
        want = float(np.clip(self.x + self.u * self.rate, self.variable.low, self.variable.high)) - self.x
        reward = -abs((x - self.x) - want) / self.rate - self.reach_weight * info["ee_to_object"]
        self.x = x
        return self._obs(s), reward, terminated, truncated, info


class PolicyDecoder(DecoderFile):
    """The trained policy as a decoder file's call: a = pi(s, u), or with a latent policy a = phi(pi(s, u), s);
    deterministic, within the decoder's limits."""

    def __init__(self, model, meta: dict, decoder: DecoderFile | None = None) -> None:
        super().__init__(meta)
        self.model, self.decoder = model, decoder

    def __call__(self, z: np.ndarray, states: np.ndarray) -> np.ndarray:
        z, states = self.inputs(z, states)
        obs = np.concatenate([states, np.clip(np.nan_to_num(z), -1.0, 1.0)], axis=1)
        action, _ = self.model.predict(obs, deterministic=True)
        if self.decoder is not None:
            action = self.decoder(np.asarray(action, dtype=np.float64), states)
        a = np.clip(action, -self.qd_limit, self.qd_limit)
        a[np.linalg.norm(z, axis=1) <= self.deadband] = 0.0
        return a


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="opening")
    p.add_argument("--steps", type=int, default=60_000)
    p.add_argument("--sweep-s", type=float, default=4.0)
    p.add_argument("--reach-weight", type=float, default=1.0)
    p.add_argument("--resets", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--latent", action="store_true",
                   help="act in the shipped decoder's latent space: a = phi(pi(s, u), s)")
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    from stable_baselines3 import SAC

    torch.set_num_threads(1)
    shipped = decoders.load(decoders.bundled(envs.env_id(args.env)))  # its meta: env, layout, limits, deadband
    env = HeldInputEnv(args.env, args.sweep_s, args.reach_weight, args.seed, shipped if args.latent else None)
    model = SAC("MlpPolicy", env, seed=args.seed, verbose=0)
    start = time.process_time()
    model.learn(total_timesteps=args.steps)
    train_cpu = time.process_time() - start
    decoder = PolicyDecoder(model, shipped.meta, shipped if args.latent else None)
    result = usability.measure(args.env, decoder, usability.UsabilityConfig(resets=args.resets)).to_dict()
    keep = ("n_resets", "assignment", "consistent", "per_direction", "scaling", "reversible", "pours", "opposite")
    report = {"env": args.env, "latent": args.latent, "steps": args.steps, "sweep_s": args.sweep_s, "reach_weight": args.reach_weight,
              "seed": args.seed, "train_cpu_s": round(train_cpu, 1),
              "held": {k: result[k] for k in keep if result.get(k) is not None}}
    print(json.dumps(report, indent=1))
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
