"""Every class of bad input in docs/errors.md: one ``ula: error:`` line, exit status 2, no traceback, no work lost.

The ``ula`` command runs in this process (``ula.cli.main``), which is what the console script calls; the
classes whose answer depends on a fresh interpreter (Ctrl-C, a file-size limit) run it as a user's shell does.
Row ids are the ids of docs/errors.md.
"""

from __future__ import annotations

import json
import resource
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from helpers import assert_one_line_error

from ula.cli import main
from ula.latent import Decoder


def ula(capsys, *argv: str) -> str:
    """Run ``ula ARGV``; assert the one-line error and exit status 2; return the line."""
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return assert_one_line_error(subprocess.CompletedProcess(argv, code, captured.out, captured.err))


DOOR = Path(__file__).resolve().parents[1] / "examples" / "scenes" / "door"


# ----- the command line -----
@pytest.mark.parametrize("row, argv, fragment", [
    ("unknown-command", ["juggle"], "invalid choice: 'juggle'"),
    ("unknown-option", ["run", "opening", "--bogus"], "unrecognized arguments: --bogus"),
    ("missing-argument", ["eval", "opening"], "the following arguments are required: --decoder"),
    ("not-an-integer", ["run", "opening", "--seed", "x"], "argument --seed: expected an integer, got 'x'"),
    ("seed-out-of-range", ["run", "opening", "--seed", "-1"], "argument --seed: must be in [0, 2147483647]"),
    ("seed-out-of-range", ["eval", "opening", "--decoder", "d.pt", "--eval.placement-seed", "-5"],
     "EvalConfig.placement_seed: input should be greater than or equal to 0, got -5"),
    ("count-out-of-range", ["eval", "opening", "--decoder", "d.pt", "--eval.n-placements", "0"],
     "EvalConfig.n_placements: input should be greater than or equal to 1, got 0"),
    ("count-out-of-range", ["eval", "opening", "--decoder", "d.pt", "--eval.n-placements", "1" + "0" * 23],
     "EvalConfig.n_placements: input should be less than or equal to 10000"),
    ("count-out-of-range", ["reproduce", "--jobs", "0"], "--jobs: must be in [1, 1000000], got 0"),
    ("count-out-of-range", ["demos", "opening", "--kind", "teleop", "--pairs", "0"], "--pairs: must be in [1, 1000000]"),
    ("rate-out-of-range", ["teleop", "opening", "--rate", "1e300"], "--rate: must be <= 100"),
    ("not-finite", ["demos", "opening", "--kind", "teleop", "--sigma", "nan"], "--sigma: must be finite"),
    ("not-finite", ["teleop", "opening", "--rate", "inf"], "--rate: must be finite"),
    ("number-out-of-range", ["teleop", "opening", "--deadband", "1.5"], "--deadband: must be < 1"),
    ("number-out-of-range", ["teleop", "opening", "--max-joint-speed", "0"], "--max-joint-speed: must be > 0"),
    ("number-out-of-range", ["teleop", "opening", "--port", "70000"], "--port: must be in [0, 65535]"),
    ("invalid-choice", ["demos", "opening", "--kind", "puppet"], "argument --kind: invalid choice"),
    ("reset-option", ["teleop", "opening", "--mode", "end-effector", "--reset", "opening"], "--reset takes KEY=NUMBER"),
    ("reset-option", ["teleop", "opening", "--mode", "end-effector", "--reset", "opening=nan"], "a finite number"),
    ("reset-option", ["teleop", "opening", "--mode", "end-effector", "--reset", "bogus=1"],
     "--reset bogus: not a reset option of opening; its options: gripper_open, opening"),
    ("decoder-with-end-effector", ["teleop", "opening", "--mode", "end-effector", "--decoder", "d.pt"],
     "--decoder is for latent mode"),
    ("config-flag-unknown", ["rollout", "opening", "--rollout.n-pairz", "3"], "Unrecognized options: --rollout.n-pairz"),
    ("config-flag-wrong-type", ["rollout", "opening", "--rollout.n-pairs", "abc"],
     "Error parsing --rollout.n-pairs: invalid literal for int()"),
    ("config-flag-out-of-range", ["rollout", "opening", "--rollout.n-pairs", "-3"],
     "n_pairs: input should be greater than or equal to 1, got -3"),
    ("config-flag-env", ["rollout", "opening", "--pretrain.env", "pouring"], "the environment is the ENV argument"),
    ("latent-mode-without-decoder", ["teleop", str(DOOR), "--viewer", "none"], "none ships for ula/Scene-"),
])
def test_command_line(capsys, tmp_path, monkeypatch, row, argv, fragment):
    monkeypatch.chdir(tmp_path)
    assert fragment in ula(capsys, *argv)


