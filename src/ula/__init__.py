"""ula: unsupervised latent actions for assistive robot teleoperation."""

import os as _os

# Headless machines have no display: render offscreen with EGL unless the user chose a backend.
if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"
