"""Which environment and name a decoder file has, shared by the benchmark scripts that compare decoders
(run them as ``python benchmarks/<name>.py``)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ula import decoders
from ula.envs import registry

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