@pytest.mark.parametrize("row, argv, fragment", [
    ("unknown-environment", ["run", "juggling"], "unknown environment 'juggling'"),
    ("unknown-environment", ["reproduce", "--envs", "juggling"], "juggling"),
    ("unknown-method", ["reproduce", "--methods", "telepathy"], "telepathy"),
    ("reproduce-nothing", ["reproduce", "--envs", ","], "needs at least one environment and one method"),
    ("reproduce-nothing", ["reproduce", "--methods", " , "], "needs at least one environment and one method"),
])
def test_unknown_names_are_refused_before_any_work(capsys, tmp_path, row, argv, fragment):
    out = tmp_path / "out"
    assert fragment in ula(capsys, *argv, "--out", out)
    assert not out.exists() or not any(out.iterdir())


# ----- presets -----
@pytest.mark.parametrize("row, text, fragment", [
    ("preset-not-json", "{not json", "is not valid JSON"),
    ("preset-not-an-object", "[1, 2]", "must hold a JSON object"),
    ("preset-unknown-base", '{"base": "fastest"}', "'base' must be one of default, serial, quick, reproduce"),
    ("preset-unknown-base", '{"base": ["quick"]}', "'base' must be one of default, serial, quick, reproduce"),
    ("preset-unknown-base", '{"base": {"a": 1}}', "'base' must be one of default, serial, quick, reproduce"),
    ("preset-too-deep", "[" * 100_000 + "]" * 100_000, "nested too deeply"),
    ("preset-argument-field", '{"pretrain": {"seed": 3}}', "pretrain.seed is set by the command's --seed"),
    ("preset-argument-field", '{"rollout": {"seed": 3}}', "rollout.seed is set by the command's --seed"),
    ("preset-argument-field", '{"pretrain": {"env": "pouring"}}', "pretrain.env is set by the command's ENV argument"),
    ("preset-unknown-field", '{"pretrain": {"sac": {"hiden": [8]}}}', ("unknown config field 'pretrain.sac.hiden'; "
                                                                       "known: batch_size")),
    ("preset-wrong-type", '{"pretrain": {"total_steps": "900"}}', ("pretrain.total_steps: input should be a valid "
                                                                   "integer, got '900'")),
    ("preset-wrong-type", '{"pretrain": {"total_steps": 1.5}}', "pretrain.total_steps: input should be a valid integer"),
    ("preset-wrong-type", '{"eval": {"n_placements": true}}', "eval.n_placements: input should be a valid integer"),
    ("preset-wrong-type", '{"pretrain": {"sac": {"hidden": [8, "x"]}}}', "pretrain.sac.hidden.1"),
    ("preset-section-not-an-object", '{"pretrain": 3}', "pretrain: input should be an object"),
    ("preset-out-of-range", '{"pretrain": {"sac": {"hidden": [-4]}}}', ("pretrain.sac.hidden.0: input should be "
                                                                        "greater than or equal to 1, got -4")),
    ("preset-out-of-range", '{"latent": {"hidden": [0]}}', "latent.hidden.0: input should be greater than or equal"),
    ("preset-out-of-range", '{"latent": {"deadband": 2.0}}', "latent.deadband: input should be less than 1"),
    ("preset-out-of-range", '{"pretrain": {"reward": {"mode": "median"}}}', ("pretrain.reward.mode: input should "
                                                                             "be 'kth' or 'mean'")),
    ("preset-not-finite", '{"pretrain": {"sac": {"learning_rate": NaN}}}', ("pretrain.sac.learning_rate: input "
                                                                            "should be a finite number")),
    ("preset-not-finite", '{"eval": {"human": {"robot_weight": Infinity}}}', "eval.human.robot_weight"),
    ("preset-unknown-field", '{"training": {}}', "unknown config field 'training'; known: eval, latent"),
    ("preset-wrong-type", '{"latent": {"hidden": ["a"]}}', "latent.hidden.0: input should be a valid integer"),
    ("preset-out-of-range", '{"pretrain": {"reward": {"log_eps": 0}}}', ("pretrain.reward.log_eps: input should be "
                                                                         "greater than 0")),
    ("preset-inconsistent", '{"pretrain": {"checkpoint_every": 1001}}', "must be a multiple of pretrain.n_envs"),
    ("preset-inconsistent", '{"eval": {"human": {"grid": 4}}}', "human.grid must be odd"),
])
def test_preset_files(capsys, tmp_path, row, text, fragment):
    preset = tmp_path / "p.json"
    preset.write_text(text)
    line = ula(capsys, "run", "opening", "--preset", preset, "--out", tmp_path / "out")
    assert fragment in line
    assert not (tmp_path / "out" / "pretrain").exists()  # refused before any work


