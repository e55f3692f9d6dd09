"""Step 2 of the method: a state-conditioned autoencoder, and the decoder artifact a person drives.

Encoder psi(s, a) -> z in [-1, 1]^d (tanh), decoder phi(z, s) -> a, trained on sum ||a - phi(psi(s, a), s)||^2
over normalised states and actions. The decoder is saved as one self-contained file (:class:`Decoder`) holding
its weights, the normalisation, the latent size, the environment id and the state layout; it refuses to drive
an environment with another id or layout.
"""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import torch
from pydantic import Field
from torch import nn

import ula
from ula.data import Dataset
from ula.envs import StateLayout, registry, robot
from ula.errors import ArtifactError, ConfigError
from ula.files import atomic_path
from ula.settings import NonNegativeFloat, Positive, PositiveFloat, Seed, at_most, settings

FORMAT = "ula-decoder"
FORMAT_VERSION = 1
_META_ARRAYS = ("qd_limit", "s_mean", "s_std", "a_mean", "a_std", "z_center", "z_half_range", "deadband")
"""Numbers of a decoder file's metadata that commands are computed from (all must be finite)."""


def _finite(meta: dict[str, Any], state_dict: dict[str, torch.Tensor]) -> bool:
    """Whether every number commands are computed from (:data:`_META_ARRAYS`, the weights) is finite."""
    numbers = [np.asarray(meta.get(k, 0.0), dtype=float) for k in _META_ARRAYS] + [v.numpy() for v in
                                                                                   state_dict.values()]
    return all(np.all(np.isfinite(x)) for x in numbers)


@settings
class LatentConfig:
    """Autoencoder settings."""

    latent_dim: Annotated[int, Field(ge=1, le=2)] = 1
    """Size of z (the joystick's degrees of freedom: 1 or 2)."""
    hidden: tuple[at_most(4096), ...] = (64, 64)
    """Hidden layer sizes of encoder and decoder."""
    epochs: Positive = 300
    """Passes over the dataset."""
    batch_size: Positive = 256
    """Minibatch size."""
    learning_rate: PositiveFloat = 3e-3
    """Adam learning rate (halved every ``epochs // 3`` epochs)."""
    state_noise: NonNegativeFloat = 0.01
    """Std of Gaussian noise added to normalised states during training (robustness to unseen states)."""
    deadband: Annotated[float, Field(ge=0, lt=1)] = 0.1
    """|z| at or below this commands zero velocity: releasing the stick stops the arm."""
    seed: Seed = 0
    """Seed of initialisation and batching."""
    order_weight: NonNegativeFloat = 0.0
    """Weight of the ordering term (0: none): it pulls each pair's latent z toward where the pair's rollout takes
    the task's variable next (:func:`order_labels`), so that one stick direction means "increase" and the other
    "decrease" at every state, and a larger deflection a faster change. Reconstruction alone leaves the latent
    axis unordered: a held input can do one thing here and the opposite there."""
    order_horizon: Positive = 20
    """Control steps ahead over which a pair's ordering label measures the change of the task's variable."""


def _mlp(n_in: int, hidden: tuple[int, ...], n_out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(n_in, h), nn.Tanh()]
        n_in = h
    layers.append(nn.Linear(n_in, n_out))
    return nn.Sequential(*layers)


