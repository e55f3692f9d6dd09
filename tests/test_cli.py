"""The ``ula`` command, run as a user runs it, with tiny budgets; and the presets it reads."""

from __future__ import annotations

import dataclasses
import importlib.metadata
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import assert_one_line_error

from ula import config as run_config
from ula import pipeline, provenance
from ula.data import Dataset
from ula.errors import ConfigError
from ula.evaluate import EvalConfig
from ula.latent import Decoder


# ----- the quick run -----
def test_quick_run_writes_results(quick_run):
    results = json.loads((quick_run / "results.json").read_text())
    assert results["env"] == "ula/Opening-v0" and results["preset"] == "quick"
    assert set(results["methods"]) == {"ours", "random"}
    for method in ("ours", "random"):
        m = results["methods"][method]
        assert m["n"] == 6 == len(m["final_error"]) == len(m["closest_error"])
        assert all(np.isfinite(m["final_error"])) and all(e >= 0.0 for e in m["final_error"])
        assert all(f >= c for f, c in zip(m["final_error"], m["closest_error"]))
        assert m["mean_final_error"] == pytest.approx(np.mean(m["final_error"]))
        assert sum(results["coverage"][method]["counts"]) == results["coverage"][method]["pairs"] == 400
    assert set(results["timings_s"]) >= {"pretrain", "total"} | {
        f"{stage}_{m}" for stage in ("rollout", "train", "eval") for m in ("ours", "random")}
    machine = results["machine"]  # what made it besides the settings: results differ between CPUs' kernels
    assert machine["packages"]["torch"] == importlib.metadata.version("torch") and machine["cores"] == os.cpu_count()
    assert machine["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability() and machine["cpu"]
    cpu = results["cpu_s"]  # whether the wall times are an idle machine's: others' CPU seconds during the run
    assert cpu["this_run"] > 0.5 * results["timings_s"]["pretrain"]  # pre-training keeps a core busy
    assert cpu["other_processes"] is None or cpu["other_processes"] >= 0.0


def test_quick_run_leaves_every_artifact(quick_run):
    for rel in ("config.json", "pretrain/policy.pt", "pretrain/checkpoint/progress.json",
                "datasets/ours.h5", "datasets/random.h5", "datasets/coverage_ours.json",
                "decoders/ours.pt", "decoders/random.pt", "ablation.log"):
        assert (quick_run / rel).exists(), rel
    cfg = json.loads((quick_run / "config.json").read_text())
    assert cfg["pretrain"]["total_steps"] == 600 and cfg["pretrain"]["env"] == "opening"
    decoder = Decoder.load(quick_run / "decoders" / "ours.pt", env_id="ula/Opening-v0")
    assert decoder.meta["dataset_source"]["policy"] == "sac-snapshots"


def test_second_run_resumes_every_stage(quick_run, tmp_path, cli):
    out = tmp_path / "run"
    shutil.copytree(quick_run, out)
    kept = ["pretrain/checkpoint/sac.pt", "pretrain/checkpoint/replay.npz", "datasets/ours.h5",
            "datasets/random.h5", "decoders/ours.pt", "decoders/random.pt"]
    before = {rel: (out / rel).read_bytes() for rel in kept}
    proc = cli("run", "opening", "--preset", "quick", "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    # Nothing was retrained or re-collected: pre-training resumed at its end, later stages found their files.
    for rel in kept:
        assert (out / rel).read_bytes() == before[rel], rel
    assert sorted(p.name for p in (out / "pretrain" / "snapshots").iterdir()) == sorted(
        p.name for p in (quick_run / "pretrain" / "snapshots").iterdir())
    results = json.loads((out / "results.json").read_text())
    first = json.loads((quick_run / "results.json").read_text())
    assert results["methods"]["ours"]["final_error"] == first["methods"]["ours"]["final_error"]


def test_a_rerun_with_other_settings_remakes_what_they_change(quick_run, tmp_path, cli):
    """`ula run --preset quick`, then the same directory with more rollout pairs: both datasets and both decoders
    are made again (never the old 400-pair ones evaluated under the new config), pre-training is kept."""
    out = tmp_path / "run"
    shutil.copytree(quick_run, out)
    kept = (out / "pretrain" / "checkpoint" / "sac.pt").read_bytes()
    old = {rel: (out / rel).read_bytes() for rel in ("decoders/ours.pt", "decoders/random.pt")}
    preset = tmp_path / "more_pairs.json"
    preset.write_text(json.dumps({"base": "quick", "rollout": {"n_pairs": 600}}))
    proc = cli("run", "opening", "--preset", str(preset), "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "is made again: rollout.n_pairs: 400 -> 600" in proc.stdout
    for method in ("ours", "random"):
        assert len(Dataset.load(out / "datasets" / f"{method}.h5").actions) == 600
        assert (out / "decoders" / f"{method}.pt").read_bytes() != old[f"decoders/{method}.pt"]
        made = json.loads((out / "decoders" / f"{method}.pt.made.json").read_text())
        assert made["inputs"] == {f"{method}.h5": provenance.digest(out / "datasets" / f"{method}.h5")}
    assert (out / "pretrain" / "checkpoint" / "sac.pt").read_bytes() == kept


def test_a_stage_output_without_its_record_is_made_again(tmp_path):
    config = run_config.load_preset("quick", "opening", 0)
    first = pipeline.rollout(config, tmp_path, "random")
    path = tmp_path / "datasets" / "random.h5"
    made_with = {"env": "opening", "method": "random", "rollout": run_config.to_dict(config.rollout)}
    assert provenance.staleness(path, made_with) == []
    stamp = json.loads(provenance.stamp_path(path).read_text())
    assert stamp["made_on"] == provenance.machine()
    stamp["made_on"]["cpu"] = "another CPU"  # the machine is recorded for reading, not a setting
    provenance.stamp_path(path).write_text(json.dumps(stamp))
    assert provenance.staleness(path, made_with) == []
    provenance.stamp_path(path).unlink()  # as after a crash between the dataset and its stamp, or an older ula
    path.write_bytes(b"")  # and a file that would not even load
    again = pipeline.rollout(config, tmp_path, "random")
    np.testing.assert_array_equal(again.actions, first.actions)
    decoder = pipeline.train(config, tmp_path, "random")
    stamp = provenance.stamp_path(decoder).read_text()
    assert pipeline.train(config, tmp_path, "random") == decoder and provenance.stamp_path(decoder).read_text() == stamp
    changed = dataclasses.replace(config, latent=dataclasses.replace(config.latent, epochs=6))
    before = decoder.read_bytes()
    pipeline.train(changed, tmp_path, "random")
    assert decoder.read_bytes() != before
    assert json.loads(provenance.stamp_path(decoder).read_text())["settings"]["latent"]["epochs"] == 6


@pytest.mark.slow  # ~45 s; in CI the full-disk test covers a stopped run resuming (and kill_resume.py, kill -9)
def test_ctrl_c_stops_the_run_and_its_ablation_and_a_rerun_resumes(tmp_path, cli):
    preset = tmp_path / "longer.json"
    preset.write_text(json.dumps({"base": "quick", "pretrain": {"total_steps": 2400}}))
    out = tmp_path / "run"
    # Ctrl-C raises KeyboardInterrupt, as in a terminal, even where this test runner was started in the
    # background and so inherited SIGINT ignored (Python then keeps it ignored).
    entry = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
             "from ula.cli import main; sys.exit(main())")
    args = [sys.executable, "-c", entry, "run", "opening", "--preset", str(preset), "--out", str(out)]
    proc = subprocess.Popen(args, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # its own process group, as a terminal's Ctrl-C reaches it
    deadline = time.time() + 120
    # Wait until pre-training has checkpointed and the ablation worker is up (it writes its log once started).
    checkpoint, log = out / "pretrain" / "checkpoint" / "progress.json", out / "ablation.log"
    while not (checkpoint.exists() and log.exists()) and time.time() < deadline:
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGINT)  # the whole group: main process and ablation worker
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert stderr.strip().splitlines()[-1].startswith("ula: interrupted")
    assert "Traceback" not in stderr and "Process" not in stderr, stderr
    assert not (out / "results.json").exists()
    resumed = cli("run", "opening", "--preset", str(preset), "--out", str(out), cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert json.loads((out / "pretrain" / "checkpoint" / "progress.json").read_text())["steps"] == 2400


def _group_gone(pgid: int, within: float) -> bool:
    deadline = time.time() + within
    while time.time() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.1)
    return False


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_the_ablation_worker_dies_with_its_run(tmp_path, sig):
    """SIGTERM or kill -9 to the ``ula run`` process alone: its worker stops too, so nothing is left writing
    into the run directory when it is taken up again; after SIGTERM the run's one line is the last on stderr, with
    no warning of a semaphore the stopped worker held (its progress bars once took a multiprocessing lock)."""
    preset = tmp_path / "longer.json"
    preset.write_text(json.dumps({"base": "quick", "pretrain": {"total_steps": 4800}}))
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "ula.cli", "run", "opening", "--preset", str(preset), "--out",
                             str(out)], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    log = out / "ablation.log"
    deadline = time.time() + 120
    while not (log.exists() and "coverage of" in log.read_text()) and time.time() < deadline:
        time.sleep(0.1)  # the worker is past its first progress bar
    time.sleep(1.0)
    os.kill(proc.pid, sig)  # the main process only
    _, stderr = proc.communicate(timeout=60)
    assert _group_gone(proc.pid, within=10), "a worker outlived its run"
    if sig == signal.SIGTERM:
        assert proc.returncode == 143 and stderr.strip().splitlines()[-1].startswith("ula: stopped (SIGTERM)")
        assert "Traceback" not in stderr and "leaked" not in stderr, stderr


def test_eval_subcommand(quick_run, tmp_path, cli):
    proc = cli("eval", "opening", "--decoder", str(quick_run / "decoders" / "ours.pt"), "--preset", "quick",
               "--eval.n-placements", "1", "--eval.placement-seed", "2000000", "--out", str(tmp_path), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads((tmp_path / "eval_ours_2000000.json").read_text())
    assert f"final error {result['mean_final_error'] * 100:.2f} cm +- " in proc.stdout  # the drawer's metres in cm
    assert result["n"] == 6
    assert result["eval"]["placement_seed"] == 2000000 and result["eval"]["n_placements"] == 1
    assert result["eval"]["human"]["grid"] == 5  # what was evaluated, and how: the flags are in the preset's name
    assert result["preset"] == "quick --eval.n-placements 1 --eval.placement-seed 2000000"


def test_selection_keeps_the_candidate_the_human_drives_best(quick_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(quick_run / "datasets", out / "datasets")
    cfg = run_config.override(run_config.load_preset("quick", "opening", 0),
                              {"select": {"candidates": 2, "n_placements": 1, "placement_seed": 7}})
    path = pipeline.train(cfg, out, "ours")
    record = json.loads((out / "decoders" / "selection_ours.json").read_text())
    assert record["seeds"] == [0, 1000]
    # Each score is the simulated human's mean final error on the selection placements, recomputed here.
    ecfg = EvalConfig(n_placements=1, placement_seed=7, human=cfg.eval.human)
    candidates = [out / "decoders" / "candidates" / f"ours_{i}.pt" for i in range(2)]
    scores = [pipeline.evaluate_decoder("opening", c, ecfg)["mean_final_error"] for c in candidates]
    assert record["mean_final_error"] == pytest.approx(scores)
    assert record["chosen"] == int(np.argmin(scores))
    assert path.read_bytes() == candidates[record["chosen"]].read_bytes()
    # Candidate 0 is the decoder that training without selection gives.
    weights = [torch.load(p, weights_only=True)["state_dict"] for p in (candidates[0], quick_run / "decoders" / "ours.pt")]
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])
    assert not all(torch.equal(weights[0][k], torch.load(candidates[1], weights_only=True)["state_dict"][k])
                   for k in weights[0])


def test_config_field_flags_set_any_field_and_the_output_names_them(tmp_path, cli):
    out = tmp_path / "run"
    proc = cli("rollout", "opening", "--preset", "quick", "--out", str(out), "--policy", "random",
               "--rollout.n-pairs", "250", "--rollout.seed=5", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert len(Dataset.load(out / "datasets" / "random.h5").actions) == 250
    made = json.loads((out / "datasets" / "random.h5.made.json").read_text())
    assert made["settings"]["rollout"]["n_pairs"] == 250 and made["settings"]["rollout"]["seed"] == 5
    help_ = cli("run", "opening", "--config-help", cwd=tmp_path)
    assert help_.returncode == 0 and "--pretrain.sac.n-steps INT" in help_.stdout
    assert "(default: 160000)" in help_.stdout  # the value in the chosen preset (default)


def test_train_force_retrains(quick_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(quick_run / "datasets", out / "datasets")
    cfg = run_config.load_preset("quick", "opening", 0)
    made = pipeline.train(cfg, out, "ours")
    inode = made.stat().st_ino
    assert pipeline.train(cfg, out, "ours").stat().st_ino == inode  # its record matches: kept
    forced = pipeline.train(cfg, out, "ours", force=True)
    assert forced.stat().st_ino != inode  # force: trained anew (and written anew, atomically)
    Decoder.load(forced, env_id="ula/Opening-v0")


def test_presets_resolve_env_and_seed():
    cfg = run_config.load_preset("quick", "opening", 7)
    assert cfg.pretrain.env == "opening"
    assert cfg.pretrain.seed == cfg.rollout.seed == cfg.latent.seed == 7
    default = run_config.load_preset("default", "opening", 0)
    assert default.pretrain.n_envs == 8 and default.pretrain.total_steps == 160_000
    assert default.eval.human.detour == 10
    serial = run_config.load_preset("serial", "opening", 0)
    assert serial.pretrain.n_envs == 1 and serial.pretrain.total_steps == 80_000
    assert dataclasses.replace(serial.pretrain, n_envs=8, total_steps=160_000, checkpoint_every=16_000) == \
        default.pretrain
    assert dataclasses.replace(serial, pretrain=default.pretrain) == default  # only pre-training differs
    assert run_config.load_preset("reproduce", "opening", 0).eval.human.detour == 0  # as its grid was run


def test_presets_take_the_reach_weight_of_the_environment_unless_the_file_sets_it(tmp_path):
    assert run_config.load_preset("default", "opening", 0).pretrain.reward.distance_weight == 1.0
    assert run_config.load_preset("default", "reaching", 0).pretrain.reward.distance_weight == 10.0
    assert run_config.load_preset("quick", "pouring", 0).pretrain.reward.distance_weight == 5.0
    assert run_config.load_preset("default", "pushing", 0).pretrain.reward.distance_weight == 10.0
    assert run_config.load_preset("default", "scooping", 0).pretrain.reward.distance_weight == 1.0
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"pretrain": {"reward": {"distance_weight": 2}}}))
    assert run_config.load_preset(str(path), "reaching", 0).pretrain.reward.distance_weight == 2.0


