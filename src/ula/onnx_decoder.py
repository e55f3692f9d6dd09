"""A decoder as one ONNX graph, for the robot side: export, verification, and the onnxruntime form.

The graph is the whole mapping :class:`ula.latent.Decoder` computes, not just its network: the stick-range
mapping, the state and action normalisation, the non-finite-input stop, the deadband and the clip to the
joint-speed limits, so a controller that runs the graph gives the same commands without ula or torch. Inputs
``z`` (B, d) and ``state`` (B, n_obs), output ``joint_velocity`` (B, 7), all float64 (the network inside runs
in float32, as in torch); the batch size is free. The graph carries the decoder's metadata (environment, state
layout, latent size, deadband, limits, the source file's digest) as ONNX metadata under ``ula_decoder``, so an
exported file never stands for another decoder or environment; :class:`OnnxDecoder` refuses a file without it.

Needs the optional extra ``pip install -e ".[onnx]"`` (onnx, onnxscript for torch's exporter, onnxruntime).
"""

from __future__ import annotations

import copy
import json
import logging
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ula.envs import StateLayout
from ula.errors import ArtifactError, MissingExtraError
from ula.files import atomic_path
from ula.latent import Decoder, DecoderFile
from ula.provenance import digest

METADATA_KEY = "ula_decoder"
OPSET = 18
CHECK_INPUTS = 10_000
"""Random inputs an export is checked on against the torch decoder."""
CHECK_ATOL = 1e-5
"""Largest difference (rad/s) allowed between the exported graph's command and the torch decoder's."""


def _require(module: str) -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(f"ONNX export needs the optional extra: pip install -e \".[onnx]\" ({module} is "
                                "not installed)") from exc


