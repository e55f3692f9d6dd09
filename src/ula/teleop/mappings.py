"""Mappings from the 2-D stick to joint velocities: learned latent actions, or the end-effector baseline.

A mapping has a list of modes and a current one; the toggle button steps through them. For latent actions the
modes are the loaded decoders (the paper toggles between two latent spaces); for the end-effector baseline they
are the linear and angular modes (``ula.teleop.ee_control``).

Latent input: a 1-D decoder reads z = u[1] (stick up = +1); a 2-D decoder reads z = (u[0], u[1]).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ula.errors import ArtifactError, ConfigError
from ula.latent import DecoderFile
from ula.teleop.backend import RobotState


class Mapping:
    """Base class: modes, the toggle, and ``command(u, state) -> qd``."""

    kind: str = "mapping"
    modes: tuple[str, ...] = ("default",)

    def __init__(self) -> None:
        self.mode = 0

    @property
    def mode_name(self) -> str:
        return self.modes[self.mode]

    def toggle(self) -> str:
        """Switch to the next mode and return its name."""
        self.mode = (self.mode + 1) % len(self.modes)
        return self.mode_name

    def input_of(self, u: np.ndarray) -> np.ndarray:
        """The part of the stick this mode uses (what is logged as ``u``)."""
        return np.asarray(u, dtype=np.float64)

    def command(self, u: np.ndarray, state: RobotState) -> np.ndarray:
        """Joint velocities (7,) rad/s for stick input u (2,) in state ``state``; not yet safe."""
        raise NotImplementedError


class LatentMapping(Mapping):
    """Latent actions: a = phi(z, s) with one or more decoders (the toggle picks which).

    Args:
        decoders: decoders made for this task.
        env_id: the task's Gymnasium id; a decoder made for another task is refused.
        layout: the task's state layout; a decoder with another layout is refused.
        names: label of each decoder (shown in the overlay and the log), default "latent 1", "latent 2", ...
    """

    kind = "latent"

    def __init__(self, decoders: Sequence[DecoderFile], env_id: str, layout, names: Sequence[str] | None = None
                 ) -> None:
        super().__init__()
        if not decoders:
            raise ConfigError("latent mode needs at least one decoder (--decoder FILE)")
        for dec in decoders:
            dec.check_env(env_id, layout)
        self.decoders = list(decoders)
        self.modes = tuple(names or [f"latent {i + 1}" for i in range(len(decoders))])
        if len(self.modes) != len(self.decoders):
            raise ArtifactError("one name per decoder")

    @property
    def decoder(self) -> DecoderFile:
        return self.decoders[self.mode]

    def input_of(self, u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=np.float64)
        return u[1:2].copy() if self.decoder.latent_dim == 1 else u[:2].copy()

    def command(self, u: np.ndarray, state: RobotState) -> np.ndarray:
        z = self.input_of(u)
        return self.decoder(z[None, :], state.obs[None, :])[0]
