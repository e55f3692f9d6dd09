"""``ula reproduce``: claim statistics on hand-made numbers, the task cache, and quick-preset smoke runs."""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from ula import latent
from ula.cli import main as cli_main
from ula.data import Dataset
from ula.errors import ConfigError
from ula.experiments import cells, preset, report, reproduce, stats
from ula.experiments.runner import BLOCKED, CACHED, DONE, FAILED, TaskGraph
from ula.files import write_json_atomic

# ----- statistics -------------------------------------------------------------------------------------------


def test_holm_by_hand():
    # m = 3 tested: sorted 0.01, 0.03, 0.04 -> 3 * 0.01 = 0.03, 2 * 0.03 = 0.06, max(0.06, 1 * 0.04) = 0.06
    adj = stats.holm([0.01, 0.04, 0.03, None])
    assert adj[:3] == pytest.approx([0.03, 0.06, 0.06]) and adj[3] is None
    # sorted 0.001, 0.02, 0.5 -> 0.003, 0.04, 0.5
    assert stats.holm([0.02, 0.001, 0.5]) == pytest.approx([0.04, 0.003, 0.5])
    # capped at 1 and monotone: 2 * 0.6 = 1.2 -> 1, then max(1, 0.7) = 1
    assert stats.holm([0.6, 0.7]) == pytest.approx([1.0, 1.0])
    assert stats.holm([]) == []


def test_one_sided_mann_whitney_exact_values():
    # Five values all below five others: exact P(U = 0) = 1 / C(10, 5) = 1 / 252.
    p_less, p_greater = stats.one_sided_p([0, 1, 2, 3, 4], [10, 11, 12, 13, 14])
    assert p_less == pytest.approx(1 / 252)
    assert p_greater == pytest.approx(1.0)
    assert stats.one_sided_p([1.0, 1.0], [1.0, 1.0, 1.0]) == (1.0, 1.0)  # all tied: no evidence


def test_one_sided_wilcoxon_paired():
    # Six matched pairs, every difference negative with distinct sizes: exact P = 1 / 2^6.
    a = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    b = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    p_less, p_greater = stats.one_sided_p(a, b, "wilcoxon")
    assert p_less == pytest.approx(1 / 64)
    assert p_greater == pytest.approx(1.0)
    assert stats.one_sided_p(b, b, "wilcoxon") == (1.0, 1.0)
    with pytest.raises(ConfigError):
        stats.one_sided_p(a, b[:3], "wilcoxon")
    with pytest.raises(ConfigError):
        stats.one_sided_p(a, b, "t-test")


def _sample(values, seed=0):
    return {(seed, i): float(v) for i, v in enumerate(values)}


def test_verdicts_holds_fails_inconclusive_and_holm():
    low, high = [0, 1, 2, 3, 4], [10, 11, 12, 13, 14]
    samples = {
        ("opening", "ours"): _sample(low),
        ("opening", "kinesthetic"): _sample(high),  # C1 holds: p = 1/252, Holm x3 (3 tested rows) = 0.0119
        ("opening", "teleop_0"): _sample(high),  # C2 (teleop_0 < ours) reversed: does not hold
        ("opening", "teleop_0.01"): _sample([0.5, 1.5, 2.5, 3.5, 4.5]),  # interleaved: inconclusive
    }
    comps = [stats.Comparison("C1", "opening", "ours", "kinesthetic"),
             stats.Comparison("C2", "opening", "teleop_0", "ours"),
             stats.Comparison("C3", "opening", "ours", "teleop_0.01"),
             stats.Comparison("C3", "opening", "ours", "teleop_0.1")]  # no data: inconclusive, not in the family
    rows = stats.judge_rows(comps, samples)
    c1, c2, c3a, c3b = rows
    assert c1.p_less == pytest.approx(1 / 252) and c1.p_less_adj == pytest.approx(3 / 252)
    assert c1.verdict == stats.HOLDS
    assert c2.p_greater == pytest.approx(1 / 252) and c2.p_greater_adj == pytest.approx(3 / 252)
    assert c2.verdict == stats.FAILS
    assert c3a.verdict == stats.INCONCLUSIVE and c3a.p_less_adj > 0.05
    assert c3b.verdict == stats.INCONCLUSIVE and c3b.p_less is None and "no data" in c3b.note
    assert c1.mean_better == pytest.approx(2.0) and c1.mean_worse == pytest.approx(12.0) and c1.n_better == 5
    # With m = 3, a smallest raw p of 0.0198 is corrected to 0.0594: it passes alone, not after Holm
    assert stats.verdict(3 * 0.0198, None) == stats.INCONCLUSIVE and stats.verdict(0.0198, None) == stats.HOLDS