def test_preset_not_utf8(capsys, tmp_path):
    preset = tmp_path / "p.json"
    preset.write_bytes(b'{"base": "quick\xff"}')
    assert "is not UTF-8 text" in ula(capsys, "run", "opening", "--preset", preset, "--out", tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_unknown_preset_name(capsys, tmp_path):
    assert "unknown preset 'fastest'; use one of default" in ula(capsys, "run", "opening", "--preset", "fastest",
                                                                 "--out", tmp_path)


@pytest.mark.parametrize("row, preset, fragment", [
    ("preset-unknown-field", {"pretrain": {"bogus": 1}}, "pretrain.bogus"),
    ("preset-wrong-type", {"pretrain": {"total_steps": "many"}}, "pretrain.total_steps"),
    ("preset-out-of-range", {"pretrain": {"total_steps": -5}}, "pretrain.total_steps"),
])
def test_preset_files_through_the_console_script(tmp_path, cli, row, preset, fragment):
    """The same answers from a fresh interpreter, as a user's shell runs ``ula``."""
    path = tmp_path / "preset.json"
    path.write_text(json.dumps(preset))
    proc = cli("run", "opening", "--preset", str(path), "--out", str(tmp_path / "x"), cwd=tmp_path)
    assert_one_line_error(proc, fragment)
    assert not (tmp_path / "x").exists()  # refused before any work


# ----- the output directory -----
def test_out_is_a_file(capsys, tmp_path):
    (tmp_path / "f").write_text("finished work")
    assert "--out" in ula(capsys, "run", "opening", "--preset", "quick", "--out", tmp_path / "f")
    assert (tmp_path / "f").read_text() == "finished work"


def test_out_cannot_be_created(capsys, tmp_path):
    (tmp_path / "f").write_text("")
    assert "cannot be created" in ula(capsys, "run", "opening", "--preset", "quick", "--out", tmp_path / "f" / "run")


def test_a_full_disk_is_one_line_and_the_rerun_resumes(tmp_path, cli):
    """Files may not grow past 64 kB (as on a full disk): the run stops with one line; the finished files are
    whole, and the same command then finishes from them."""
    out = tmp_path / "run"

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (64_000, 64_000))

    proc = subprocess.run([sys.executable, "-m", "ula.cli", "pretrain", "opening", "--preset", "quick", "--out",
                           str(out)], cwd=tmp_path, capture_output=True, text=True, timeout=300, preexec_fn=limit,
                          check=False)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert lines[-1].startswith("ula: error: ") and "File too large" in lines[-1], lines[-1]
    assert not list(out.rglob("*.tmp*"))  # no half-written file left behind
    proc = cli("pretrain", "opening", "--preset", "quick", "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (out / "pretrain" / "policy.pt").exists()


# ----- files the tools read (the console script's answers first) -----
def test_unknown_env_through_the_console_script(tmp_path, cli):
    proc = cli("run", "juggling", "--preset", "quick", "--out", str(tmp_path / "x"), cwd=tmp_path)
    assert_one_line_error(proc, "unknown environment 'juggling'", "opening")
    assert not (tmp_path / "x").exists()  # refused before any work


@pytest.mark.parametrize("kind", ["missing", "garbage", "truncated"])
def test_decoder_files_through_the_console_script(decoder_file, tmp_path, cli, kind):
    path = tmp_path / "bad.pt"
    raw = decoder_file.read_bytes()
    if kind != "missing":
        path.write_bytes(b"garbage" * 100 if kind == "garbage" else raw[: len(raw) // 2])
    proc = cli("eval", "opening", "--decoder", str(path), "--preset", "quick", "--out", str(tmp_path), cwd=tmp_path)
    assert_one_line_error(proc, "does not exist" if kind == "missing" else "corrupt")


def test_decoder_for_another_env(decoder_file, tmp_path, cli):
    decoder = Decoder.load(decoder_file)
    decoder.meta["env_id"] = "ula/Pushing-v0"
    path = decoder.save(tmp_path / "pushing.pt")
    proc = cli("eval", "opening", "--decoder", str(path), "--preset", "quick", "--out", str(tmp_path), cwd=tmp_path)
    assert_one_line_error(proc, "ula/Pushing-v0")


def test_missing_dataset_through_the_console_script(tmp_path, cli):
    proc = cli("train", "opening", "--preset", "quick", "--out", str(tmp_path / "empty"), cwd=tmp_path)
    assert_one_line_error(proc, "does not exist")


@pytest.mark.parametrize("name", ["sac.pt", "replay.npz", "envs.pt", "progress.json"])
def test_corrupt_checkpoint(pretrain_dir, tiny_preset, tmp_path, cli, name):
    out = tmp_path / "run"
    shutil.copytree(pretrain_dir, out / "pretrain")
    (out / "pretrain" / "checkpoint" / name).write_bytes(b"\x80\x04junk")
    proc = cli("pretrain", "opening", "--preset", str(tiny_preset), "--out", str(out), cwd=tmp_path)
    assert_one_line_error(proc, "checkpoint", "corrupt")


def test_run_with_corrupt_checkpoint_stops_the_ablation_too(pretrain_dir, tiny_preset, tmp_path, cli):
    out = tmp_path / "run"
    shutil.copytree(pretrain_dir, out / "pretrain")
    (out / "pretrain" / "checkpoint" / "sac.pt").write_bytes(b"junk")
    proc = cli("run", "opening", "--preset", str(tiny_preset), "--out", str(out), cwd=tmp_path,
               timeout=120)
    assert_one_line_error(proc, "checkpoint", "corrupt")
    assert not (out / "results.json").exists()


def _decoder_blob(decoder_file):
    return torch.load(decoder_file, weights_only=True)


@pytest.mark.parametrize("row, spoil, fragment", [
    ("decoder-missing", None, "does not exist; train one with `ula train`"),
    ("decoder-corrupt", lambda p, blob: p.write_bytes(p.read_bytes()[:200]), "is corrupt"),
    ("decoder-not-finite", lambda p, blob: (next(iter(blob["state_dict"].values())).fill_(float("nan")),
                                            torch.save(blob, p)), "holds NaN or inf"),
    ("decoder-not-finite", lambda p, blob: (blob["meta"].__setitem__("a_std", [float("inf")] * 7),
                                            torch.save(blob, p)), "holds NaN or inf"),
    ("decoder-newer-format", lambda p, blob: (blob["meta"].__setitem__("format_version", 99), torch.save(blob, p)),
     "format version 99"),
    ("decoder-other-file", lambda p, blob: torch.save({"meta": {"format": "x"}, "state_dict": {}}, p),
     "is not a ula decoder"),
])
def test_decoder_files(capsys, tmp_path, decoder_file, row, spoil, fragment):
    path = tmp_path / "d.pt"
    if spoil is not None:
        path.write_bytes(decoder_file.read_bytes())
        spoil(path, _decoder_blob(decoder_file))
    assert fragment in ula(capsys, "eval", "opening", "--decoder", path, "--out", tmp_path, "--preset", "quick")


@pytest.mark.parametrize("row, spoil, fragment", [
    ("dataset-missing", None, "does not exist; run `ula rollout` first"),
    ("dataset-corrupt", lambda p: p.write_bytes(p.read_bytes()[:1000]), "is corrupt or unreadable"),
    ("dataset-not-finite", lambda p: _edit_h5(p, "actions", lambda a: np.where(np.arange(a.size).reshape(a.shape)
                                                                               == 5, np.nan, a)), "holds NaN or inf"),
    ("dataset-wrong-shape", lambda p: _edit_h5(p, "observations", lambda a: a[:, :-1]), "has shape"),
    ("dataset-newer-format", lambda p: _set_attr(p, "format_version", 99), "format version 99"),
    ("dataset-layout", lambda p: _set_attr(p, "state_layout", json.dumps({"names": 5})), "corrupt or unreadable"),
    ("dataset-layout", lambda p: _set_attr(p, "state_layout", json.dumps(
        {"names": ["a"], "object_slice": ["x", 1], "entropy_slice": [0, 1], "error_slice": [0, 1]})), "object_slice"),
    ("dataset-empty", lambda p: [_edit_h5(p, n, lambda a: a[:0]) for n in
                                 ("observations", "actions", "next_observations", "episode")],
     "holds no pairs"),
    ("dataset-not-numbers", lambda p: _edit_h5(p, "actions", lambda a: a.astype("S8")), "not real numbers"),
    ("dataset-out-of-range", lambda p: _edit_h5(p, "observations", lambda a: np.where(
        np.arange(a.size).reshape(a.shape) == 3, 1e300, a)), "beyond any task's state"),
    ("dataset-other-env", lambda p: _set_attr(p, "env_id", "ula/Pouring-v0"), ("is for 'ula/Pouring-v0', not "
                                                                              "'ula/Opening-v0'")),
])
def test_dataset_files(capsys, tmp_path, synthetic_dataset, row, spoil, fragment):
    path = tmp_path / "run" / "datasets" / "ours.h5"
    if spoil is not None:
        synthetic_dataset.save(path)
        spoil(path)
    line = ula(capsys, "train", "opening", "--out", tmp_path / "run", "--preset", "quick")
    assert fragment in line
    assert not (tmp_path / "run" / "decoders" / "ours.pt").exists()


def _edit_h5(path, name, change) -> None:
    with h5py.File(path, "a") as f:
        data = change(f[name][:])
        del f[name]
        f.create_dataset(name, data=data)


def _set_attr(path, name, value) -> None:
    with h5py.File(path, "a") as f:
        f.attrs[name] = value


def _copy_and_config(tmp_path, pretrain_dir):
    """A copy of the tiny pre-training run, and the config it was made with."""
    import shutil

    from ula.pretrain import PretrainConfig

    out = tmp_path / "pretrain"
    shutil.copytree(pretrain_dir, out)
    return out, PretrainConfig(**json.loads((out / "checkpoint" / "progress.json").read_text())["config"])


def test_checkpoint_other_settings(tmp_path, pretrain_dir):
    """Resuming with other SAC or reward settings would give a run that no config describes; a longer budget
    continues the same run."""
    import dataclasses

    from ula.errors import ArtifactError
    from ula.pretrain import Pretrainer, SACConfig

    out, config = _copy_and_config(tmp_path, pretrain_dir)
    changed = dataclasses.replace(config, reward=dataclasses.replace(config.reward, k=7), sac=SACConfig())
    with pytest.raises(ArtifactError, match=r"other settings \(reward.k: 5 -> 7, sac.hidden: \[16, 16\] -> "):
        Pretrainer(changed, out).run()
    Pretrainer(dataclasses.replace(config, total_steps=config.total_steps + 100), out).run()
    assert json.loads((out / "checkpoint" / "progress.json").read_text())["steps"] == config.total_steps + 100


def test_checkpoint_other_env(tmp_path, pretrain_dir):
    import dataclasses

    from ula.errors import ArtifactError
    from ula.pretrain import Pretrainer

    out, config = _copy_and_config(tmp_path, pretrain_dir)
    with pytest.raises(ArtifactError, match="is for env 'opening', not 'pouring'; use another --out"):
        Pretrainer(dataclasses.replace(config, env="pouring"), out).run()


def test_session_logs(capsys, tmp_path):
    (tmp_path / "empty.jsonl").write_text("")
    (tmp_path / "other.jsonl").write_text('{"type": "something else"}\n')
    assert "does not exist" in ula(capsys, "study", "metrics", tmp_path / "missing.jsonl")
    assert "is empty" in ula(capsys, "study", "metrics", tmp_path / "empty.jsonl")
    assert "other.jsonl" in ula(capsys, "study", "metrics", tmp_path / "other.jsonl")


# ----- the machine -----
def test_no_gamepad(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    assert "not available" in ula(capsys, "teleop", "opening", "--mode", "end-effector", "--viewer", "none",
                                  "--device", "gamepad", "--gamepad-index", "7", "--no-log")


def test_no_display_for_the_native_viewer(monkeypatch, opening_env):
    """(The command checks the gamepad first; with one plugged in, this is what a headless machine answers.)"""
    from ula.errors import ViewerError
    from ula.teleop.session import make_viewer

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    base = opening_env.unwrapped
    with pytest.raises(ViewerError, match="needs a desktop display; use --viewer web"):
        make_viewer("native").open(base.model, base.data)
