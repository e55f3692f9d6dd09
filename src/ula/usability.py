"""Held-input usability of a decoder: what a person who only holds the stick gets from it.

The simulated human (:mod:`ula.human`) searches held inputs with the simulator as its model, so a decoder it
drives well may still be one a person cannot: a person holds the stick one way and watches. Here each input is
held from a reset for the episode's length, with no search (the action re-decoded from the current state at every
control step, through the env as :func:`ula.envs.make` gives it, command guard included), and the object's
trajectory is judged by the properties Losey et al. (ICRA 2020) ask of latent actions:

* **consistency** (1-D): the two full deflections end the object near opposite ends of its range, with the same
  assignment (which sign goes to which end) as the majority of resets; (2-D) each stick direction moves the
  object the way the majority of resets has for it, and opposite directions move it opposite ways;
* **scaling**: half deflection moves the object the same way as full deflection, and no further;
* **reversibility**: after holding z for half the hold, holding -z for the other half undoes at least half of
  what z did;
* **pouring** (Pouring only): the sign the majority tilts with tilts the cup past pouring.

Resets are the task's evaluation starts on placements of a seed of their own (:data:`PLACEMENT_SEED`). The rules
are functions of the object trajectories (arrays), so they are tested without a simulator. Definitions and
thresholds: docs/usability.md; side-by-side table: ``benchmarks/held_input.py``.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import time
from dataclasses import dataclass, field
from typing import Annotated, Any

import numpy as np
import torch
from pydantic import Field

from ula import envs, seeds
from ula.envs import registry
from ula.envs.pouring import CUP_HEIGHT
from ula.errors import ConfigError, EnvironmentSpecError
from ula.evaluate import placements
from ula.latent import DecoderFile
from ula.processes import worker_init
from ula.settings import MAX_PLACEMENTS, Positive, Seed, settings

PLACEMENT_SEED = seeds.USABILITY_PLACEMENTS
"""Placement seed of the held-input resets (:mod:`ula.seeds`)."""

Share = Annotated[float, Field(gt=0, lt=1)]


@settings
class UsabilityConfig:
    """Which resets are held and the thresholds of the rules (docs/usability.md)."""

    resets: Annotated[int, Field(ge=1, le=MAX_PLACEMENTS)] = 100
    """Least number of resets: placements x the task's evaluation starts, with as many placements as that takes."""
    placement_seed: Seed = PLACEMENT_SEED
    """Seed of the placements (:func:`ula.evaluate.placements`); reset i also seeds the env with this + i."""
    hold_s: Annotated[float, Field(gt=0, le=10.0)] = 10.0
    """How long each input is held, s (at most the episode's 10 s); an even number of control steps, so that the
    reversal starts halfway."""
    half: Share = 0.5
    """The half deflection, as a fraction of full."""
    end_fraction: Annotated[float, Field(gt=0, le=0.5)] = 1 / 3
    """"Near an end": the final value lies within this fraction of the range from that end."""
    dead_zone: Share = 0.01
    """Changes of at most this fraction of the range count as no motion (2-D: of the displacement's length)."""
    recover: Annotated[float, Field(gt=0, le=1)] = 0.5
    """Share of the change that the reversal must undo."""
    angle_tol_deg: Annotated[float, Field(gt=0, lt=90)] = 45.0
    """2-D: a displacement is "in a direction" within this many degrees of it."""
    workers: Positive = 1
    """Processes the resets are shared out among (one torch thread each); the results do not depend on it."""

    def steps(self, control_dt: float) -> int:
        """Control steps of a hold; raises :class:`ConfigError` where ``hold_s`` is not an even number of them."""
        steps = round(self.hold_s / control_dt)
        if steps < 2 or steps % 2 or abs(steps * control_dt - self.hold_s) > 1e-9:
            raise ConfigError(f"UsabilityConfig.hold_s: must be an even number of control steps of {control_dt} s, "
                              f"got {self.hold_s}")
        return steps


# ----- the object variable -----

END_WORDS = {"opening": ("closes", "opens"), "scooping": ("closes", "opens"), "pouring": ("keeps upright", "tilts"),
             "reaching": ("goes to cup 1", "goes to cup 3")}
"""What moving a built-in task's variable to its low and its high end does, for the assignment's text."""


