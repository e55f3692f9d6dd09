"""Decoders exported to ONNX: the same commands as the torch decoder, the same checks, and `ula export`."""

from __future__ import annotations

import pickle
import sys

import numpy as np
import onnx
import pytest
from helpers import assert_one_line_error

from ula import envs, onnx_decoder
from ula.decoders import load as load_decoder
from ula.errors import ArtifactError, ConfigError
from ula.latent import Decoder
from ula.onnx_decoder import OnnxDecoder


@pytest.fixture(scope="module")
def exported(tmp_path_factory, trained_decoder, decoder_file):
    path = tmp_path_factory.mktemp("onnx") / "opening.onnx"
    check = onnx_decoder.export(trained_decoder, path, source=decoder_file)
    return path, check


def test_export_equals_torch_decoder_on_random_inputs(exported, trained_decoder):
    path, check = exported
    assert check["inputs"] == 10_000 and check["max_abs_diff"] <= onnx_decoder.CHECK_ATOL
    graph = OnnxDecoder.load(path)
    z, states = onnx_decoder.random_inputs(trained_decoder, 10_000, seed=7)  # other inputs than the export's check
    torch_a, onnx_a = trained_decoder(z, states), graph(z, states)
    assert np.max(np.abs(onnx_a - torch_a)) <= onnx_decoder.CHECK_ATOL
    # The checks inside the graph: non-finite input and the deadband give exactly zero, the rest is within limits.
    bad = ~(np.isfinite(z).all(1) & np.isfinite(states).all(1))
    dead = np.linalg.norm(np.clip(np.nan_to_num(z), -1, 1), axis=1) <= trained_decoder.deadband
    assert bad.sum() > 50 and dead.sum() > 500
    assert np.all(onnx_a[bad | dead] == 0.0)
    assert np.all(np.abs(onnx_a) <= trained_decoder.qd_limit)
    moving = ~(bad | dead)
    assert np.all(np.abs(onnx_a[moving]).max(1) > 0)


def test_export_of_a_saturating_2d_decoder_stays_within_limits(tmp_path, decoder_factory):
    env = envs.make("pushing")
    decoder = decoder_factory(env, latent_dim=2, scale=8.0, qd_limit=np.full(7, 0.5))  # most outputs clipped
    env.close()
    check = onnx_decoder.export(decoder, tmp_path / "push.onnx")
    graph = OnnxDecoder.load(tmp_path / "push.onnx")
    z, states = onnx_decoder.random_inputs(decoder, 2_000, seed=3)
    a = graph(z, states)
    assert check["max_abs_diff"] <= onnx_decoder.CHECK_ATOL
    assert np.all(np.abs(a) <= 0.5) and np.mean(np.isclose(np.abs(a), 0.5)) > 0.5


def test_exported_file_carries_the_decoders_metadata(exported, trained_decoder, decoder_file):
    path, _ = exported
    graph = OnnxDecoder.load(path)
    assert graph.env_id == trained_decoder.env_id == "ula/Opening-v0"
    assert graph.layout.names == trained_decoder.layout.names
    assert graph.latent_dim == 1 and graph.deadband == trained_decoder.deadband
    np.testing.assert_array_equal(graph.qd_limit, trained_decoder.qd_limit)
    assert graph.meta["source"]["file"] == decoder_file.name and len(graph.meta["source"]["sha256"]) == 64
    model = onnx.load(path)
    assert [i.name for i in model.graph.input] == ["z", "state"]
    assert [o.name for o in model.graph.output] == ["joint_velocity"]


def test_load_decoder_picks_the_form_and_checks_the_environment(exported, decoder_file):
    path, _ = exported
    assert isinstance(load_decoder(path), OnnxDecoder)
    assert isinstance(load_decoder(decoder_file), Decoder)
    with pytest.raises(ArtifactError, match="trained for 'ula/Opening-v0', not 'ula/Pushing-v0'"):
        load_decoder(path, env_id="ula/Pushing-v0")


def test_exported_decoder_refuses_wrong_sizes_and_survives_pickling(exported):
    path, _ = exported
    graph = OnnxDecoder.load(path)
    with pytest.raises(ConfigError, match="decoder expects z of size 1"):
        graph(np.zeros((1, 2)), np.zeros((1, len(graph.layout.names))))
    copy = pickle.loads(pickle.dumps(graph))  # evaluation workers receive decoders pickled
    state = np.zeros((1, len(graph.layout.names)))
    np.testing.assert_array_equal(copy(np.full((3, 1), 0.7), state), graph(np.full((3, 1), 0.7), state))


def test_onnx_file_without_ula_metadata_or_damaged_is_refused(tmp_path, exported):
    path, _ = exported
    model = onnx.load(path)
    del model.metadata_props[:]
    onnx.save(model, tmp_path / "bare.onnx")
    with pytest.raises(ArtifactError, match="without ula's decoder metadata"):
        OnnxDecoder.load(tmp_path / "bare.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not a graph")
    with pytest.raises(ArtifactError, match="not a readable ONNX graph"):
        OnnxDecoder.load(tmp_path / "junk.onnx")


def test_cli_exports_every_decoder_of_a_run(tmp_path, cli, decoder_file):
    run = tmp_path / "run"
    (run / "decoders").mkdir(parents=True)
    (run / "decoders" / "ours.pt").write_bytes(decoder_file.read_bytes())
    (run / "decoders" / "random.pt").write_bytes(decoder_file.read_bytes())
    proc = cli("export", str(run), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert sorted(p.name for p in (run / "export").iterdir()) == ["ours.onnx", "random.onnx"]
    assert "equal to" in proc.stdout and "10000 random inputs" in proc.stdout
    assert OnnxDecoder.load(run / "export" / "ours.onnx", env_id="ula/Opening-v0").latent_dim == 1


def test_cli_export_of_nothing_or_a_broken_file_is_one_line(tmp_path, cli):
    (tmp_path / "empty").mkdir()
    assert_one_line_error(cli("export", str(tmp_path / "empty"), cwd=tmp_path), "holds no decoders")
    (tmp_path / "broken.pt").write_bytes(b"junk")
    assert_one_line_error(cli("export", str(tmp_path / "broken.pt"), cwd=tmp_path), "corrupt")
    assert not (tmp_path / "broken.onnx").exists()


def test_without_the_extra_the_answer_names_it(monkeypatch, exported, trained_decoder, tmp_path):
    from ula.errors import MissingExtraError

    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # what `import onnxruntime` meets where it is not installed
    with pytest.raises(MissingExtraError, match=r'pip install -e "\.\[onnx\]" \(onnxruntime is not installed\)'):
        OnnxDecoder.load(exported[0])
    monkeypatch.setitem(sys.modules, "onnx", None)
    with pytest.raises(MissingExtraError, match="onnx is not installed"):
        onnx_decoder.export(trained_decoder, tmp_path / "x.onnx")
    assert not (tmp_path / "x.onnx").exists()
