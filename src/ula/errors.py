"""Errors raised by ula. Every error derives from :class:`UlaError` and says how to fix the problem."""

from __future__ import annotations


class UlaError(Exception):
    """Root of all errors raised by ula; the CLI prints its message as one line and exits non-zero."""


class ConfigError(UlaError):
    """A configuration or preset value is invalid."""


class ArtifactError(UlaError):
    """A checkpoint, dataset or decoder file is missing, corrupt or made for something else."""


class EnvironmentSpecError(UlaError):
    """An environment name or scene description is unknown or malformed."""


class RenderError(UlaError):
    """A frame cannot be rendered here (no OpenGL backend that works on this machine)."""


class TeleopError(UlaError):
    """A teleoperation session cannot start or go on (device, viewer, backend)."""


class DeviceError(TeleopError):
    """An input device is missing, unplugged or unusable."""


class ViewerError(TeleopError):
    """A viewer cannot be opened here (no display, no browser support)."""


class RobotError(TeleopError):
    """A real arm refused a command or stopped on its own (reflex, lost connection, wrong setup)."""


class MissingExtraError(UlaError):
    """A feature needs an optional dependency that is not installed."""