def test_claim_verdicts():
    assert stats.claim_verdict([stats.HOLDS, stats.HOLDS]) == stats.HOLDS
    assert stats.claim_verdict([stats.HOLDS, stats.INCONCLUSIVE]) == stats.INCONCLUSIVE
    assert stats.claim_verdict([stats.HOLDS, stats.FAILS, stats.INCONCLUSIVE]) == stats.FAILS
    assert stats.claim_verdict([]) == stats.INCONCLUSIVE


def test_claim_rows_cover_the_paper():
    rows = report.comparisons(cells.ENVIRONMENTS)
    by_claim = {c: [r for r in rows if r.claim == c] for c in report.CLAIMS}
    assert [r.env for r in by_claim["C1"]] == list(cells.MAIN_ENVIRONMENTS)
    assert len(by_claim["C3"]) == 8 and len(by_claim["C4"]) == 9
    assert all(r.env == "reaching" for r in by_claim["C4"])
    assert report.comparisons(("opening",))[-1].claim == "C3"  # no Reaching: no C4 rows


def test_grid_and_shared_tasks():
    config = preset("full")
    assert config.seeds >= 5
    assert len(cells.grid(config)) == 5 * (4 * 6 + 7)
    assert (config.n_pairs("ours"), config.n_pairs("kinesthetic"), config.n_pairs("teleop_0")) == (14000, 23500, 16300)
    tasks = cells.tasks(config)
    # Pre-training once per (env, seed) for Ours, once on Reaching for Ours + Teleop; one demo set per method.
    assert sum(t.kind == "pretrain" for t in tasks.values()) == 5 * 5 + 5
    assert sum(t.kind == "demos" for t in tasks.values()) == 5 * 5 * 4
    seeded = tasks["pretrain:reaching:ours_teleop:seed0"]
    assert [d.key for d in cells.dependencies(seeded)] == ["demos:reaching:teleop_0:seed0"]
    with pytest.raises(ConfigError):
        preset("quick", envs=("kitchen",))


# ----- cache and atomic outputs ----------------------------------------------------------------------------


def _write_task(task: str, folder: Path, calls: Path) -> None:
    with open(calls, "a") as f:
        f.write(task + "\n")
    if task == "bad":
        raise RuntimeError("boom")
    write_json_atomic(folder / f"{task}.json", {"task": task})


def _graph(folder: Path, calls: Path) -> TaskGraph:
    deps = {"a": [], "b": ["a"], "c": ["b"], "bad": [], "after_bad": ["bad"]}
    return TaskGraph(tasks={k: k for k in deps}, deps=lambda t: deps[t], output=lambda t: folder / f"{t}.json",
                     work=functools.partial(_write_task, folder=folder, calls=calls))


def test_second_run_skips_finished_tasks(tmp_path):
    calls = tmp_path / "calls.txt"
    first = _graph(tmp_path, calls).run(jobs=1, log=lambda _: None)
    assert calls.read_text().split() == ["a", "bad", "b", "c"]  # each after its dependency
    assert {k: o.status for k, o in first.items()} == {"a": DONE, "b": DONE, "c": DONE, "bad": FAILED,
                                                         "after_bad": BLOCKED}
    calls.unlink()
    second = _graph(tmp_path, calls).run(jobs=1, log=lambda _: None)
    assert calls.read_text().split() == ["bad"]  # only the failed task is tried again
    assert all(second[k].status == CACHED for k in "abc")


KILL_SCRIPT = """
import os, signal, sys
from pathlib import Path
from ula.experiments.runner import TaskGraph
from ula.files import write_json_atomic
folder = Path(sys.argv[1])
def work(task):
    write_json_atomic(folder / "first.json", {"ok": 1}) if task == "first" else None
    if task == "second":
        # killed while the document is being written: after the bytes are out, before the rename
        os.fsync = lambda fd: os.kill(os.getpid(), signal.SIGKILL)
        write_json_atomic(folder / "second.json", {"final_error": [0.1] * 5000})
TaskGraph(tasks={"first": "first", "second": "second"}, deps=lambda t: ["first"] if t == "second" else [],
          output=lambda t: folder / f"{t}.json", work=work).run(jobs=1)
"""