def error_entries(env: envs.PandaTaskEnv, who: str) -> tuple[int, int, list[float]]:
    """Where a task's variable sits: the first entry of its state error (two for a 2-D latent), as (the first
    entry's index in the observation, the latent size, the coverage edges that range it); raises
    :class:`EnvironmentSpecError`, naming ``who`` needs it, for a task that has no such variable."""
    task = env.task
    start, stop = env.layout.error_slice
    d = task.latent_dim
    if d not in (1, 2) or stop - start < d:
        raise EnvironmentSpecError(f"{who} needs a 1-D latent over a state error, or a 2-D one over two error "
                                   f"entries; {task.name} has latent {d} and {stop - start} entries")
    edges = [float(e) for e in env.coverage_edges()]
    if len(edges) < 2 or not edges[-1] > edges[0]:
        raise EnvironmentSpecError(f"{task.name}: {who} needs coverage edges to range its state error, got {edges}")
    return start, d, edges


@dataclass(frozen=True)
class ObjectVariable:
    """The object quantity a task's held inputs are judged on, and its range."""

    name: str
    """Its observation entries' names, comma-separated."""
    index: tuple[int, ...]
    """Its entries in the observation: one (1-D latent) or two (2-D)."""
    low: float
    high: float
    """The range's ends: its low and high end (1-D), and what the dead zone is a fraction of."""
    ends: tuple[str, str]
    """What moving it to the low and to the high end does ("closes", "opens")."""
    pour: float | None = None
    """Pouring: the tilt past which the cup pours, rad."""
    goal_tilt: float | None = None
    """Pouring: the tilt of the task's goal, rad."""

    @property
    def span(self) -> float:
        return self.high - self.low

    @classmethod
    def of(cls, env: envs.PandaTaskEnv) -> ObjectVariable:
        """The variable of a task env: the first entry of its state error (two for a 2-D latent), ranged by its
        coverage edges; for Pouring the cup's tilt over [0, pi] (its lip height's coverage, upright to upside
        down), pouring past pi / 2 (lip height below zero, ``PouringEnv``)."""
        task, layout = env.task, env.layout
        if task.name == "pouring":
            i = layout.names.index("tilt")
            goal = math.acos(float(np.clip(task.goals[0][0] / CUP_HEIGHT, -1.0, 1.0)))
            return cls("tilt", (i,), 0.0, math.pi, END_WORDS["pouring"], pour=math.pi / 2, goal_tilt=goal)
        start, d, edges = error_entries(env, "held-input usability")
        names = layout.names[start:start + d]
        words = END_WORDS.get(task.name, (f"lowers {names[0]}", f"raises {names[0]}"))
        return cls(", ".join(names), tuple(range(start, start + d)), edges[0], edges[-1], words)


def inputs(latent_dim: int, half: float = 0.5) -> np.ndarray:
    """The held inputs, full deflections first, then the same halved: 1-D +1, -1; 2-D (+1, 0), (-1, 0), (0, +1),
    (0, -1)."""
    full = np.array([[1.0], [-1.0]]) if latent_dim == 1 else np.array([[1.0, 0], [-1, 0], [0, 1], [0, -1]])
    return np.concatenate([full, half * full])


def label(z: np.ndarray) -> str:
    """An input for people: "+1", "-0.5", "(+1,0)"."""
    text = [f"{x:+g}" if x else "0" for x in z]
    return text[0] if len(text) == 1 else "(" + ",".join(text) + ")"


# ----- holding the inputs -----

@dataclass
class Holds:
    """The object variable's trajectories under every held input, at every reset."""

    inputs: np.ndarray
    """(K, d): the held inputs (:func:`inputs`)."""
    x: np.ndarray
    """(n, K, T + 1, k): the variable from the reset through T control steps of each input."""
    back: np.ndarray
    """(n, K, T / 2 + 1, k): from the state after T / 2 steps of input j (``back[:, j, 0] == x[:, j, T / 2]``),
    T / 2 steps of its opposite."""
    resets: list[dict[str, Any]] = field(default_factory=list)
    """Per reset: its placement and start options."""


