"""A lead for held-stick latents: re-parametrise the stick per state with a learned model of what a held latent does.

For a decoder phi(z, s), a progress model g(s, z) is fitted to predict how far holding latent z for ``--horizon``
control steps from state s moves the task's variable (:class:`ula.usability.ObjectVariable`, as a fraction of its
range). The data are the decoder's own held inputs in simulation: random latents held 1-2 horizons each from
resets of their own placements (round 0), then, in each further round, from states the aligned mapping itself
reaches (the aligned stick held piecewise for a random time, then random latents). No demonstration is used.

The aligned mapping: stick u with |u| above the deadband selects, from a grid of latents, the one whose predicted
progress along u's direction is |u| times the best one's (full deflection: the best); where no latent is predicted
to move the variable by 1 % of its range that way, it stops. It is judged by :func:`ula.usability.measure` in three
forms: ``stateless`` (the selection made again at every control step, a function of the state alone, as a decoder
file must be), ``commit`` (the selection held for ``--commit`` control steps, then made again), and ``oracle`` (the
simulator instead of g, selection every ``--commit`` steps, +1 and -1 only, on a few resets: the ceiling the model
aims at).

    python benchmarks/aligned_latent.py --env opening --decoder src/ula/decoders/opening.pt
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from ula import envs, usability
from ula.envs import registry, robot
from ula.evaluate import placements
from ula.latent import Decoder, DecoderFile, _mlp

MIN_PROGRESS = 0.01
"""Best predicted progress (fraction of the range) below which the aligned mapping stops."""


class Aligner:
    """The progress model and the selection rule for one decoder."""

    def __init__(self, env_name: str, base: Decoder, horizon: int, seed: int, fingertip: bool = False) -> None:
        self.env_name, self.base, self.horizon, self.fingertip = env_name, base, horizon, fingertip
        self.d = base.latent_dim
        self.rng = np.random.default_rng(seed)
        self.s_mean, self.s_std = np.asarray(base.meta["s_mean"]), np.asarray(base.meta["s_std"])
        probe = envs.make(env_name)
        self.variable = usability.ObjectVariable.of(probe.unwrapped)
        probe.close()
        if self.d == 1:
            grid = np.linspace(-1, 1, 21)[:, None]
        else:
            gx, gy = np.meshgrid(np.linspace(-1, 1, 11), np.linspace(-1, 1, 11))
            grid = np.stack([gx.ravel(), gy.ravel()], 1)
        self.grid = grid[np.linalg.norm(grid, axis=1) > base.deadband]
        self.model: torch.nn.Module | None = None

    def features(self, states: np.ndarray) -> np.ndarray:
        """g's state input: the normalised state, with ``fingertip`` also the fingertip centre (m, from the joints)
        and its offset from every object position entry named *_x, *_y, *_z."""
        x = (states - self.s_mean) / self.s_std
        if not self.fingertip:
            return x
        tip = robot.fingertip_positions(states[:, :robot.N_JOINTS])
        names = self.base.layout.names
        near = [states[:, names.index(n)] - tip[:, "xyz".index(n[-1])] for n in names if n[-2:] in ("_x", "_y", "_z")]
        return np.concatenate([x, tip, *(v[:, None] for v in near)], axis=1)

    def progress(self, states: np.ndarray) -> np.ndarray:
        """(B, K, k): predicted change of the variable (fraction of its range) for every grid latent held."""
        assert self.model is not None
        k = len(self.grid)
        s = torch.as_tensor(self.features(states), dtype=torch.float32).repeat_interleave(k, 0)
        x = torch.cat([s, torch.as_tensor(np.tile(self.grid, (len(states), 1)), dtype=torch.float32)], 1)
        with torch.no_grad():
            return self.model(x).numpy().reshape(len(states), k, -1)

    def select(self, u: np.ndarray, states: np.ndarray, predicted: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """(B, d) latents for sticks ``u`` at ``states``, and (B,) whether to move at all."""
        p = self.progress(states) if predicted is None else predicted
        m = np.linalg.norm(u, axis=1)
        direction = u / np.maximum(m, 1e-9)[:, None]
        along = np.einsum("bkd,bd->bk", p, direction)
        best = along.max(1)
        level = np.clip((m - self.base.deadband) / (1 - self.base.deadband), 0, 1)
        cost = np.abs(along - (level * best)[:, None])
        if self.d == 2:  # prefer motion along the stick's direction
            cost += np.linalg.norm(p - along[..., None] * direction[:, None], axis=2)
        cost[along < 0] = np.inf
        return self.grid[np.argmin(cost, 1)], (m > self.base.deadband) & (best >= MIN_PROGRESS)

    def collect(self, episodes: int, round_: int, batch: int = 12) -> tuple[np.ndarray, ...]:
        """Held-latent labels (states, latents, changes) from ``episodes`` resets of this round's placements."""
        h, d = self.horizon, self.d
        es = [envs.make(self.env_name) for _ in range(batch)]
        starts = registry.task(self.env_name).starts
        spots = placements(self.env_name, episodes, 1_700_000 + 1000 * round_)
        sticks = usability.inputs(d)
        idx, span = list(self.variable.index), self.variable.span
        out: list[list[np.ndarray]] = [[], [], []]
        steps = 100 if round_ == 0 else 100 + 2 * h
        for first in range(0, episodes - batch + 1, batch):
            opts = [{**dict(starts[(first + j) % len(starts)]), "placement": spots[first + j],
                     "q": envs.robot.HOME_Q} for j in range(batch)]
            obs = np.stack([e.reset(seed=10**6 * round_ + first + j, options=o)[0]
                            for j, (e, o) in enumerate(zip(es, opts, strict=True))])
            states = np.empty((batch, steps + 1, obs.shape[1]))
            held = np.full((batch, steps, d), np.nan)
            states[:, 0] = obs
            aligned_until = np.zeros(batch, int) if round_ == 0 else self.rng.integers(0, 101, batch)
            z, z_left = np.zeros((batch, d)), np.zeros(batch, int)
            u, u_left = sticks[self.rng.integers(0, len(sticks), batch)], self.rng.integers(10, 60, batch)
            for t in range(steps):
                aligned = t < aligned_until
                for j in range(batch):
                    if not aligned[j] and z_left[j] <= 0:
                        z[j], z_left[j] = self.rng.uniform(-1, 1, d), self.rng.integers(h, 2 * h)
                    if aligned[j] and u_left[j] <= 0:
                        u[j], u_left[j] = sticks[self.rng.integers(0, len(sticks))], self.rng.integers(10, 60)
                action = self.base(z, obs)
                if aligned.any():
                    chosen, moving = self.select(u, obs)
                    steer = self.base(chosen, obs) * moving[:, None]
                    action = np.where(aligned[:, None], steer, action)
                z_left -= ~aligned
                u_left -= aligned
                obs = np.stack([e.step(action[j])[0] for j, e in enumerate(es)])
                states[:, t + 1] = obs
                held[~aligned, t] = z[~aligned]
            for j in range(batch):
                for t in range(aligned_until[j], steps - h + 1):
                    if np.all(held[j, t:t + h] == held[j, t]):
                        out[0].append(states[j, t])
                        out[1].append(held[j, t])
                        out[2].append((states[j, t + h, idx] - states[j, t, idx]) / span)
        for e in es:
            e.close()
        return tuple(np.array(x) for x in out)

    def fit(self, s: np.ndarray, z: np.ndarray, change: np.ndarray, epochs: int) -> float:
        """Fit g on all labels so far; returns the held-out R^2 (a tenth of the labels)."""
        torch.manual_seed(0)
        f = self.features(s)
        net = _mlp(f.shape[1] + self.d, (128, 128), change.shape[1])
        x = torch.as_tensor(np.concatenate([f, z], 1), dtype=torch.float32)
        y = torch.as_tensor(change, dtype=torch.float32)
        opt = torch.optim.Adam(net.parameters(), lr=1e-3)
        sched = torch.optim.lr_scheduler.StepLR(opt, max(1, epochs // 3), 0.5)
        order = self.rng.permutation(len(x))
        held_out, train = order[: len(x) // 10], order[len(x) // 10:]
        for _ in range(epochs):
            batch_order = self.rng.permutation(train)
            for i in range(0, len(batch_order), 256):
                b = batch_order[i:i + 256]
                loss = ((net(x[b]) - y[b]) ** 2).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
            sched.step()
        self.model = net.eval()
        with torch.no_grad():
            mse = ((net(x[held_out]) - y[held_out]) ** 2).mean().item()
        return 1 - mse / y[held_out].var(0).mean().item()


class AlignedDecoder(DecoderFile):
    """The aligned mapping as a decoder call; ``commit`` > 1 holds each row's selection that many calls (rows are
    the held inputs of :class:`ula.usability._Holder`, which calls :meth:`reset` at every reset)."""

    def __init__(self, aligner: Aligner, commit: int) -> None:
        super().__init__(aligner.base.meta)
        self.aligner, self.commit = aligner, commit
        self.reset()

    def reset(self) -> None:
        self.z = np.zeros((0, self.latent_dim))
        self.moving = np.zeros(0, bool)
        self.age = np.zeros(0, int)

    def __call__(self, u: np.ndarray, states: np.ndarray) -> np.ndarray:
        u, states = self.inputs(u, states)
        n = len(u)
        if n > len(self.z):
            extra = n - len(self.z)
            self.z = np.concatenate([self.z, np.zeros((extra, self.latent_dim))])
            self.moving = np.concatenate([self.moving, np.zeros(extra, bool)])
            self.age = np.concatenate([self.age, np.zeros(extra, int)])
        chosen, moving = self.aligner.select(u, states)
        due = self.age[:n] % self.commit == 0
        self.z[:n][due], self.moving[:n][due] = chosen[due], moving[due]
        self.age[:n] += 1
        return self.aligner.base(self.z[:n], states) * self.moving[:n, None]


def measure(decoder: DecoderFile, env_name: str, resets: int) -> dict:
    original = usability._Holder.hold

    def hold(holder, options, seed):  # a fresh selection at every reset
        if isinstance(decoder, AlignedDecoder):
            decoder.reset()
        return original(holder, options, seed)

    usability._Holder.hold = hold
    try:
        result = usability.measure(env_name, decoder, usability.UsabilityConfig(resets=resets)).to_dict()
    finally:
        usability._Holder.hold = original
    keep = ("n_resets", "assignment", "consistent", "per_direction", "scaling", "reversible", "pours", "opposite")
    return {k: result[k] for k in keep if result.get(k) is not None}


def oracle(aligner: Aligner, resets: int, commit: int) -> dict:
    """+1 and -1 held with the simulator as the model: the share of resets ending near each sign's end."""
    base, h, grid = aligner.base, aligner.horizon, aligner.grid
    cfg = usability.UsabilityConfig(resets=resets)
    main, branches = envs.make(aligner.env_name), [envs.make(aligner.env_name) for _ in grid]
    i0, v = aligner.variable.index[0], aligner.variable
    ends = {1: 0, -1: 0}
    for n, case in enumerate(usability.cases(aligner.env_name, cfg)[:resets]):
        options, seed = usability._options(case), cfg.placement_seed + n
        for sign in (1, -1):
            obs, _ = main.reset(seed=seed, options=options)
            for b in branches:
                b.reset(seed=seed, options=options)
            z = None
            for t in range(100):
                if t % commit == 0:
                    state, ahead = main.unwrapped.episode_state(), np.repeat(obs[None], len(grid), 0)
                    for b in branches:
                        b.unwrapped.set_episode_state(state)
                    for _ in range(h):
                        a = base(grid, ahead)
                        ahead = np.stack([b.step(a[k])[0] for k, b in enumerate(branches)])
                    gain = sign * (ahead[:, i0] - obs[i0]) / v.span
                    z = grid[np.argmax(gain)] if gain.max() >= MIN_PROGRESS else None
                obs = main.step(base(z[None], obs[None])[0] if z is not None else np.zeros(7))[0]
            final = (obs[i0] - v.low) / v.span
            ends[sign] += final > 2 / 3 if sign > 0 else final < 1 / 3
    return {"resets": resets, "+1 at high end": ends[1] / resets, "-1 at low end": ends[-1] / resets}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="opening")
    p.add_argument("--decoder", type=Path, default=Path("src/ula/decoders/opening.pt"))
    p.add_argument("--horizon", type=int, default=40)
    p.add_argument("--episodes", type=int, default=1200)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--epochs", type=int, default=300)
    p.add_argument("--commit", type=int, default=10)
    p.add_argument("--resets", type=int, default=100)
    p.add_argument("--oracle-resets", type=int, default=16)
    p.add_argument("--fingertip", action="store_true", help="give g the fingertip centre and its offsets to the objects")
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    torch.set_num_threads(1)
    base = Decoder.load(args.decoder)
    aligner = Aligner(args.env, base, args.horizon, seed=0, fingertip=args.fingertip)
    report: dict = {"args": {k: str(v) for k, v in vars(args).items()}, "decoder": measure(base, args.env, args.resets)}
    print("decoder as trained:", json.dumps(report["decoder"]), flush=True)
    labels: list[tuple[np.ndarray, ...]] = []
    for r in range(args.rounds):
        start = time.perf_counter()
        labels.append(aligner.collect(args.episodes, r))
        r2 = aligner.fit(*(np.concatenate(x) for x in zip(*labels, strict=True)), epochs=args.epochs)
        row = {"labels": sum(len(x[0]) for x in labels), "held_out_r2": round(r2, 3),
               "seconds": round(time.perf_counter() - start, 1),
               "stateless": measure(AlignedDecoder(aligner, 1), args.env, args.resets)}
        report[f"round {r}"] = row
        print(f"round {r}:", json.dumps(row), flush=True)
    report["commit"] = measure(AlignedDecoder(aligner, args.commit), args.env, args.resets)
    print(f"commit {args.commit}:", json.dumps(report["commit"]), flush=True)
    if args.oracle_resets:
        report["oracle"] = oracle(aligner, args.oracle_resets, args.commit)
        print("oracle:", json.dumps(report["oracle"]), flush=True)
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