class _Graph(nn.Module):
    """:meth:`ula.latent.Decoder.__call__` as few torch operations as export to ONNX (each ONNX node costs a
    microsecond or two per call): the stick-range mapping and the state normalisation are folded into the first
    layer's weights, the action de-normalisation into the last layer's, and one test ``x * 0 == 0`` finds every
    NaN and inf. The export check compares the result with the decoder itself."""

    def __init__(self, decoder: Decoder) -> None:
        super().__init__()
        meta, d = decoder.meta, decoder.latent_dim
        n = len(decoder.layout.names)

        def f64(value: Any) -> torch.Tensor:
            return torch.as_tensor(np.asarray(value, dtype=np.float64))

        layers = [copy.deepcopy(m) for m in decoder.net.decoder]
        first, last = layers[0], layers[-1]
        s_std = f64(meta["s_std"])
        scale = torch.cat([f64(meta.get("z_half_range", np.ones(d))), 1.0 / s_std])
        shift = torch.cat([f64(meta.get("z_center", np.zeros(d))), -f64(meta["s_mean"]) / s_std])
        a_std, a_mean = f64(meta["a_std"]), f64(meta["a_mean"])
        with torch.no_grad():
            w, b = first.weight.double(), first.bias.double()
            first.weight.copy_(w * scale)
            first.bias.copy_(b + w @ shift)
            w, b = last.weight.double(), last.bias.double()
            last.weight.copy_(w * a_std[:, None])
            last.bias.copy_(b * a_std + a_mean)
        self.mlp = nn.Sequential(*layers).eval()
        inf = float("inf")
        self.register_buffer("x_low", torch.cat([torch.full((d,), -1.0), torch.full((n,), -inf)]).double())
        self.register_buffer("x_high", torch.cat([torch.full((d,), 1.0), torch.full((n,), inf)]).double())
        self.register_buffer("z_mask", torch.cat([torch.ones(d), torch.zeros(n)]).double())
        self.register_buffer("qd_limit", f64(decoder.qd_limit))
        self.deadband_sq = float(decoder.deadband) ** 2

    def forward(self, z: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        x = torch.cat([z, state], dim=1)
        x0 = x * 0.0  # NaN exactly where x is NaN or inf
        row_finite = x0.sum(dim=1) == 0.0
        x = torch.where(x0 == 0.0, x, 0.0)
        x = torch.minimum(torch.maximum(x, self.x_low), self.x_high)  # z clipped to [-1, 1]
        a = self.mlp(x.to(torch.float32)).to(torch.float64)
        a = torch.where(a * 0.0 == 0.0, a, 0.0)
        a = torch.minimum(torch.maximum(a, -self.qd_limit), self.qd_limit)
        moving = row_finite & ((x * x) @ self.z_mask > self.deadband_sq)
        return torch.where(moving[:, None], a, 0.0)


def _metadata(decoder: Decoder, source: Path | None) -> dict[str, Any]:
    keep = ("format_version", "env_id", "layout", "latent_dim", "deadband", "qd_limit", "ula_version",
            "dataset_source")
    meta = {k: decoder.meta[k] for k in keep if k in decoder.meta}
    meta["qd_limit"] = [float(x) for x in decoder.qd_limit]
    if source is not None:
        meta["source"] = {"file": source.name, "sha256": digest(source)}
    return meta


def random_inputs(decoder: DecoderFile, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` random (z, state) pairs that exercise every branch of the mapping: z inside and beyond [-1, 1] and
    inside the deadband, states around the training data's range, and a few non-finite entries."""
    rng = np.random.default_rng(seed)
    n_obs = len(decoder.layout.names)
    z = rng.uniform(-1.5, 1.5, (n, decoder.latent_dim))
    z[: n // 10] *= decoder.deadband / 1.5  # inside the deadband
    mean = np.asarray(decoder.meta.get("s_mean", np.zeros(n_obs)))
    std = np.asarray(decoder.meta.get("s_std", np.ones(n_obs)))
    states = mean + std * rng.normal(0.0, 1.5, (n, n_obs))
    for x in (z, states):
        rows = rng.choice(n, n // 100, replace=False)
        cols = rng.integers(0, x.shape[1], len(rows))
        x[rows, cols] = rng.choice([np.nan, np.inf, -np.inf], len(rows))
    order = rng.permutation(n)
    return z[order], states[order]


def export(decoder: Decoder, path: Path, source: Path | None = None) -> dict[str, float]:
    """Write ``decoder`` as an ONNX graph to ``path`` (atomically), after checking on :data:`CHECK_INPUTS` random
    inputs that onnxruntime gives the torch decoder's commands within :data:`CHECK_ATOL`.

    Returns the check's largest difference (rad/s) and the number of inputs.
    """
    onnx = _require("onnx")
    _require("onnxscript")
    graph = _Graph(decoder).eval()
    z, states = (torch.zeros(2, decoder.latent_dim, dtype=torch.float64),
                 torch.zeros(2, len(decoder.layout.names), dtype=torch.float64))
    batch = torch.export.Dim("batch", min=1)
    exporter_log = logging.getLogger("torch.onnx")
    level = exporter_log.level
    exporter_log.setLevel(logging.ERROR)  # the exporter's notes (optional torchvision ops skipped, ...)
    try:
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            program = torch.onnx.export(graph, (z, states), input_names=["z", "state"],
                                        output_names=["joint_velocity"], dynamic_shapes=({0: batch}, {0: batch}),
                                        opset_version=OPSET, dynamo=True, verbose=False)
    finally:
        exporter_log.setLevel(level)
    model = program.model_proto
    entry = model.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, json.dumps(_metadata(decoder, source))
    onnx.checker.check_model(model)
    path = Path(path)
    with atomic_path(path) as tmp:
        onnx.save(model, tmp)
        exported = OnnxDecoder.load(tmp)
        z, states = random_inputs(decoder, CHECK_INPUTS)
        diff = float(np.max(np.abs(exported(z, states) - decoder(z, states))))
        if not diff <= CHECK_ATOL:
            raise ArtifactError(f"the exported graph's commands differ from the decoder's by {diff:.3g} rad/s on "
                                f"random inputs (allowed {CHECK_ATOL:g}); not written")
    return {"max_abs_diff": diff, "inputs": CHECK_INPUTS}


class OnnxDecoder(DecoderFile):
    """An exported decoder run by onnxruntime: the same call, checks and metadata as :class:`ula.latent.Decoder`.

    Args:
        session: an ``onnxruntime.InferenceSession`` of an exported graph.
        meta: the graph's ``ula_decoder`` metadata.
    """

    def __init__(self, session: Any, meta: dict[str, Any], path: Path, threads: int) -> None:
        super().__init__(meta)
        self.session = session
        self.path, self.threads = path, threads

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickled as its file (an onnxruntime session cannot be), so evaluation workers can load it."""
        return (OnnxDecoder.load, (self.path, None, None, self.threads))

    def __call__(self, z: np.ndarray, states: np.ndarray) -> np.ndarray:
        z, states = self.inputs(z, states)
        return self.session.run(None, {"z": np.ascontiguousarray(z), "state": np.ascontiguousarray(states)})[0]

    @classmethod
    def load(cls, path: Path, env_id: str | None = None, layout: StateLayout | None = None, threads: int = 1
             ) -> OnnxDecoder:
        """Load an exported graph (one onnxruntime thread by default: a one-sample call is fastest so); with
        ``env_id`` (and ``layout``) given, refuse one made for another environment."""
        ort = _require("onnxruntime")
        path = Path(path)
        if not path.exists():
            raise ArtifactError(f"decoder file {path} does not exist; export one with `ula export`")
        options = ort.SessionOptions()
        options.intra_op_num_threads = options.inter_op_num_threads = threads
        try:
            session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types for a damaged file
            raise ArtifactError(f"{path} is not a readable ONNX graph ({type(exc).__name__}); export it again "
                                "with `ula export`") from exc
        raw = session.get_modelmeta().custom_metadata_map.get(METADATA_KEY)
        if raw is None:
            raise ArtifactError(f"{path} is an ONNX graph without ula's decoder metadata; export it with `ula export`")
        decoder = cls(session, json.loads(raw), path, threads)
        if env_id is not None:
            decoder.check_env(env_id, layout or decoder.layout)
        return decoder