class _Holder:
    """One env per held input and one per reversal, stepped in lockstep with one decoder call per step."""

    def __init__(self, env_name: str, decoder: DecoderFile, config: UsabilityConfig) -> None:
        first = envs.make(env_name)
        base = first.unwrapped
        decoder.check_env(base.spec.id, base.layout)
        self.decoder = decoder
        self.variable = ObjectVariable.of(base)
        self.inputs = inputs(base.latent_dim, config.half)
        self.steps = config.steps(base.control_dt)
        k = len(self.inputs)
        self.forward = [first] + [envs.make(env_name) for _ in range(k - 1)]
        self.backward = [envs.make(env_name) for _ in range(k)]

    def hold(self, options: dict[str, Any], seed: int) -> tuple[np.ndarray, np.ndarray]:
        """(K, T + 1, k) and (K, T / 2 + 1, k) trajectories of the variable from one reset."""
        idx, mid, k = list(self.variable.index), self.steps // 2, len(self.inputs)
        obs = np.stack([e.reset(seed=seed, options=options)[0] for e in self.forward])
        x = np.empty((k, self.steps + 1, len(idx)))
        back = np.empty((k, mid + 1, len(idx)))
        x[:, 0] = obs[:, idx]
        back_obs = obs
        for t in range(self.steps):
            if t == mid:  # the reversal envs take over the forward ones' states
                for f, b in zip(self.forward, self.backward, strict=True):
                    b.reset(seed=seed, options=options)
                    b.unwrapped.set_episode_state(f.unwrapped.episode_state())
                back_obs = obs.copy()
                back[:, 0] = obs[:, idx]
            if t < mid:
                actions = self.decoder(self.inputs, obs)
            else:
                actions = self.decoder(np.concatenate([self.inputs, -self.inputs]), np.concatenate([obs, back_obs]))
                for j, e in enumerate(self.backward):
                    back_obs[j] = e.step(actions[k + j])[0]
                back[:, t - mid + 1] = back_obs[:, idx]
            obs = np.stack([e.step(actions[j])[0] for j, e in enumerate(self.forward)])
            x[:, t + 1] = obs[:, idx]
        return x, back

    def close(self) -> None:
        for e in self.forward + self.backward:
            e.close()


def cases(env_name: str, config: UsabilityConfig) -> list[dict[str, Any]]:
    """Every reset: placements x the task's evaluation starts, at least ``config.resets`` of them."""
    starts = registry.task(env_name).starts
    n = math.ceil(config.resets / len(starts))
    return [{"placement": p, "start": dict(s)} for p in placements(env_name, n, config.placement_seed) for s in starts]


_worker: _Holder | None = None


def _start_worker(env_name: str, decoder: DecoderFile, config: UsabilityConfig) -> None:
    global _worker
    worker_init()
    _worker = _Holder(env_name, decoder, config)


def _options(case: dict[str, Any]) -> dict[str, Any]:
    return {**case["start"], "placement": case["placement"], "q": envs.robot.HOME_Q}


def _worker_hold(job: tuple[int, dict[str, Any], int]) -> tuple[np.ndarray, np.ndarray]:
    assert _worker is not None
    _, case, seed = job
    return _worker.hold(_options(case), seed)


def hold(env_name: str, decoder: DecoderFile, config: UsabilityConfig) -> tuple[Holds, ObjectVariable]:
    """Hold every input from every reset (:func:`cases`); the same trajectories with any number of workers."""
    todo = cases(env_name, config)
    jobs = [(i, c, config.placement_seed + i) for i, c in enumerate(todo)]
    holder = _Holder(env_name, decoder, config)
    try:
        if config.workers > 1 and len(jobs) > 1:
            with multiprocessing.get_context("spawn").Pool(
                    min(config.workers, len(jobs)), initializer=_start_worker,
                    initargs=(env_name, decoder, config)) as pool:
                runs = list(pool.imap(_worker_hold, jobs, chunksize=4))
        else:
            threads = torch.get_num_threads()
            torch.set_num_threads(1)  # batches of at most 2K states: more threads only contend on a busy machine
            try:
                runs = [holder.hold(_options(c), seed) for _, c, seed in jobs]
            finally:
                torch.set_num_threads(threads)
    finally:
        holder.close()
    holds = Holds(holder.inputs, np.stack([r[0] for r in runs]), np.stack([r[1] for r in runs]), todo)
    return holds, holder.variable


# ----- the rules, on arrays -----

def motion(change: np.ndarray, dead: float) -> np.ndarray:
    """Sign of each change, 0 within the dead zone (|change| <= dead)."""
    change = np.asarray(change, dtype=float)
    return np.where(change > dead, 1, np.where(change < -dead, -1, 0))


def end_of(value: np.ndarray, low: float, high: float, fraction: float) -> np.ndarray:
    """Which end each value is near: 1 within ``fraction`` of the range from ``high``, -1 from ``low``, else 0."""
    value = np.asarray(value, dtype=float)
    reach = fraction * (high - low)
    return np.where(value >= high - reach, 1, np.where(value <= low + reach, -1, 0))