def test_killed_task_leaves_no_half_written_result_and_resumes(tmp_path):
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(KILL_SCRIPT), str(tmp_path)], check=False,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == -9, proc.stderr
    assert json.loads((tmp_path / "first.json").read_text()) == {"ok": 1}
    assert not (tmp_path / "second.json").exists()
    partial = list(tmp_path.glob(".second.json.*.tmp"))
    assert partial and partial[0].stat().st_size > 0  # the kill came mid-write
    calls = tmp_path / "calls.txt"
    outcome = TaskGraph(tasks={"first": "first", "second": "second"}, deps=lambda t: [],
                        output=lambda t: tmp_path / f"{t}.json",
                        work=functools.partial(_write_task, folder=tmp_path, calls=calls)).run(jobs=1)
    assert outcome["first"].status == CACHED and outcome["second"].status == DONE
    assert json.loads((tmp_path / "second.json").read_text()) == {"task": "second"}


# ----- Ray ---------------------------------------------------------------------------------------------------


def _die_once(task: str, folder: Path, calls: Path) -> None:
    """Task "a" kills its own worker process on its first attempt, as an out-of-memory kill or a lost node would."""
    marker = folder / f"{task}.died"
    if task == "a" and not marker.exists():
        marker.write_text("")
        os.kill(os.getpid(), signal.SIGKILL)
    _write_task(task, folder, calls)


@pytest.fixture(scope="module")
def ray_instance():
    """One local Ray instance for this module's tests (executors made while it runs use it and leave it)."""
    from ula.experiments.ray_pool import RayExecutor

    instance = RayExecutor(cpus=2)
    yield instance
    instance.shutdown()


def test_ray_runs_the_graph_and_a_task_again_after_its_worker_died(tmp_path, ray_instance):
    from ray import cloudpickle

    from ula.experiments.ray_pool import RayExecutor

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # Ray workers cannot import this test module
    calls = tmp_path / "calls.txt"
    deps = {"a": [], "b": ["a"], "c": ["b"], "bad": [], "after_bad": ["bad"]}
    graph = TaskGraph(tasks={k: k for k in deps}, deps=lambda t: deps[t], output=lambda t: tmp_path / f"{t}.json",
                      work=functools.partial(_die_once, folder=tmp_path, calls=calls))
    lines: list[str] = []
    outcomes = graph.run(jobs=2, log=lines.append, executor=RayExecutor())
    assert {k: o.status for k, o in outcomes.items()} == {"a": DONE, "b": DONE, "c": DONE, "bad": FAILED,
                                                           "after_bad": BLOCKED}
    assert (tmp_path / "a.died").exists() and sorted(calls.read_text().split()) == ["a", "b", "bad", "c"]
    assert outcomes["bad"].error == "RuntimeError: boom"  # the task's own error, in one line
    assert json.loads((tmp_path / "c.json").read_text()) == {"task": "c"}


def test_ray_gives_the_results_of_the_local_pool(tmp_path, ray_instance):
    config = preset("quick", envs=("opening",), methods=("random",), seeds=2)
    local = reproduce(config, tmp_path / "pool", jobs=2, log=lambda _: None)
    on_ray = reproduce(config, tmp_path / "ray", jobs=2, log=lambda _: None, ray="local")
    assert local["done"] == on_ray["done"] == 2 and on_ray["failed"] == 0
    for seed in (0, 1):
        a, b = (json.loads((out / "cells" / "opening" / "random" / f"seed{seed}" / "result.json").read_text())
                for out in (tmp_path / "pool", tmp_path / "ray"))
        assert a["final_error"] == b["final_error"] and a["closest_error"] == b["closest_error"]
        assert a["train_loss"] == b["train_loss"]
    assert json.loads((tmp_path / "ray" / "run.json").read_text())["history"][-1]["ray"] == "local"


# ----- quick-preset smoke runs ------------------------------------------------------------------------------


