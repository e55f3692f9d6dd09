"""One call that sets up and runs a whole session: env, backend, device, mapping, viewer and log.

``teleop(SessionConfig(env="opening", decoders=(Path("ours.pt"),)))`` is what ``ula teleop`` runs.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, field, replace
from pathlib import Path
from typing import Annotated, Any

from pydantic import Field

from ula import envs
from ula.decoders import bundled
from ula.decoders import load as load_decoder
from ula.errors import ConfigError, ViewerError
from ula.settings import PositiveFloat, Seed, settings
from ula.teleop.backend import RobotState, SimBackend
from ula.teleop.devices import InputDevice, StickConfig
from ula.teleop.ee_control import EEConfig, EndEffectorMapping
from ula.teleop.franka import FrankaBackend, FrankaConfig
from ula.teleop.gamepad import GamepadConfig, GamepadDevice, KeyboardConfig, KeyboardDevice
from ula.teleop.loop import SessionResult, TeleopConfig, run_session
from ula.teleop.mappings import LatentMapping, Mapping
from ula.teleop.session_log import SessionLog, session_path
from ula.teleop.viewers import NativeViewer, Viewer

MODES = ("latent", "end-effector")
DEVICES = ("auto", "gamepad", "keyboard")
VIEWERS = ("auto", "native", "web", "none")
ROBOTS = ("sim", "franka")


@settings
class SessionConfig:
    """Everything a session needs."""

    env: str = "opening"
    """Task name or Gymnasium id."""
    robot: str = "sim"
    """"sim" (the MuJoCo simulator) or "franka" (a real Panda / FR3 through franky, settings in ``franka``)."""
    mode: str = "latent"
    """"latent" (learned decoders) or "end-effector" (the baseline)."""
    decoders: tuple[Path, ...] = ()
    """Decoder files (.pt or exported .onnx) for latent mode; the toggle button steps through them. None given:
    the decoder that ships with ula for a built-in task (:mod:`ula.decoders`)."""
    device: str = "auto"
    """"gamepad" (any SDL joystick), "keyboard" (the browser page's keys with the web viewer, a small desktop
    window's otherwise), or "auto" (the gamepad if one is plugged in, else the keyboard)."""
    viewer: str = "auto"
    """"native" (MuJoCo desktop viewer), "web" (browser page on 127.0.0.1), "none", or "auto" (native with a
    display, web without)."""
    port: Annotated[int, Field(ge=0, le=65535)] = 0
    """Port of the web view, 0 = first free from 8080."""
    viewer_fps: PositiveFloat = 30.0
    """Most viewer frames per second."""
    log_dir: Path | None = Path("runs/teleop")
    """Folder of the session logs (None: no log)."""
    seed: Seed = 0
    """Seed of the scene's first reset (placement, initial state)."""
    reset_options: dict[str, Any] = field(default_factory=dict)
    """Options of the env's reset (Opening: ``opening`` m, ``q``, ``placement``)."""
    loop: TeleopConfig = field(default_factory=TeleopConfig)
    """Control loop and safety settings."""
    stick: StickConfig = field(default_factory=StickConfig)
    """Deadband and scaling of the stick."""
    gamepad: GamepadConfig = field(default_factory=GamepadConfig)
    """Which gamepad and its button layout (its ``stick`` field is replaced by ``stick`` above)."""
    ee: EEConfig = field(default_factory=EEConfig)
    """End-effector baseline speeds and damping."""
    franka: FrankaConfig = field(default_factory=FrankaConfig)
    """Address, watchdog and motion settings of a real arm (``robot="franka"``)."""
    study: dict[str, Any] | None = None
    """Participant, condition and trial when the session is part of a user study: the log header's ``study`` entry,
    as the study writes it (``dataclasses.asdict`` of a ``ula.study.design.StudyTag``)."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"unknown mode '{self.mode}'; choose {' or '.join(MODES)}")
        if self.device not in DEVICES:
            raise ConfigError(f"unknown device '{self.device}'; choose {' or '.join(DEVICES)}")
        if self.viewer not in VIEWERS:
            raise ConfigError(f"unknown viewer '{self.viewer}'; choose one of {', '.join(VIEWERS)}")
        if self.robot not in ROBOTS:
            raise ConfigError(f"unknown robot '{self.robot}'; choose {' or '.join(ROBOTS)}")
        if self.robot == "franka":
            if not self.loop.realtime:
                raise ConfigError("a real arm runs in real time: loop.realtime must be True with robot 'franka'")
            if self.franka.watchdog_ms / 1000.0 < 2.0 / self.loop.inner_hz:
                raise ConfigError(f"franka.watchdog_ms must cover two inner steps ({2000.0 / self.loop.inner_hz:.0f} "
                                  f"ms at inner_hz {self.loop.inner_hz:g}), got {self.franka.watchdog_ms}")

    def decoder_files(self, env_id: str) -> tuple[Path, ...]:
        """The decoders of latent mode: those given, or the one shipped for a built-in task."""
        if self.decoders:
            return self.decoders
        shipped = bundled(env_id)
        if shipped is None:
            raise ConfigError(f"latent mode needs a decoder: --decoder FILE (none ships for {env_id}; train one "
                              "with `ula train`), or use --mode end-effector")
        return (shipped,)


def make_device(config: SessionConfig, viewer: Viewer | None = None) -> InputDevice:
    """The input device a session config names (not yet connected); "auto" is the gamepad if one is plugged in.
    The keyboard is the browser page's with the browser view, a desktop window's otherwise."""
    gamepad = GamepadDevice(replace(config.gamepad, stick=config.stick))
    if config.device == "gamepad" or config.device == "auto" and gamepad.available():
        return gamepad
    if viewer is not None and viewer.name == "web":
        from ula.teleop.web import BrowserKeyboardDevice

        return BrowserKeyboardDevice(viewer, config.stick)
    return KeyboardDevice(KeyboardConfig(stick=config.stick))


def make_backend(config: SessionConfig, env: envs.PandaTaskEnv) -> SimBackend | FrankaBackend:
    """The simulator, or the real arm ``config.franka`` names (connected, not moved)."""
    if config.robot == "franka":
        return FrankaBackend(env, config.franka, config.reset_options, seed=config.seed)
    return SimBackend(env, config.reset_options, seed=config.seed)


def make_mapping(config: SessionConfig, backend: SimBackend | FrankaBackend) -> Mapping:
    """Latent actions from the decoder files, or the end-effector baseline."""
    if config.mode == "end-effector":
        return EndEffectorMapping(config.ee)
    files = config.decoder_files(backend.env_id)
    decoders = [load_decoder(p, backend.env_id, backend.layout) for p in files]
    return LatentMapping(decoders, backend.env_id, backend.layout, names=decoder_names(files))


def decoder_names(files: Sequence[Path | str]) -> list[str]:
    """Labels of the latent spaces (overlay, session log): each file's stem, or, where stems repeat (two runs'
    ``ours.pt``), as many trailing path parts as tell them apart; the same file twice is numbered."""
    paths = [Path(f).with_suffix("") for f in files]
    names = [p.name for p in paths]
    depth = 1
    while len(set(names)) < len(names) and depth < max(len(p.parts) for p in paths):
        depth += 1
        names = ["/".join(p.parts[-depth:]) for p in paths]
    if len(set(names)) < len(names):
        names = [f"{name} ({i + 1})" for i, name in enumerate(names)]
    return names


def make_viewer(kind: str, fps: float = 30.0, port: int = 0) -> Viewer:
    """A viewer by name: "none", "native" or "web" (browser page on 127.0.0.1, ``port`` 0 = first free)."""
    if kind == "none":
        return Viewer(fps)
    if kind == "native":
        return NativeViewer(fps)
    if kind == "web":
        from ula.teleop.web import WebView

        return WebView(fps=fps, port=port)
    raise ViewerError(f"unknown viewer '{kind}'; choose none, native or web")


def resolve_viewer(kind: str) -> str:
    """"auto" -> "native" with a desktop display, "web" without."""
    if kind != "auto":
        return kind
    return "native" if (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) else "web"


def teleop(config: SessionConfig, announce: Callable[[str], None] = print, *, device: InputDevice | None = None,
           done: Callable[[RobotState], bool] | None = None, log_path: Path | None = None) -> SessionResult:
    """Run one teleoperation session, in the simulator or on a real arm (``config.robot``).

    Args:
        config: the session's settings.
        announce: where to say what was started (URL of the web view, log file, layout); ``print`` by default.
        device: an input device (not yet connected) to use instead of the one ``config.device`` names; scripts
            and tests pass a :class:`ula.teleop.devices.ScriptedDevice`.
        done: called with the state at every decision; True ends the session as ``completed`` (a study trial's
            goals are reached).
        log_path: the log file to write, instead of a new name in ``config.log_dir``.

    Returns:
        The session's result (reason it ended, steps, log path, timing).
    """
    env_id = envs.env_id(config.env)
    if config.mode == "latent" and not config.decoders:  # resolved once: the mapping and the log use the same
        config = replace(config, decoders=config.decoder_files(env_id))
        announce(f"teleop: decoder {config.decoders[0]} (ships with ula: "
                 f"{load_decoder(config.decoders[0], env_id).origin()})")
    env = envs.make(env_id, control_hz=config.loop.control_hz,
                    max_joint_speed=config.loop.safety.max_joint_speed).unwrapped
    backend = make_backend(config, env)
    if config.robot == "franka":
        announce(f"teleop: Franka at {config.franka.host}; the decoder sees the objects fixed where the scene's reset "
                 "puts them (a real arm does not measure them); reset moves the arm home slowly")
    mapping = make_mapping(config, backend)
    viewer: Viewer = make_viewer(resolve_viewer(config.viewer), fps=config.viewer_fps, port=config.port)
    device = device if device is not None else make_device(config, viewer)
    log = None
    try:
        device.connect()
        viewer.open(backend.model, backend.data, backend.env.scene_xml)
        if getattr(viewer, "url", None):
            announce(f"teleop: browser view at {viewer.url} (127.0.0.1 only)")
        if log_path is None and config.log_dir is not None:
            log_path = session_path(config.log_dir, config.env.lower().replace("/", "-"), mapping.kind)
        if log_path is not None:
            log = SessionLog(log_path, log_header(config, env_id, mapping, device))
            announce(f"teleop: logging to {log_path}")
        announce(f"teleop: {env_id}, {mapping.kind} ({', '.join(mapping.modes)}), {device.name}; {device.controls}")
        return run_session(backend, device, mapping, viewer, config.loop, log, done=done)
    finally:
        if log is not None:
            log.close()
        viewer.close()
        device.close()
        backend.close()
        env.close()


def log_header(config: SessionConfig, env_id: str, mapping: Mapping, device: InputDevice) -> dict[str, Any]:
    """The session log's header fields for a session of ``config`` (``ula.teleop.session_log``)."""
    return {"env_id": env_id, "robot": config.robot, "mapping": mapping.kind, "modes": list(mapping.modes),
            "decoders": [str(p) for p in config.decoders], "device": device.name,
            "joystick": getattr(device, "joystick_name", ""), "control_hz": config.loop.control_hz,
            "inner_hz": config.loop.inner_hz, "deadband": config.stick.deadband, "seed": config.seed,
            "reset_options": {k: v for k, v in config.reset_options.items()},
            "safety": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(config.loop.safety).items()},
            "study": config.study}
