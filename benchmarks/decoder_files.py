"""Which environment and name a decoder file has, shared by the benchmark scripts that compare decoders
(run them as ``python benchmarks/<name>.py``)."""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ula import decoders
from ula.envs import registry
from ula.provenance import CpuShare

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "src" / "ula" / "decoders"


def env_of(path: Path, override: str | None, folder: Path | None = None, prog: str = "benchmark") -> str:
    """The environment a decoder is run on: ``override``; else the env of the run whose ``config.json`` is in
    ``folder`` (default: the decoder's own folder), a scene path taken relative to the repository; else the
    built-in task its file was made for. Exits with a message for a user scene's decoder without either."""
    if override:
        return override
    config = (folder or path.parent) / "config.json"
    if config.is_file():
        env = json.loads(config.read_text()).get("pretrain", {}).get("env")
        if env:
            return str(ROOT / env) if not Path(env).is_absolute() and (ROOT / env).exists() else env
    env_id = decoders.load(path).env_id
    task = registry.builtin(env_id)
    if task is None:
        sys.exit(f"{prog}: {path} was made for {env_id}; give its scene with --env")
    return task.name


def name_of(path: Path) -> str:
    """A decoder's short name in a table: "shipped TASK", or its folder and stem."""
    path = path.resolve()
    if path.parent == SHIPPED:
        return f"shipped {path.stem}"
    return f"{path.parent.name}/{path.stem}"


def finish(share: CpuShare, json_path: Path | None, report: dict[str, Any], default: Callable[[Any], Any]) -> None:
    """End a comparison: print the CPU seconds of this run and of every other process meanwhile (the machine's
    load), and write ``report`` to ``json_path`` if one was given (``default`` serialises what json cannot)."""
    cpu = share.read()
    print()
    print(f"CPU seconds: this run {cpu['this_run']}, every other process meanwhile {cpu['other_processes']}; "
          f"load average {os.getloadavg()[0]:.2f} at the end")
    if json_path:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(report, default=default))