def test_reaching_pouring_and_pushing_sample_their_rollouts_in_every_preset_unless_the_file_says_otherwise(tmp_path):
    for preset in ("default", "reproduce", "quick"):
        for task in ("reaching", "pouring", "pushing"):
            assert run_config.load_preset(preset, task, 0).rollout.deterministic is False
    assert run_config.load_preset("default", "opening", 0).rollout.deterministic is True  # the preset's own
    assert run_config.load_preset("quick", "opening", 0).rollout.deterministic is False
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"rollout": {"deterministic": True}}))
    for task in ("reaching", "pouring", "pushing"):
        assert run_config.load_preset(str(path), task, 0).rollout.deterministic is True


def test_preset_file_overrides_and_coerces(tmp_path):
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"base": "quick", "pretrain": {"total_steps": 900, "sac": {"hidden": [8, 8],
                                "learning_rate": 1}}, "eval": {"human": {"grid": 7}}}))
    cfg = run_config.load_preset(str(path), "opening", 0)
    assert cfg.pretrain.total_steps == 900
    assert cfg.pretrain.sac.hidden == (8, 8)
    assert cfg.pretrain.sac.learning_rate == 1.0 and isinstance(cfg.pretrain.sac.learning_rate, float)
    assert cfg.eval.human.grid == 7
    assert cfg.rollout == run_config.load_preset("quick", "opening", 0).rollout  # untouched sections kept
    json.dumps(run_config.to_dict(cfg))


