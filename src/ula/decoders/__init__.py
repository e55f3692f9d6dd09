"""Decoder files: loading either form (ula's ``.pt``, an exported ``.onnx``), and the decoders that ship with ula,
one per task of the paper's comparison, so ``ula teleop TASK`` drives the arm right after install (Household has
none yet).

Each is the ``ours`` decoder of the ``default`` preset's committed run (``docs/results/default/TASK_sN``) with the
lowest mean final error over its evaluation, copied from that folder's ``ours.pt``. It was chosen on the evaluation
placements, so its own figures flatter it; the mean over the seeds in the README is the fair estimate. User scenes
have none.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ula.envs import StateLayout, registry
from ula.latent import Decoder, DecoderFile
from ula.onnx_decoder import OnnxDecoder


def load(path: Path, env_id: str | None = None, layout: StateLayout | None = None) -> DecoderFile:
    """Load a decoder file of either form: ``.onnx`` (exported, run by onnxruntime) or ula's own ``.pt``; with
    ``env_id`` (and ``layout``) given, refuse one made for another environment."""
    if Path(path).suffix == ".onnx":
        return OnnxDecoder.load(path, env_id, layout)
    return Decoder.load(path, env_id, layout)


def bundled(env_id: str) -> Path | None:
    """The decoder file shipped for the task with Gymnasium id ``env_id``, or None."""
    task = registry.builtin(env_id)
    if task is None:
        return None
    path = Path(str(resources.files(__name__) / f"{task.name}.pt"))
    return path if path.is_file() else None
