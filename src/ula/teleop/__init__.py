"""Real-time joystick teleoperation of the Panda: input devices, mappings, the safety layer, the control loop,
viewers and session logs (see docs/teleop.md).

Flow of one control step: :class:`InputDevice` -> :class:`Mapping` (decoder or end-effector controller)
-> :class:`SafetyLayer` -> :class:`RobotBackend`, paced by :func:`run_session`, logged by :class:`SessionLog`.
Names are imported on first use, so ``import ula.teleop`` (and the ``ula`` command's parser) stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "backend": ("RobotBackend", "RobotState", "SimBackend"),
    "devices": ("Action", "InputDevice", "InputSample", "ScriptedDevice", "StickConfig", "apply_stick"),
    "ee_control": ("EE_MODES", "EEConfig", "EndEffectorMapping"),
    "gamepad": ("GamepadConfig", "GamepadDevice", "KeyboardConfig", "KeyboardDevice"),
    "loop": ("SessionResult", "TeleopConfig", "run_session", "timing_summary"),
    "mappings": ("LatentMapping", "Mapping"),
    "metrics": ("SessionMetrics", "format_table", "metrics_of_logs", "session_metrics"),
    "safety": ("SafetyConfig", "SafetyLayer", "Watchdog"),
    "session": ("SessionConfig", "make_viewer", "teleop"),
    "session_log": ("SessionLog", "read_log"),
    "viewers": ("NativeViewer", "Overlay", "Viewer"),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}
__all__ = [
    "EE_MODES",
    "Action",
    "EEConfig",
    "EndEffectorMapping",
    "GamepadConfig",
    "GamepadDevice",
    "InputDevice",
    "InputSample",
    "KeyboardConfig",
    "KeyboardDevice",
    "LatentMapping",
    "Mapping",
    "NativeViewer",
    "Overlay",
    "RobotBackend",
    "RobotState",
    "SafetyConfig",
    "SafetyLayer",
    "ScriptedDevice",
    "SessionConfig",
    "SessionLog",
    "SessionMetrics",
    "SessionResult",
    "SimBackend",
    "StickConfig",
    "TeleopConfig",
    "Viewer",
    "Watchdog",
    "apply_stick",
    "format_table",
    "make_viewer",
    "metrics_of_logs",
    "read_log",
    "run_session",
    "session_metrics",
    "teleop",
    "timing_summary",
]


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'ula.teleop' has no attribute '{name}'")
    return getattr(importlib.import_module(f"ula.teleop.{_WHERE[name]}"), name)