@pytest.mark.parametrize("changes", [{"pretrain": {"sac": {"hidden": [8, "x"]}}},
                                     {"pretrain": {"sac": {"target_entropy": "high"}}},
                                     {"latent": {"deadband": 2.0}},
                                     {"select": {"placement_seed": 1_000_000}}])
def test_override_rejects_bad_values(changes):
    with pytest.raises(ConfigError):
        run_config.override(run_config.load_preset("quick", "opening", 0), changes)


def test_override_accepts_none_for_optional_fields():
    cfg = run_config.override(run_config.load_preset("quick", "opening", 0),
                              {"pretrain": {"sac": {"target_entropy": None}}})
    assert cfg.pretrain.sac.target_entropy is None


def test_help_lists_the_subcommands(tmp_path, cli):
    proc = cli("--help", cwd=tmp_path)
    assert proc.returncode == 0
    for sub in ("run", "pretrain", "rollout", "train", "eval"):
        assert sub in proc.stdout


def test_console_script_is_installed(tmp_path):
    beside = Path(sys.executable).with_name("ula")  # the venv's script, even when the venv is not activated
    script = str(beside) if beside.exists() else shutil.which("ula")
    assert script, "the `ula` console script is not on PATH; reinstall with `pip install -e .`"
    proc = subprocess.run([script, "run", "juggling"], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          check=False)
    assert_one_line_error(proc, "unknown environment 'juggling'")


def _subparsers(parser):
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield sub
                yield from _subparsers(sub)


def test_every_commands_help_shows_each_options_default():
    import argparse

    from ula.cli import _parser

    missing = []
    for sub in _subparsers(_parser()):
        formatter = sub._get_formatter()
        for action in sub._actions:
            default = action.default
            if (not action.option_strings or default is None or default is False or default is argparse.SUPPRESS
                    or default == [] or isinstance(action, argparse._HelpAction)):
                continue
            if "default" not in (formatter._get_help_string(action) or "").lower():
                missing.append(f"{sub.prog} {action.option_strings[0]}")
    assert missing == []