def test_quick_cli_writes_report_and_figure_then_skips(tmp_path, capsys, quick_run):
    out = tmp_path / "repro"
    args = ["reproduce", "--preset", "quick", "--out", str(out), "--envs", "opening", "--methods", "ours,random",
            "--seeds", "1", "--jobs", "2"]
    assert cli_main(args) == 0
    text = (out / "report.md").read_text()
    assert (out / "final_error.png").stat().st_size > 1000
    assert "| opening | Ours | 1 | 6 |" in text and "Random (ablation)" in text
    assert "Wall time to compute the grid" in text and "Holm" in text and "| C1 |" in text
    assert "| opening | Ours | 1 | 400 |" in text and "| opening | Random (ablation) | 1 | 400 |" in text  # datasets
    result = json.loads((out / "cells" / "opening" / "ours" / "seed0" / "result.json").read_text())
    assert len(result["final_error"]) == len(result["closest_error"]) == 6 and result["unit"] == "m"
    assert (out / "shared" / "opening" / "seed0" / "ours" / "pretrain_done.json").exists()
    for method in ("ours", "random"):  # one stage API: a cell makes what ``ula run`` with its settings makes
        cell, run = out / "cells" / "opening" / method / "seed0", quick_run
        mine, theirs = Dataset.load(cell / "dataset.h5"), Dataset.load(run / "datasets" / f"{method}.h5")
        np.testing.assert_array_equal(mine.actions, theirs.actions)
        np.testing.assert_array_equal(mine.observations, theirs.observations)
        a, b = latent.Decoder.load(cell / "decoder.pt"), latent.Decoder.load(run / "decoders" / f"{method}.pt")
        assert a.meta["train_loss"] == b.meta["train_loss"]
        run_result = json.loads((run / "results.json").read_text())["methods"][method]
        assert json.loads((cell / "result.json").read_text())["final_error"] == run_result["final_error"]
    capsys.readouterr()
    summary = reproduce(preset("quick", envs=("opening",), methods=("ours", "random")), out, jobs=1)
    assert summary["done"] == 0 and summary["cached"] == 3  # one pre-training, two cells: nothing recomputed
    run = json.loads((out / "run.json").read_text())
    assert run["computed"]["cell:opening:ours:seed0"]["status"] == "done"  # the first run's timing is kept
    assert run["computed"]["cell:opening:ours:seed0"]["seconds"] > 0
    history = run["history"]
    computing = history[0]["wall_s"]  # the rerun computed nothing: the grid's wall time stays the first run's
    assert f"**Wall time to compute the grid:** {computing:.1f} s" in (out / "report.md").read_text()
    with pytest.raises(ConfigError, match="another --out"):
        reproduce(preset("full", envs=("opening",)), out, jobs=1)


@pytest.mark.slow  # ~40 s: every method of one environment, both humans, the report
def test_quick_all_methods_on_reaching(tmp_path):
    out = tmp_path / "repro"
    summary = reproduce(preset("quick", envs=("reaching",)), out, jobs=1, log=lambda _: None)
    assert summary["failed"] == 0 and summary["blocked"] == 0
    claims = json.loads((out / "claims.json").read_text())
    assert [r["claim"] for r in claims["rows"]] == ["C4"] * 9
    assert all(r["verdict"] in (stats.HOLDS, stats.FAILS, stats.INCONCLUSIVE) for r in claims["rows"])
    text = (out / "report.md").read_text()
    assert "Ours + Teleop" in text and "Kinesthetic" in text
    assert "Teleop noise σ: sent to the arm" in text and "| reaching | Teleop σ=0.1 |" in text.split("## Simulated")[1]
    result = json.loads((out / "cells" / "reaching" / "teleop_0.1" / "seed0" / "result.json").read_text())
    assert result["human"] == "greedy" and result["humans"]["greedy"]["final_error"] == result["final_error"]
    assert result["humans"]["two-stroke"]["eval_config"]["human"]["detour"] == cells.TWO_STROKE_DETOUR
    assert {"mean_input_changes", "mean_searches", "mean_detours"} <= set(result["humans"]["two-stroke"])
    demos = Dataset.load(out / "shared" / "reaching" / "seed0" / "demos" / "teleop_0.1.h5")
    assert demos.source["noise_in_execution"] is True


