"""ula: unsupervised latent actions for assistive robot teleoperation."""

__version__ = "0.1.0"
