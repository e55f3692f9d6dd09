"""Outputs stand only for the settings and bytes that made them, and a refused or concurrent run changes nothing:
stamps that hash their output, decoders refused at save, a lock on the run folder, defaults a new user can trust."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import assert_one_line_error

from ula import config as run_config
from ula import pipeline, provenance
from ula.cli import _eval_name
from ula.errors import ArtifactError, ConfigError
from ula.files import run_lock


def test_a_damaged_output_with_its_stamp_is_made_again(tmp_path):
    config = run_config.load_preset("quick", "opening", 0)
    first = pipeline.rollout(config, tmp_path, "random")
    path = tmp_path / "datasets" / "random.h5"
    made_with = {"env": "opening", "method": "random", "rollout": run_config.to_dict(config.rollout)}
    assert provenance.staleness(path, made_with) == []
    assert json.loads(provenance.stamp_path(path).read_text())["output"] == provenance.digest(path)
    raw = bytearray(path.read_bytes())
    raw[-100] ^= 0xFF  # one flipped byte, the stamp intact
    path.write_bytes(bytes(raw))
    assert provenance.staleness(path, made_with) == [("its bytes are not the ones its record holds (damaged or "
                                                     "changed since)")]
    again = pipeline.rollout(config, tmp_path, "random")
    np.testing.assert_array_equal(again.actions, first.actions)
    assert provenance.staleness(path, made_with) == []


def test_a_stamp_of_an_older_ula_without_a_hash_is_not_trusted(tmp_path):
    config = run_config.load_preset("quick", "opening", 0)
    pipeline.rollout(config, tmp_path, "random")
    path = tmp_path / "datasets" / "random.h5"
    stamp = json.loads(provenance.stamp_path(path).read_text())
    del stamp["output"]
    provenance.stamp_path(path).write_text(json.dumps(stamp))
    made_with = {"env": "opening", "method": "random", "rollout": run_config.to_dict(config.rollout)}
    assert provenance.staleness(path, made_with) == ["its record (from an older ula) holds no hash of it"]


def test_an_output_made_under_other_physics_is_made_again(tmp_path, monkeypatch):
    """A stamp records the scenes' MuJoCo files (servos, contacts, objects): after they change, an output whose
    settings and bytes still match is made again rather than standing for the new simulation."""
    config = run_config.load_preset("quick", "opening", 0)
    pipeline.rollout(config, tmp_path, "random")
    path = tmp_path / "datasets" / "random.h5"
    made_with = {"env": "opening", "method": "random", "rollout": run_config.to_dict(config.rollout)}
    assert provenance.staleness(path, made_with) == []
    scenes = tmp_path / "scenes"
    shutil.copytree(provenance.SCENES, scenes)
    panda = scenes / "panda.xml"
    panda.write_text(panda.read_text().replace('kp="4500" kv="450"', 'kp="4000" kv="400"', 1))
    monkeypatch.setattr(provenance, "SCENES", scenes)
    provenance.simulation.cache_clear()
    try:
        assert provenance.staleness(path, made_with) == [
            "made under another simulation (the scenes' MuJoCo files changed since, or its record predates them)"]
    finally:
        provenance.simulation.cache_clear()


def test_a_decoder_with_nan_weights_is_not_saved(trained_decoder, tmp_path):
    with torch.no_grad():
        weights = dict(trained_decoder.net.named_parameters())
        name = next(iter(weights))
        kept = weights[name].clone()
        weights[name][0, 0] = float("nan")
    try:
        with pytest.raises(ArtifactError, match="not saved: its weights or normalisation hold NaN or inf"):
            trained_decoder.save(tmp_path / "d.pt")
    finally:
        with torch.no_grad():
            weights[name].copy_(kept)
    assert not (tmp_path / "d.pt").exists()


def test_a_second_ula_in_the_same_folder_is_refused(tmp_path, cli):
    with run_lock(tmp_path):  # as a running `ula run` holds it
        proc = cli("rollout", "opening", "--preset", "quick", "--policy", "random", "--out", str(tmp_path),
                   cwd=tmp_path)
    assert_one_line_error(proc, f"{tmp_path} is in use by another ula process")
    assert not (tmp_path / "datasets").exists()
    proc = cli("rollout", "opening", "--preset", "quick", "--policy", "random", "--rollout.n-pairs", "50",
               "--out", str(tmp_path), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]  # free once the holder is gone


def test_a_lock_dies_with_its_process(tmp_path):
    holder = subprocess.Popen([sys.executable, "-c", ("import sys, time; from ula.files import run_lock\n"
                               f"with run_lock({str(tmp_path)!r}):\n print('held', flush=True); time.sleep(60)")],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(ConfigError, match="in use by another ula process"), run_lock(tmp_path):
            pass
    finally:
        holder.kill()
        holder.wait()
    with run_lock(tmp_path):  # killed: the lock file stays, the lock does not
        pass


def test_a_run_refused_for_another_tasks_checkpoint_writes_nothing(pretrain_dir, tmp_path, cli):
    out = tmp_path / "run"
    shutil.copytree(pretrain_dir, out / "pretrain")  # Opening's
    (out / "config.json").write_text("the config of the run that made the checkpoint")
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    proc = cli("run", "pouring", "--preset", "quick", "--out", str(out), cwd=tmp_path)
    assert_one_line_error(proc, "is for env 'opening', not 'pouring'")
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != ".ula.lock"} == before


@pytest.mark.parametrize("env, folder", [("pouring", "pouring"), ("examples/scenes/door", "door")])
def test_out_defaults_to_runs_of_the_task(tmp_path, cli, env, folder):
    scene = Path(__file__).resolve().parents[1] / env if "/" in env else env
    proc = cli("rollout", str(scene), "--preset", "quick", "--policy", "random", "--rollout.n-pairs", "20",
               cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "runs" / folder / "datasets" / "random.h5").exists()


def test_export_never_writes_into_the_installed_package(tmp_path, cli):
    from ula.decoders import bundled

    shipped = bundled("ula/Opening-v0")
    before = sorted(p.name for p in shipped.parent.iterdir())
    proc = cli("export", str(shipped), cwd=tmp_path)
    assert_one_line_error(proc, "is inside the installed ula package; name the export's folder with --out")
    assert sorted(p.name for p in shipped.parent.iterdir()) == before


def test_a_long_decoder_name_gives_a_writable_result_name(tmp_path):
    name = _eval_name(Path("d" * 245 + ".pt"), 3)
    assert len(name) < 120 and name.startswith("eval_ddd") and name.endswith("_3.json")
    assert name != _eval_name(Path("d" * 244 + "e.pt"), 3)  # the hash keeps long names apart
    assert _eval_name(Path("ours.pt"), 3) == "eval_ours_3.json"
    (tmp_path / f".{name}.{os.getpid()}.tmp").write_text("{}")  # the temporary name atomic_path writes first


def test_a_path_of_non_utf8_bytes_is_one_line_under_a_strict_output_encoding(tmp_path):
    (tmp_path / "f").write_text("")
    bad = os.fsencode(tmp_path) + b"/f/r\xff"  # under a file: cannot be created, and the error line names it
    proc = subprocess.run([sys.executable, "-m", "ula.cli", "rollout", "opening", "--preset", "quick", "--out", bad],
                          capture_output=True, env={**os.environ, "PYTHONIOENCODING": "ascii:strict"}, check=False)
    assert proc.returncode == 2 and b"Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert proc.stderr.startswith(b"ula: error: ") and proc.stderr.count(b"\n") == 1, proc.stderr
    assert b"cannot be created" in proc.stderr


def test_the_quick_preset_says_it_is_a_smoke_test(quick_run):
    results = json.loads((quick_run / "results.json").read_text())
    assert "is a smoke test" in results["note"] and "nothing was learned" in results["note"]


def test_a_results_json_of_the_default_preset_carries_no_smoke_test_note():
    committed = Path(__file__).resolve().parents[1] / "docs" / "results" / "default" / "opening_s0" / "results.json"
    assert "note" not in json.loads(committed.read_text())


@pytest.mark.parametrize("env_name", ["opening", "pushing"])
def test_reset_brings_back_the_initial_state(env_name):
    """The R key (and the pad's reset button) returns to the state the session started in, placement included."""
    from ula import envs
    from ula.teleop.backend import SimBackend

    backend = SimBackend(envs.make(env_name).unwrapped, seed=4)
    start = backend.state().obs
    for _ in range(30):
        backend.send(np.full(7, 0.5))
        backend.advance(0.1)
    assert not np.array_equal(backend.state().obs, start)
    backend.reset()
    np.testing.assert_array_equal(backend.state().obs, start)
    backend.reset()
    np.testing.assert_array_equal(backend.state().obs, start)


def test_results_say_what_a_person_holding_the_stick_gets(quick_run):
    results = json.loads((quick_run / "results.json").read_text())
    for method in ("ours", "random"):
        held = results["usability"][method]
        assert held["n_resets"] >= 2 and 0.0 <= held["consistent"] <= 1.0 and 0.0 <= held["scaling"] <= 1.0
        assert "records" not in held
    assert "usability_ours" in results["timings_s"]
    for method in ("ours", "random"):
        person = results["person"][method]
        assert person["human"] == "person" and person["n"] == results["methods"][method]["n"]
        assert person["mean_searches"] == 0.0  # no look-ahead