def test_full_preset_is_ula_runs_default_with_per_seed_placements():
    from ula.config import load_preset

    config = cells.preset("full")
    assert config.seeds >= 5 and config.demo_noise == "execution"
    runs = [config.run_config("pushing", s) for s in range(config.seeds)]
    assert len({r.eval.placement_seed for r in runs}) == config.seeds  # each seed its own placements
    assert all(r.pretrain.seed == s for s, r in enumerate(runs))
    default = load_preset("default", "pushing", 1)  # the same SAC budget and simulated human as ``ula run``
    assert runs[1].pretrain == dataclasses.replace(default.pretrain, progress=False)
    assert runs[1].eval.human == default.eval.human and runs[1].rollout == default.rollout
    assert set(cells.humans(runs[1])) == {"greedy", "two-stroke"} and cells.primary_human(runs[1]) == "two-stroke"
    budget = cells.preset("budget").run_config("pushing", 0)  # the committed report's grid
    assert budget.pretrain.total_steps == 16_000 and budget.eval.human.grid_size(2) ** 2 <= 25
    # the episode seeds of one seed's placements never reach the next seed's
    n_eps = runs[0].eval.n_placements * 2 * 3
    assert runs[0].eval.placement_seed + n_eps < runs[1].eval.placement_seed


@pytest.mark.parametrize("name", sorted(cells.PRESETS))
def test_every_method_starts_under_every_preset(tmp_path, name):
    """Every method's pre-training (Ours, and Ours + Teleop with its seeded replay buffer) and every method's decoder
    training start as the preset's cells would run them, for a few steps each: a config the preset cannot run (as
    Ours + Teleop's seeded buffer with ``full``'s 8 envs once was) fails here, not hours into a grid."""
    from ula import demos, envs, pipeline
    from ula.pretrain import Pretrainer

    config = cells.preset(name)
    for env in config.envs:
        demo_file = cells.output(cells.Task("demos", env, cells.SEED_DEMOS, 0), tmp_path)
        demo_file.parent.mkdir(parents=True, exist_ok=True)
        demos.collect_demos(env, "teleop", 120, seed=0).save(demo_file)
        for method in [m for m in config.methods if env in cells.METHODS[m].envs]:
            m = cells.METHODS[method]
            if m.source == "policy":
                run = cells.pretrain_config(cells.Task("pretrain", env, method, 0), config, tmp_path)
                steps = 2 * run.pretrain.n_envs
                short = dataclasses.replace(run.pretrain, total_steps=steps, checkpoint_every=steps,
                                            sac=dataclasses.replace(run.pretrain.sac, learning_starts=run.pretrain.n_envs))
                assert Pretrainer(short, tmp_path / name / env / method).run().exists(), (name, env, method)
                assert (run.pretrain.seed_dataset is not None) == (method == "ours_teleop")
            run = config.run_config(env, 0)
            run = dataclasses.replace(run, latent=dataclasses.replace(run.latent, epochs=1))
            decoder = pipeline.train_decoder(run, method, demo_file, tmp_path / name / env / f"{method}.pt")
            latent.Decoder.load(decoder, env_id=envs.env_id(env))  # a decoder of this env


def test_dataset_motion_counts_moving_steps_and_episode_reach(opening_env):
    from ula import data

    layout = opening_env.unwrapped.layout
    n = 6
    obs = np.zeros((n, len(layout.names)))
    nxt = np.zeros_like(obs)
    col = layout.error_slice[0]
    nxt[:, col] = [0.0, 0.01, 0.03, 0.0, 0.0005, -0.02]  # episode 0: steps 0-2, episode 1: steps 3-5
    obs[1:3, col] = [0.0, 0.01]
    obs[4:6, col] = [0.0, 0.0005]
    d = data.Dataset(observations=obs, actions=np.zeros((n, 7)), next_observations=nxt,
                     episode=np.array([0, 0, 0, 1, 1, 1]), layout=layout, env_id="ula/Opening-v0", source={})
    moving, reach = report.motion(d)
    assert moving == pytest.approx(3 / 6)  # 0.01, 0.02 and -0.0205 steps; 0 and 0.0005 are not motion
    assert reach == pytest.approx((0.03 + 0.02) / 2)
