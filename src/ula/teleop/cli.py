"""The ``ula teleop`` subcommand (argument parsing only; the work is in the library).

    ula teleop ENV [--decoder FILE [--decoder FILE2]] [--device gamepad|keyboard] [--viewer auto|native|web|none]
    ula teleop ENV --mode end-effector ...
    ula teleop ENV --robot franka --robot-host HOST ...
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path
from typing import Any

from ula.arguments import finite_float, int_in, seed

MAX_RATE_HZ = 100.0
"""Highest decision rate: a decision decodes, guards and logs a command, and the simulator steps in between; far
faster, the loop only spins late."""


def add_parsers(sub: Any) -> None:
    """Add the ``teleop`` subcommand to the ``ula`` parser's subparsers."""
    p = sub.add_parser("teleop", help="drive the simulated arm with a gamepad through a decoder or the "
                                      "end-effector baseline (docs/teleop.md)")
    p.add_argument("env", help="environment name (e.g. opening)")
    p.add_argument("--decoder", type=Path, action="append", default=[],
                   help="decoder file (.pt, or .onnx from `ula export`); give two to toggle between latent spaces "
                        "(none: the one that ships for a built-in task)")
    p.add_argument("--mode", choices=("latent", "end-effector"), default="latent", help="mapping")
    p.add_argument("--device", choices=("auto", "gamepad", "keyboard"), default="auto",
                   help="input device; auto: the gamepad if one is plugged in, else the keyboard (the browser page's "
                        "keys with the browser view)")
    p.add_argument("--viewer", choices=("auto", "native", "web", "none"), default="auto",
                   help="auto: native with a display, web (http://localhost:PORT/) without")
    p.add_argument("--robot", choices=("sim", "franka"), default="sim",
                   help="sim: the MuJoCo simulator; franka: a real Panda / FR3 through franky (pip install "
                        "'ula[franka]'; docs/teleop.md)")
    p.add_argument("--robot-host", default=None,
                   help="address of the arm's FCI interface (default: ula.teleop.franka.FrankaConfig.host)")
    p.add_argument("--port", type=int_in(0, 65535), default=0, help="web view port (0: first free from 8080)")
    p.add_argument("--rate", type=finite_float(0.0, MAX_RATE_HZ, above=True), default=10.0,
                   help=f"decision rate, Hz (at most {MAX_RATE_HZ:g})")
    p.add_argument("--duration", type=finite_float(0.0, above=True), default=None, help="end after this many seconds")
    p.add_argument("--deadband", type=finite_float(0.0, 1.0, below=True), default=0.1, help="stick deadband (radius, 0..1)")
    p.add_argument("--scale", type=finite_float(0.0, above=True), default=1.0, help="stick gain")
    p.add_argument("--max-joint-speed", type=finite_float(0.0, above=True), default=1.0, help="joint speed cap, rad/s")
    p.add_argument("--gamepad-index", type=int_in(0), default=0, help="which joystick (SDL index)")
    p.add_argument("--reset", action="append", default=[], metavar="KEY=VALUE",
                   help="env reset option, number values (e.g. opening=0.12)")
    p.add_argument("--seed", type=seed, default=0, help="seed of the scene")
    p.add_argument("--log-dir", type=Path, default=Path("runs/teleop"), help="folder of session logs")
    p.add_argument("--no-log", action="store_true", help="do not write a session log")


def dispatch(args: argparse.Namespace) -> int:
    """Run ``ula teleop``; errors are :class:`ula.errors.UlaError` (the CLI prints them)."""
    from ula.errors import ConfigError
    from ula.teleop.devices import StickConfig
    from ula.teleop.franka import FrankaConfig
    from ula.teleop.gamepad import GamepadConfig
    from ula.teleop.loop import TeleopConfig, timing_summary
    from ula.teleop.metrics import format_table, metrics_of_logs
    from ula.teleop.safety import SafetyConfig
    from ula.teleop.session import SessionConfig, teleop

    options: dict[str, Any] = {}
    for item in args.reset:
        key, sep, value = item.partition("=")
        try:
            options[key] = float(value)
        except ValueError:
            sep = ""
        if not sep or not key or not math.isfinite(options.get(key, 0.0)):
            raise ConfigError(f"--reset takes KEY=NUMBER, a finite number (e.g. opening=0.12), got '{item}'")
    if args.mode == "end-effector" and args.decoder:
        raise ConfigError("--decoder is for latent mode; end-effector mode (--mode end-effector) uses none")
    if options:
        from ula import envs

        env = envs.make(args.env)
        known = env.unwrapped.reset_number_keys()
        env.close()
        if set(options) - known:
            raise ConfigError(f"--reset {', '.join(sorted(set(options) - known))}: not a reset option of "
                              f"{args.env}; its options: {', '.join(sorted(known))}")
    loop = TeleopConfig(control_hz=args.rate, inner_hz=max(50.0, args.rate), duration_s=args.duration,
                        safety=SafetyConfig(max_joint_speed=args.max_joint_speed))
    franka = FrankaConfig(host=args.robot_host) if args.robot_host else FrankaConfig()
    config = SessionConfig(env=args.env, robot=args.robot, franka=franka, mode=args.mode,
                           decoders=tuple(args.decoder), device=args.device, viewer=args.viewer, port=args.port,
                           log_dir=None if args.no_log else args.log_dir, seed=args.seed, reset_options=options,
                           loop=loop, stick=StickConfig(deadband=args.deadband, scale=args.scale),
                           gamepad=dataclasses.replace(GamepadConfig(), index=args.gamepad_index))
    result = teleop(config)
    timing = timing_summary(result)
    print(f"teleop: ended ({result.reason}) after {result.steps} steps; late p99 "
          f"{timing.get('late_p99_ms', 0.0):.1f} ms, decoder+safety {timing.get('compute_mean_pct', 0.0):.1f}% "
          "of the period")
    if result.log_path is not None and result.steps:
        print(format_table(metrics_of_logs([result.log_path])))
    return 0