def assignment(end_plus: np.ndarray, end_minus: np.ndarray) -> np.ndarray:
    """Per reset, 1 where +z ended near the high end and -z near the low end, -1 the other way round, else 0."""
    end_plus, end_minus = np.asarray(end_plus), np.asarray(end_minus)
    return np.where((end_plus == 1) & (end_minus == -1), 1, np.where((end_plus == -1) & (end_minus == 1), -1, 0))


def majority(signs: np.ndarray) -> int:
    """The more common non-zero sign (1 on a tie), 0 where there is none."""
    signs = np.asarray(signs)
    pos, neg = int(np.sum(signs > 0)), int(np.sum(signs < 0))
    return 0 if pos + neg == 0 else (1 if pos >= neg else -1)


def scaling(x0: np.ndarray, full: np.ndarray, half: np.ndarray, dead: float) -> tuple[np.ndarray, np.ndarray]:
    """1-D, per reset: (judged, holds). Judged where full deflection moved the object; holds where half deflection
    moved it the same way (both outside the dead zone) and no further (|half change| <= |full change| + dead)."""
    cf, ch = np.asarray(full) - x0, np.asarray(half) - x0
    judged = np.abs(cf) > dead
    return judged, judged & (motion(ch, dead) == motion(cf, dead)) & (np.abs(ch) <= np.abs(cf) + dead)


def reversal(x0: np.ndarray, mid: np.ndarray, end: np.ndarray, dead: float, recover: float
             ) -> tuple[np.ndarray, np.ndarray]:
    """Per reset, for values of any dimension in the last axis: (judged, holds). Judged where the first half of the
    hold moved the object by more than ``dead``; holds where the reversal brought it back along that change by at
    least ``recover`` of it."""
    change = np.atleast_1d(np.asarray(mid, dtype=float) - x0)
    undone = np.atleast_1d(np.asarray(mid, dtype=float) - end)
    if change.ndim == 1:
        change, undone = change[:, None], undone[:, None]
    size = np.linalg.norm(change, axis=-1)
    judged = size > dead
    along = np.sum(undone * change, axis=-1) / np.where(judged, size, 1.0)
    return judged, judged & (along >= recover * size)


def all_judged(judged: np.ndarray, holds: np.ndarray) -> np.ndarray:
    """Per reset (rows), whether some column was judged and every judged column holds."""
    judged, holds = np.asarray(judged, dtype=bool), np.asarray(holds, dtype=bool)
    return judged.any(axis=1) & np.all(~judged | holds, axis=1)


