"""``ula reproduce``: claim statistics on hand-made numbers, the task cache and its done rule, units run apart and
collected, and quick-preset smoke runs."""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from helpers import assert_one_line_error

from ula import latent, provenance
from ula.cli import main as cli_main
from ula.data import Dataset
from ula.errors import ConfigError
from ula.experiments import cells, preset, report, reproduce, stats
from ula.experiments.runner import BLOCKED, CACHED, DONE, FAILED, SKIPPED, TaskGraph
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
    return TaskGraph(tasks={k: k for k in deps}, deps=lambda t: deps[t], done=lambda t: (folder / f"{t}.json").exists(),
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


def test_a_task_only_done_tasks_read_is_skipped(tmp_path):
    calls = tmp_path / "calls.txt"
    _graph(tmp_path, calls).run(jobs=1, log=lambda _: None)
    (tmp_path / "a.json").unlink()  # c and b are done: nothing needs a again
    calls.unlink()
    outcomes = _graph(tmp_path, calls).run(jobs=1, log=lambda _: None)
    assert outcomes["a"].status == SKIPPED and outcomes["b"].status == CACHED and calls.read_text().split() == ["bad"]
    (tmp_path / "c.json").unlink()  # c is not done, nor is b once it goes: both run again, and a before b
    (tmp_path / "b.json").unlink()
    calls.unlink()
    outcomes = _graph(tmp_path, calls).run(jobs=1, log=lambda _: None)
    assert calls.read_text().split() == ["a", "bad", "b", "c"] and outcomes["c"].status == DONE
    assert outcomes["c"].cpu_s >= 0 and outcomes["c"].started > 0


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
          done=lambda t: (folder / f"{t}.json").exists(), work=work).run(jobs=1)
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
                        done=lambda t: (tmp_path / f"{t}.json").exists(),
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
    graph = TaskGraph(tasks={k: k for k in deps}, deps=lambda t: deps[t],
                      done=lambda t: (tmp_path / f"{t}.json").exists(),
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


# ----- the done rule, units run apart, collected units -------------------------------------------------------

UNIT_GRID = preset("quick", envs=("reaching",), methods=("random", "teleop_0", "ours_teleop"), seeds=2)
"""Two units of Reaching with every kind of task: a cell of rollouts, a cell of demonstrations, the demonstrations,
and Ours + Teleop's pre-training, which reads them."""
UNIT_FLAGS = ["reproduce", "--preset", "quick", "--envs", "reaching", "--methods", "random,teleop_0,ours_teleop",
              "--seeds", "2", "--jobs", "1"]


@pytest.fixture(scope="module")
def two_units(tmp_path_factory):
    """UNIT_GRID computed one unit per call into one folder: the folder, each call's summary and the report after
    the first call. Tests that change the folder work on a copy."""
    out = tmp_path_factory.mktemp("units") / "repro"
    first = reproduce(UNIT_GRID, out, jobs=1, log=lambda _: None, units=[("reaching", 0)])
    after_first = (out / "report.md").read_text()
    second = reproduce(UNIT_GRID, out, jobs=1, log=lambda _: None, units=[("reaching", 1)])
    return out, first, second, after_first


def _copy(folder: Path, tmp_path: Path) -> Path:
    shutil.copytree(folder, tmp_path / "repro")
    return tmp_path / "repro"


def _computed(summary: dict) -> list[str]:
    return sorted(k for k, o in summary["outcomes"].items() if o.status == DONE)


def _from_units(report_text: str) -> str:
    """The report from its units section on: all but the lines about this directory's runs."""
    return report_text[report_text.index("## Units"):]


def test_units_computed_apart_into_one_folder_give_one_report(two_units):
    out, first, second, after_first = two_units
    assert first["done"] == second["done"] == 5 and first["failed"] == second["failed"] == 0
    assert all(k.endswith("seed0") for k in first["outcomes"]) and all(k.endswith("seed1") for k in second["outcomes"])
    assert "Based on 1 complete unit(s)" in after_first and "reaching/random/seed1" in after_first  # missing then
    text = (out / "report.md").read_text()
    assert "Based on 2 complete unit(s) (environment, seed) of the grid's 2" in text
    assert "- reaching: 2 complete unit(s) of 2 (seeds 0, 1)" in text and "## Missing cells" not in text
    assert "| reaching | Teleop σ=0 | 2 |" in text  # both seeds in the results table
    for seed in (0, 1):
        record = json.loads(cells.unit_record(out, "reaching", seed).read_text())
        assert len(record["runs"]) == 1 and record["runs"][0]["machine"] == provenance.machine()
        assert record["wall_s"] > 0 and record["cpu_s"] > 0 and len(record["tasks"]) == 5
        row = next(line for line in text.splitlines() if line.startswith(f"| reaching_s{seed} | 3 / 3 |"))
        assert record["runs"][0]["machine"]["cpu"] in row and f"| {record['cpu_s']:.1f} |" in row


def test_a_tampered_output_is_made_again(two_units, tmp_path):
    out = _copy(two_units[0], tmp_path)
    cell = cells.Task("cell", "reaching", "random", 0)
    result = cells.output(cell, out)
    raw = bytearray(result.read_bytes())  # one digit of an error: still valid JSON, another number
    at = next(i for i in range(raw.index(b'"final_error"'), len(raw)) if chr(raw[i]).isdigit())
    raw[at] = ord("7") if raw[at] != ord("7") else ord("8")
    result.write_bytes(bytes(raw))
    demos = cells.output(cells.Task("demos", "reaching", "teleop_0", 1), out)
    raw = bytearray(demos.read_bytes())
    raw[len(raw) // 2] ^= 1
    demos.write_bytes(bytes(raw))
    lines: list[str] = []
    summary = reproduce(UNIT_GRID, out, jobs=1, log=lines.append)
    assert _computed(summary) == ["cell:reaching:random:seed0", "cell:reaching:teleop_0:seed1",
                                  "demos:reaching:teleop_0:seed1"]
    assert any(line.startswith("cell:reaching:random:seed0 is not done: its bytes") for line in lines)
    # Ours + Teleop's pre-training read the damaged file too, but only its done cell reads the pre-training.
    assert summary["outcomes"]["pretrain:reaching:ours_teleop:seed1"].status == SKIPPED
    original = json.loads(cells.output(cell, two_units[0]).read_text())
    assert json.loads(result.read_text())["final_error"] == original["final_error"]
    assert cells.is_done(cell, UNIT_GRID, out)


def test_an_unstamped_output_is_made_again(two_units, tmp_path):
    out = _copy(two_units[0], tmp_path)
    cell = cells.Task("cell", "reaching", "teleop_0", 0)
    provenance.stamp_path(cells.output(cell, out)).unlink()  # as an older ula left it
    assert cells.staleness(cell, UNIT_GRID, out) == ["no record of the settings it was made with"]
    summary = reproduce(UNIT_GRID, out, jobs=1, log=lambda _: None)
    assert _computed(summary) == [cell.key] and cells.is_done(cell, UNIT_GRID, out)
    # Other settings: the cells and demonstrations they change are not done, the others are.
    labels = dataclasses.replace(UNIT_GRID, demo_noise="labels")
    assert "demos.noise: 'execution' -> 'labels'" in cells.staleness(cell, labels, out)
    assert cells.staleness(cells.Task("demos", "reaching", "teleop_0", 0), labels, out) == [
        "noise: 'execution' -> 'labels'"]
    assert cells.is_done(cells.Task("cell", "reaching", "random", 0), labels, out)


def test_collected_units_alone_give_the_same_report_without_computing(two_units, tmp_path):
    out = two_units[0]
    units = tmp_path / "units"
    assert cli_main([*UNIT_FLAGS, "--out", str(out), "--collect", str(units)]) == 0
    assert sorted(p.name for p in units.iterdir()) == ["reaching_s0", "reaching_s1"]
    files = [p for p in units.rglob("*") if p.is_file()]
    assert not [p for p in files if p.suffix == ".h5" or "pretrain" in p.parts]  # no dataset, snapshot, checkpoint
    assert {"result.json", "result.json.made.json", "decoder.pt", "decoder.pt.made.json", "unit.json"} <= {
        p.name for p in files}
    fresh = tmp_path / "fresh"  # a fresh clone with the committed units copied in
    for unit in units.iterdir():
        shutil.copytree(unit, fresh, dirs_exist_ok=True)
    summary = reproduce(UNIT_GRID, fresh, jobs=1, log=lambda _: None)
    assert summary["done"] == summary["failed"] == 0
    assert all(o.status == CACHED for k, o in summary["outcomes"].items() if k.startswith("cell:"))
    original = (out / "report.md").read_text()
    assert _from_units((fresh / "report.md").read_text()) == _from_units(original)
    assert json.loads((fresh / "claims.json").read_text()) == json.loads((out / "claims.json").read_text())
    merged = tmp_path / "merged"  # the same with --from
    assert cli_main([*UNIT_FLAGS, "--out", str(merged), "--from", str(units)]) == 0
    assert _from_units((merged / "report.md").read_text()) == _from_units(original)
    assert json.loads((merged / "run.json").read_text())["done"] == 0
    # A gone dataset stands in only to judge its cell: a cell made again makes its dataset again first.
    cell = cells.Task("cell", "reaching", "random", 0)
    provenance.stamp_path(cells.output(cell, fresh)).unlink()
    summary = reproduce(UNIT_GRID, fresh, jobs=1, log=lambda _: None)
    assert _computed(summary) == [cell.key] and cells.dataset_path(fresh, "reaching", "random", 0).exists()


@pytest.mark.parametrize(("flags", "message"), [
    (["--unit", "reaching"], "--unit takes ENV:SEED (e.g. reaching:0), got 'reaching'"),
    (["--unit", "reaching:2"], "unit reaching:2: the grid has seeds 0..1; raise --seeds"),
    (["--unit", "opening:0"], "unit opening:0: 'opening' is not an environment of this grid"),
    (["--from", "missing"], "no such folder"),
    (["--from", "empty"], "holds no unit of this grid"),
    (["--collect", "units"], "is not a directory; name the output directory to collect from"),
    (["--collect", "out"], "is the output directory itself; name another folder"),
])
def test_unit_flags_are_refused_in_one_line(tmp_path, capsys, flags, message):
    (tmp_path / "empty").mkdir()
    if flags[-1] == "out":
        (tmp_path / "out").mkdir()
    flags = [str(tmp_path / f) if f in ("missing", "empty", "units", "out") else f for f in flags]
    argv = [*UNIT_FLAGS, "--out", str(tmp_path / "out"), *flags]
    code = cli_main(argv)
    captured = capsys.readouterr()
    assert_one_line_error(subprocess.CompletedProcess(argv, code, captured.out, captured.err), message)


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
    person = result["humans"]["person"]  # the same episodes, driven by the person-like user
    assert len(person["final_error"]) == 6 and person["mean_searches"] == 0.0
    assert "person-like user: final error" in text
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
    asked = json.loads((out / "reproduce.json").read_text())  # a record of what was asked, and where
    assert asked["preset"] == "quick" and asked["units"] == ["opening:0"] and asked["machine"]["cores"] >= 1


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
    moving, reach = data.error_motion(d)
    assert moving == pytest.approx(3 / 6)  # 0.01, 0.02 and -0.0205 steps; 0 and 0.0005 are not motion
    assert reach == pytest.approx((0.03 + 0.02) / 2)