class Autoencoder(nn.Module):
    """psi(s, a) -> z and phi(z, s) -> a, on normalised s and a."""

    def __init__(self, state_dim: int, action_dim: int, latent_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.encoder = _mlp(state_dim + action_dim, hidden, latent_dim)
        self.decoder = _mlp(latent_dim + state_dim, hidden, action_dim)

    def encode(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.encoder(torch.cat([s, a], dim=-1)))

    def decode(self, z: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        return self.decoder(torch.cat([z, s], dim=-1))

    def forward(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.decode(self.encode(s, a), s)


class DecoderFile:
    """What every form of a decoder knows and checks, whatever computes it (torch here, onnxruntime in
    :mod:`ula.onnx_decoder`): the metadata, the environment check, and the input checks.

    Call it with joystick input z (B, d) in [-1, 1] and states (B, n_obs) (one state serves every z); it returns
    joint velocities (B, 7) in rad/s. The stick's range is mapped onto the range the encoder actually uses (1st to
    99th percentile of the training latents, per dimension), so full deflection reaches the dataset's extreme
    motions. Then: non-finite z or states give zero, z is clipped to [-1, 1], ||z|| <= deadband gives exactly
    zero, and the output is clipped to the joint-speed limit stored in the file (never above the Panda's limits).
    """

    def __init__(self, meta: dict[str, Any]) -> None:
        self.meta = meta
        self.env_id: str = meta["env_id"]
        self.layout = StateLayout.from_dict(meta["layout"])
        self.latent_dim: int = int(meta["latent_dim"])
        self.deadband: float = float(meta["deadband"])
        self.qd_limit = np.minimum(np.asarray(meta["qd_limit"], dtype=np.float64), robot.QD_MAX)

    def inputs(self, z: np.ndarray, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """z and states as float64 (B, d) and (B, n_obs) arrays of one batch size; raise on wrong sizes."""
        z = np.atleast_2d(np.asarray(z, dtype=np.float64))
        states = np.atleast_2d(np.asarray(states, dtype=np.float64))
        if z.ndim != 2 or states.ndim != 2 or z.shape[1] != self.latent_dim or states.shape[1] != len(
                self.layout.names):
            raise ConfigError(f"decoder expects z of size {self.latent_dim} and states of size "
                              f"{len(self.layout.names)}, got shapes {z.shape} and {states.shape}")
        if len(states) == 1 and len(z) > 1:
            states = np.repeat(states, len(z), axis=0)
        if len(states) != len(z):
            raise ConfigError(f"decoder got {len(z)} inputs z but {len(states)} states")
        return z, states

    def origin(self) -> str:
        """What the decoder was made from, read from its metadata, for people (e.g. "ours, run seed 6, from 5
        pre-training snapshots")."""
        source = self.meta.get("dataset_source") or {}
        parts = [str(source.get("method", "unknown method")), f"run seed {source.get('seed', '?')}"]
        if source.get("files"):
            parts.append(f"from {len(source['files'])} pre-training snapshots")
        elif source.get("policy"):
            parts.append(f"from {source['policy']} data")
        return ", ".join(parts)

    def check_env(self, env_id: str, layout: StateLayout) -> None:
        """Raise if this decoder was made for another environment or state layout."""
        if not registry.drives(self.env_id, env_id):
            raise ArtifactError(f"decoder was trained for '{self.env_id}', not '{env_id}'; train one for "
                                f"'{env_id}' with `ula train`")
        if layout.names != self.layout.names:
            raise ArtifactError(f"decoder's state layout {self.layout.names} does not match the environment's "
                                f"{layout.names}")


class Decoder(DecoderFile):
    """The teleoperation mapping a = phi(z, s) as trained (a torch network), with everything needed to use it
    safely (:class:`DecoderFile`)."""

    def __init__(self, net: nn.Module, meta: dict[str, Any]) -> None:
        super().__init__(meta)
        self.net = net.eval()
        self._s_mean = torch.as_tensor(meta["s_mean"], dtype=torch.float32)
        self._s_std = torch.as_tensor(meta["s_std"], dtype=torch.float32)
        self._a_mean = np.asarray(meta["a_mean"])
        self._a_std = np.asarray(meta["a_std"])
        self._z_center = np.asarray(meta.get("z_center", np.zeros(self.latent_dim)))
        self._z_half = np.asarray(meta.get("z_half_range", np.ones(self.latent_dim)))

    def __call__(self, z: np.ndarray, states: np.ndarray) -> np.ndarray:
        z, states = self.inputs(z, states)
        bad = ~(np.all(np.isfinite(z), axis=1) & np.all(np.isfinite(states), axis=1))
        z = np.clip(np.nan_to_num(z), -1.0, 1.0)
        latent = self._z_center + z * self._z_half
        s = torch.as_tensor(np.nan_to_num(states), dtype=torch.float32)
        with torch.no_grad():
            out = self.net((s - self._s_mean) / self._s_std, torch.as_tensor(latent, dtype=torch.float32)).numpy()
        a = out.astype(np.float64) * self._a_std + self._a_mean
        a = np.clip(np.nan_to_num(a, nan=0.0, posinf=0.0, neginf=0.0), -self.qd_limit, self.qd_limit)
        stop = bad | (np.linalg.norm(z, axis=1) <= self.deadband)
        a[stop] = 0.0
        return a

    def save(self, path: Path) -> Path:
        """Write the decoder file; refuses (:class:`ArtifactError`, nothing written) weights or normalisation that
        are not finite: a diverged training must not leave a decoder a later stage trusts."""
        path = Path(path)
        if not _finite(self.meta, self.net.state_dict()):
            raise ArtifactError(f"decoder {path} not saved: its weights or normalisation hold NaN or inf (training "
                                f"diverged, reconstruction loss {self.meta.get('train_loss')}); check the dataset")
        with atomic_path(path) as tmp:
            torch.save({"meta": self.meta, "state_dict": self.net.state_dict()}, tmp)
        return path

    @classmethod
    def load(cls, path: Path, env_id: str | None = None, layout: StateLayout | None = None) -> Decoder:
        """Load a decoder file; with ``env_id`` (and ``layout``) given, refuse one made for another env."""
        path = Path(path)
        if not path.exists():
            raise ArtifactError(f"decoder file {path} does not exist; train one with `ula train`")
        try:
            blob = torch.load(path, map_location="cpu", weights_only=True)
            meta = blob["meta"]
            if meta.get("format") != FORMAT:
                raise ArtifactError(f"{path} is not a ula decoder")
            if not 1 <= int(meta.get("format_version", 0)) <= FORMAT_VERSION:
                raise ArtifactError(f"decoder file {path} has format version {meta.get('format_version')}; this ula "
                                    f"reads 1..{FORMAT_VERSION} (upgrade ula, or retrain it with `ula train`)")
            net = _DecoderNet(len(meta["layout"]["names"]), len(meta["a_mean"]), int(meta["latent_dim"]),
                              tuple(meta["hidden"]))
            net.load_state_dict(blob["state_dict"])
        except ArtifactError:
            raise
        except Exception as exc:  # torch / pickle raise many types for a damaged file
            raise ArtifactError(f"decoder file {path} is corrupt ({type(exc).__name__}); retrain it with "
                                "`ula train`") from exc
        if not _finite(meta, blob["state_dict"]):
            raise ArtifactError(f"decoder file {path} holds NaN or inf weights or normalisation; retrain it with "
                                "`ula train`")
        decoder = cls(net, meta)
        if env_id is not None:
            decoder.check_env(env_id, layout or decoder.layout)
        return decoder


class _DecoderNet(nn.Module):
    """phi(z, s) on normalised states; output in normalised action units."""

    def __init__(self, state_dim: int, action_dim: int, latent_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.decoder = _mlp(latent_dim + state_dim, hidden, action_dim)

    def forward(self, s: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return self.decoder(torch.cat([z, s], dim=-1))


def order_labels(dataset: Dataset, dims: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Each pair's ordering label: where its rollout takes the task's variable next, in [-1, 1] per latent
    dimension, and whether that variable moves there at all.

    The variable is the first ``dims`` entries of the state error (the drawer's opening, the lid's angle, the ball's
    position, the hand's place along the row of cups). A pair's change is the variable ``horizon`` steps later in
    its own episode (its episode's last state where that comes first) minus the variable now, so that the steps
    that bring the hand to an object get the sign of what the hand then does with it. Changes are divided by their
    90th percentile of magnitude per dimension and clipped to [-1, 1]; a pair whose change is under 1 % of that
    scale in every dimension gets no label (``moves`` False): its latent is left to the reconstruction.

    Returns:
        (N, dims) labels and (N,) whether each pair has one.
    """
    lo = dataset.layout.error_slice[0]
    now = dataset.observations[:, lo:lo + dims]
    after = dataset.next_observations[:, lo:lo + dims]
    ends = np.append(dataset.episode[1:] != dataset.episode[:-1], True)
    last = np.zeros(len(dataset), dtype=np.int64)  # index of each pair's episode's last pair
    stop = len(dataset) - 1
    for i in range(len(dataset) - 1, -1, -1):
        if ends[i]:
            stop = i
        last[i] = stop
    ahead = np.minimum(np.arange(len(dataset)) + horizon - 1, last)
    change = after[ahead] - now
    scale = np.maximum(np.percentile(np.abs(change), 90, axis=0), 1e-9)
    moves = np.any(np.abs(change) > 0.01 * scale, axis=1)
    return np.clip(change / scale, -1.0, 1.0), moves


def train(dataset: Dataset, config: LatentConfig, qd_limit: np.ndarray, progress: bool = False
          ) -> tuple[Decoder, dict[str, float]]:
    """Train the autoencoder on a dataset and return the decoder and training statistics.

    Args:
        dataset: (s, a) pairs.
        config: autoencoder settings.
        qd_limit: (7,) joint-speed limit the decoder's output is clipped to, rad/s.
        progress: print the loss every tenth of training.
    """
    torch.set_num_threads(1)  # small MLPs: one thread is fastest and immune to contention
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    s = dataset.observations.astype(np.float32)
    a = dataset.actions.astype(np.float32)
    s_mean, s_std = s.mean(0), s.std(0) + 1e-3
    a_mean, a_std = a.mean(0), a.std(0) + 1e-3
    s_n = torch.as_tensor((s - s_mean) / s_std)
    a_n = torch.as_tensor((a - a_mean) / a_std)
    ordered = config.order_weight > 0
    if ordered:
        labels, moves = order_labels(dataset, config.latent_dim, config.order_horizon)
        y = torch.as_tensor(labels.astype(np.float32))
        w = torch.as_tensor(moves.astype(np.float32))
    ae = Autoencoder(s.shape[1], a.shape[1], config.latent_dim, config.hidden)
    opt = torch.optim.Adam(ae.parameters(), lr=config.learning_rate)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=max(1, config.epochs // 3), gamma=0.5)
    n = len(s_n)
    start = time.time()
    for epoch in range(config.epochs):
        perm = torch.as_tensor(rng.permutation(n))
        total = 0.0
        for i in range(0, n, config.batch_size):
            idx = perm[i : i + config.batch_size]
            s_b = s_n[idx] + config.state_noise * torch.randn(len(idx), s_n.shape[1])
            z_b = ae.encode(s_b, a_n[idx])
            loss = ((ae.decode(z_b, s_b) - a_n[idx]) ** 2).sum(-1).mean()
            if ordered:
                loss = loss + config.order_weight * (w[idx] * ((z_b - y[idx]) ** 2).sum(-1)).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        sched.step()
        if progress and (epoch + 1) % max(1, config.epochs // 10) == 0:
            print(f"  epoch {epoch + 1}/{config.epochs}: loss {total / n:.4f}")
    with torch.no_grad():
        recon = ae(s_n, a_n)
        mse = float(((recon - a_n) ** 2).sum(-1).mean())
        z = ae.encode(s_n, a_n).numpy()
    z_lo, z_hi = np.percentile(z, 1, axis=0), np.percentile(z, 99, axis=0)
    stats = {"train_loss": mse, "seconds": time.time() - start, "z_p01": z_lo.tolist(), "z_p99": z_hi.tolist(),
             "pairs": n}

    net = _DecoderNet(s.shape[1], a.shape[1], config.latent_dim, config.hidden)
    net.decoder.load_state_dict(ae.decoder.state_dict())
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "env_id": dataset.env_id,
        "layout": dataset.layout.to_dict(),
        "latent_dim": config.latent_dim,
        "hidden": list(config.hidden),
        "deadband": config.deadband,
        "qd_limit": [float(x) for x in qd_limit],
        "s_mean": [float(x) for x in s_mean],
        "s_std": [float(x) for x in s_std],
        "a_mean": [float(x) for x in a_mean],
        "a_std": [float(x) for x in a_std],
        "z_center": [float(x) for x in (z_lo + z_hi) / 2],
        "z_half_range": [float(max(x, 1e-3)) for x in (z_hi - z_lo) / 2],
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(config).items()},
        "dataset_source": dataset.source,
        "train_loss": mse,
        "ula_version": ula.__version__,
    }
    return Decoder(net, meta), stats