def angles(d: np.ndarray) -> np.ndarray:
    """Angle of each 2-D displacement (last axis x, y), rad in (-pi, pi]: from +x (away from the robot) to +y."""
    d = np.asarray(d, dtype=float)
    return np.arctan2(d[..., 1], d[..., 0])


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Absolute difference of angles, rad in [0, pi]."""
    return np.abs((np.asarray(a) - np.asarray(b) + np.pi) % (2 * np.pi) - np.pi)


def circular_median(theta: np.ndarray) -> float | None:
    """The sample angle with the least summed angular distance to all others (the circular median), or None."""
    theta = np.asarray(theta, dtype=float).ravel()
    if theta.size == 0:
        return None
    cost = angle_between(theta[:, None], theta[None, :]).sum(axis=1)
    return float(theta[int(np.argmin(cost))])


# ----- judging -----

@dataclass
class Usability:
    """What a person holding the stick gets from one decoder on one task: shares of resets (0..1)."""

    env: str
    variable: str
    low: float
    high: float
    n_resets: int
    assignment: str
    """The majority's assignment, e.g. "+1 opens, -1 closes" (2-D: each direction's median angle)."""
    consistent: float
    per_direction: dict[str, float]
    """1-D: per input, the share ending near the end the majority assigns to its sign; 2-D: per full direction,
    the share moving within the angle tolerance of its median direction."""
    scaling: float
    reversible: float
    pours: float | None = None
    """Pouring: the share at which the majority's tilting sign, held at full deflection, tilts past pouring."""
    to_goal_tilt: float | None = None
    """Pouring: the same past the goal's tilt."""
    pours_other: float | None = None
    """Pouring: the share at which the other sign pours too (the cup's tilt has no sign: turning it either way
    tilts it)."""
    opposite: dict[str, float] | None = None
    """2-D: per stick axis, the share at which its two directions move the object opposite ways."""
    directions_deg: dict[str, float | None] | None = None
    """2-D: each full direction's median angle of displacement, deg in [0, 360) from +x toward +y."""
    records: list[dict[str, Any]] = field(default_factory=list)
    """Per reset: placement, start, the variable's start, and per input its end, mid-hold and reversal values,
    with each rule's verdict."""
    holds: Holds | None = None
    """The trajectories themselves."""
    seconds: float = 0.0
    """Wall time of the holds."""

    def to_dict(self, trajectories: bool = False) -> dict[str, Any]:
        """A JSON-ready dict; with ``trajectories``, the held trajectories too."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "holds"}
        if trajectories and self.holds is not None:
            out["trajectories"] = {"inputs": self.holds.inputs.tolist(), "x": self.holds.x.tolist(),
                                   "back": self.holds.back.tolist()}
        return out


def judge(holds: Holds, variable: ObjectVariable, config: UsabilityConfig, env: str = "") -> Usability:
    """Apply the rules to held trajectories (1-D or 2-D, by the inputs' size)."""
    if holds.inputs.shape[1] == 1:
        return _judge_1d(holds, variable, config, env)
    return _judge_2d(holds, variable, config, env)


def _common(holds: Holds, variable: ObjectVariable, config: UsabilityConfig) -> dict[str, Any]:
    return {"x0": holds.x[:, 0, 0], "final": holds.x[:, :, -1], "mid": holds.back[:, :, 0],
            "end": holds.back[:, :, -1], "dead": config.dead_zone * variable.span}


def _judge_1d(holds: Holds, v: ObjectVariable, config: UsabilityConfig, env: str) -> Usability:
    c = _common(holds, v, config)
    x0, final, mid, end, dead = c["x0"][:, 0], c["final"][..., 0], c["mid"][..., 0], c["end"][..., 0], c["dead"]
    k = len(holds.inputs) // 2  # full deflections first: +1, -1, then +half, -half
    signs = np.sign(holds.inputs[:, 0]).astype(int)
    ends = end_of(final, v.low, v.high, config.end_fraction)
    assigned = assignment(ends[:, 0], ends[:, 1])
    sign = majority(assigned)
    basis = "ends"
    if sign == 0:  # no reset sent the two directions to opposite ends: which one ends higher
        sign, basis = majority(motion(final[:, 0] - final[:, 1], dead)), "difference"
    consistent = (assigned == sign) & (sign != 0)
    at_end = (ends == (signs * sign)[None, :]) & (sign != 0)
    judged_s, holds_s = zip(*(scaling(x0, final[:, j], final[:, j + k], dead) for j in range(k)), strict=True)
    scales = all_judged(np.stack(judged_s, 1), np.stack(holds_s, 1))
    judged_r, holds_r = zip(*(reversal(x0, mid[:, j], end[:, j], dead, config.recover) for j in range(2 * k)),
                            strict=True)
    reverses = all_judged(np.stack(judged_r, 1), np.stack(holds_r, 1))
    labels = [label(z) for z in holds.inputs]
    if sign == 0:
        text = "none (no direction moves it)"
    else:
        low, high = v.ends
        text = f"+1 {high if sign > 0 else low}, -1 {low if sign > 0 else high}"
        if basis == "difference":
            text += " (by which ends higher: no reset reached opposite ends)"
        else:
            text += f" ({int(np.sum(assigned == sign))} : {int(np.sum(assigned == -sign))} resets at opposite ends)"
    pours = to_goal = other = None
    pour_ok = goal_ok = other_ok = None
    if v.pour is not None:
        peak = holds.x[:, :, :, 0].max(axis=2)  # (n, K): largest tilt over each hold
        pour_sign = majority(motion(peak[:, 0] - peak[:, 1], dead))
        j = 0 if pour_sign >= 0 else 1
        pour_ok = (peak[:, j] >= v.pour) & (pour_sign != 0)
        goal_ok = (peak[:, j] >= v.goal_tilt) & (pour_sign != 0)
        other_ok = (peak[:, 1 - j] >= v.pour) & (pour_sign != 0)
        pours, to_goal, other = float(pour_ok.mean()), float(goal_ok.mean()), float(other_ok.mean())
        text += f"; pours with {'+1' if pour_sign >= 0 else '-1'}" if pour_sign else "; tilts with neither"
    records = []
    for i in range(len(x0)):
        rec = {"reset": i, **holds.resets[i], "x0": float(x0[i]), "assignment": int(assigned[i]),
               "consistent": bool(consistent[i]), "scaling": bool(scales[i]), "reversible": bool(reverses[i]),
               "inputs": {lab: {"final": float(final[i, j]), "end": int(ends[i, j]), "mid": float(mid[i, j]),
                                "reversed": float(end[i, j]), "max": float(holds.x[i, j, :, 0].max()),
                                "min": float(holds.x[i, j, :, 0].min())} for j, lab in enumerate(labels)}}
        if pour_ok is not None:
            rec["pours"], rec["to_goal_tilt"], rec["pours_other"] = bool(pour_ok[i]), bool(goal_ok[i]), bool(
                other_ok[i])
        records.append(rec)
    return Usability(env, v.name, v.low, v.high, len(x0), text, float(consistent.mean()),
                     {lab: float(at_end[:, j].mean()) for j, lab in enumerate(labels)},
                     float(scales.mean()), float(reverses.mean()), pours, to_goal, other, records=records,
                     holds=holds)


def _judge_2d(holds: Holds, v: ObjectVariable, config: UsabilityConfig, env: str) -> Usability:
    c = _common(holds, v, config)
    x0, final, mid, end, dead = holds.x[:, 0, 0], c["final"], c["mid"], c["end"], c["dead"]
    tol = np.deg2rad(config.angle_tol_deg)
    k = len(holds.inputs) // 2  # (+1,0), (-1,0), (0,+1), (0,-1), then the same halved
    d = final - x0[:, None, :]  # (n, K, 2)
    size = np.linalg.norm(d, axis=-1)
    moved = size > dead
    theta = angles(d)
    medians = [circular_median(theta[moved[:, j], j]) for j in range(k)]
    at_dir = np.stack([moved[:, j] & (angle_between(theta[:, j], m) <= tol) if m is not None
                       else np.zeros(len(x0), bool) for j, m in enumerate(medians)], 1)
    axes = {"1": (0, 1), "2": (2, 3)}
    opposite = {a: moved[:, i] & moved[:, j] & (angle_between(theta[:, i], theta[:, j]) >= np.pi - tol)
                for a, (i, j) in axes.items()}
    consistent = at_dir.all(axis=1) & opposite["1"] & opposite["2"]
    judged_s = moved[:, :k]
    holds_s = judged_s & moved[:, k:] & (angle_between(theta[:, k:], theta[:, :k]) <= tol) & (
        size[:, k:] <= size[:, :k] + dead)
    scales = all_judged(judged_s, holds_s)
    judged_r, holds_r = zip(*(reversal(x0, mid[:, j], end[:, j], dead, config.recover)
                              for j in range(2 * k)), strict=True)
    reverses = all_judged(np.stack(judged_r, 1), np.stack(holds_r, 1))
    labels = [label(z) for z in holds.inputs]
    degrees = {labels[j]: None if m is None else round(float(np.rad2deg(m)) % 360.0, 1) for j, m in enumerate(medians)}
    text = ", ".join(f"{lab} {'-' if a is None else f'{a:.0f}'} deg" for lab, a in degrees.items())
    records = []
    for i in range(len(x0)):
        records.append({"reset": i, **holds.resets[i], "x0": x0[i].tolist(), "consistent": bool(consistent[i]),
                        "scaling": bool(scales[i]), "reversible": bool(reverses[i]),
                        "opposite": {a: bool(o[i]) for a, o in opposite.items()},
                        "inputs": {lab: {"final": final[i, j].tolist(), "mid": mid[i, j].tolist(),
                                         "reversed": end[i, j].tolist(), "moved_m": float(size[i, j]),
                                         "angle_deg": float(np.rad2deg(theta[i, j])) % 360.0,
                                         **({"at_direction": bool(at_dir[i, j])} if j < k else {})}
                                   for j, lab in enumerate(labels)}})
    return Usability(env, v.name, v.low, v.high, len(x0), text, float(consistent.mean()),
                     {labels[j]: float(at_dir[:, j].mean()) for j in range(k)}, float(scales.mean()),
                     float(reverses.mean()), opposite={a: float(o.mean()) for a, o in opposite.items()},
                     directions_deg=degrees, records=records, holds=holds)


def measure(env_name: str, decoder: DecoderFile, config: UsabilityConfig | None = None) -> Usability:
    """Hold every input of ``decoder`` from every reset of ``env_name`` and judge the trajectories."""
    config = config or UsabilityConfig()
    start = time.perf_counter()
    holds, variable = hold(env_name, decoder, config)
    result = judge(holds, variable, config, str(env_name))
    result.seconds = time.perf_counter() - start
    return result
