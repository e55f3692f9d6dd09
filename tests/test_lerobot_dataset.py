"""Datasets exported as LeRobotDatasets (v3.0), loaded with the format's own library, and read back."""

from __future__ import annotations

import importlib
import importlib.machinery
import json
import os
import subprocess
import sys
import types

import h5py
import numpy as np
import pytest
from helpers import assert_one_line_error

from ula import data, demos, envs, lerobot_dataset
from ula.cli import main
from ula.errors import ArtifactError, MissingExtraError

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # nothing here may reach the hub


def _stub_torchvision() -> None:
    """Stand in for a torchvision that cannot load beside this torch (the PyPI wheels are built for CUDA torch, a
    CPU torch from another index rejects their operators). The library imports it at module level but uses it
    only for images and videos, which ula's datasets have none of."""
    for name in ("torchvision", "torchvision.transforms"):
        module = types.ModuleType(name)
        module.__spec__ = importlib.machinery.ModuleSpec(name, None)
        sys.modules[name] = module
    sys.modules["torchvision"].transforms = sys.modules["torchvision.transforms"]


def _library():
    try:
        import torchvision  # noqa: F401
    except ImportError:
        pytest.skip("needs the lerobot extra: pip install -e \".[lerobot]\"")
    except (RuntimeError, OSError):
        _stub_torchvision()
    return pytest.importorskip("ledataset.datasets.lerobot_dataset", reason="needs the lerobot extra: pip install "
                               "-e \".[lerobot]\"")


@pytest.fixture(scope="module")
def lerobot():
    return _library()


@pytest.fixture(scope="module")
def rollout_file(tmp_path_factory):
    """250 pairs of a uniformly random policy on Opening: two whole episodes and a cut one."""
    env = envs.make("opening")
    policy = data.random_policy(env, np.random.default_rng(0))
    env.close()
    dataset = data.collect("opening", [policy], 250, seed=0, source={"policy": "uniform-random", "seed": 0})
    return dataset.save(tmp_path_factory.mktemp("run") / "datasets" / "random.h5")


@pytest.fixture(scope="module")
def exported(lerobot, rollout_file, tmp_path_factory):
    return lerobot_dataset.export_dataset(rollout_file, tmp_path_factory.mktemp("export"))


def test_export_is_a_v3_lerobot_dataset_equal_to_the_source(lerobot, exported, rollout_file):
    source = data.Dataset.load(rollout_file)
    assert exported.name == "random.lerobot"
    assert [p.name for p in exported.parent.iterdir()] == ["random.lerobot"]  # no temporary folder left
    info = json.loads((exported / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    for part in ("data/chunk-000/file-000.parquet", "meta/episodes/chunk-000/file-000.parquet", "meta/stats.json",
                 "meta/tasks.parquet", "meta/ula.json"):
        assert (exported / part).is_file(), part

    ds = lerobot.LeRobotDataset("ula/random", root=exported)
    assert ds.fps == envs.CONTROL_HZ == 10
    assert ds.num_frames == 250 and ds.num_episodes == 3
    assert list(ds.meta.episodes["length"]) == [100, 100, 50]
    features = ds.meta.features
    assert features["observation.state"]["names"] == list(source.layout.names)
    assert tuple(features["observation.state"]["shape"]) == (len(source.layout.names),)
    assert features["action"]["names"] == [f"joint{i}" for i in range(1, 8)]
    assert tuple(features["action"]["shape"]) == (7,)
    for i in (0, 99, 100, 249):
        item = ds[i]
        np.testing.assert_allclose(item["observation.state"].numpy(), source.observations[i], rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(item["action"].numpy(), source.actions[i], rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(item["next.observation.state"].numpy(), source.next_observations[i], rtol=1e-6,
                                   atol=1e-7)
        assert int(item["episode_index"]) == source.episode[i]
        assert item["task"] == "ula/Opening-v0 uniform-random"
    stored = ds.hf_dataset.with_format("arrow")[:]  # the parquet holds float64, as written
    np.testing.assert_array_equal(np.stack(stored.column("action").to_numpy(zero_copy_only=False)), source.actions)


def test_read_dataset_gives_back_the_same_dataset(exported, rollout_file):
    source = data.Dataset.load(rollout_file)
    back = lerobot_dataset.read_dataset(exported)
    for name in ("observations", "actions", "next_observations", "episode"):
        np.testing.assert_array_equal(getattr(back, name), getattr(source, name))
        assert getattr(back, name).dtype == getattr(source, name).dtype
    assert (back.env_id, back.layout, back.source) == (source.env_id, source.layout, source.source)
    meta = json.loads((exported / "meta" / "ula.json").read_text())
    assert meta["ula_version"] and meta["exported_from"]["file"] == "random.h5"


def test_demonstration_set_keeps_its_reach_distances_and_episode_ids(lerobot, tmp_path):
    demo = demos.collect_demos("opening", "teleop", 120, seed=0)
    demo.episode = demo.episode + 5  # ids need not start at 0
    path = demo.save(tmp_path / "datasets" / "teleop.h5")
    back = lerobot_dataset.read_dataset(lerobot_dataset.export_dataset(path, tmp_path / "out"))
    assert isinstance(back, demos.DemoDataset)
    np.testing.assert_array_equal(back.ee_to_object, demo.ee_to_object)
    np.testing.assert_array_equal(back.episode, demo.episode)
    np.testing.assert_array_equal(back.observations, demo.observations)
    assert back.source == demo.source


def test_a_failed_export_leaves_the_previous_one_whole(lerobot, exported, rollout_file, monkeypatch):
    before = sorted(p.relative_to(exported) for p in exported.rglob("*"))

    save_episode, calls = lerobot.LeRobotDataset.save_episode, []

    def interrupted_at_the_second_episode(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return save_episode(self, *args, **kwargs)

    monkeypatch.setattr(lerobot.LeRobotDataset, "save_episode", interrupted_at_the_second_episode)
    with pytest.raises(KeyboardInterrupt):
        lerobot_dataset.export_dataset(rollout_file, exported.parent)
    assert [p.name for p in exported.parent.iterdir()] == ["random.lerobot"]
    assert sorted(p.relative_to(exported) for p in exported.rglob("*")) == before
    assert len(lerobot_dataset.read_dataset(exported)) == 250


def test_a_folder_that_is_no_export_is_refused(tmp_path, exported):
    with pytest.raises(ArtifactError, match="not a LeRobot dataset"):
        lerobot_dataset.read_dataset(tmp_path)
    assert list(tmp_path.iterdir()) == []  # the library was not asked (it would make the folder and ask the hub)


def test_without_the_extra_the_answer_names_it(monkeypatch, rollout_file, tmp_path):
    for name in lerobot_dataset._MODULES:
        monkeypatch.setitem(sys.modules, name, None)  # what the import meets where the package is not installed
    with pytest.raises(MissingExtraError, match=r'pip install -e "\.\[lerobot\]"'):
        lerobot_dataset.export_dataset(rollout_file, tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_cli_exports_every_dataset_of_a_run(lerobot, rollout_file, tmp_path, capsys):
    run = rollout_file.parent.parent
    assert main(["export", str(run), "--datasets", "--out", str(tmp_path)]) == 0
    assert [p.name for p in tmp_path.iterdir()] == ["random.lerobot"]
    assert "LeRobotDataset v3.0" in capsys.readouterr().out
    assert main(["export", str(rollout_file), "--out", str(tmp_path / "one")]) == 0  # a .h5 needs no flag
    assert len(lerobot_dataset.read_dataset(tmp_path / "one" / "random.lerobot")) == 250


def test_cli_bad_dataset_input_is_one_line(tmp_path, cli, rollout_file, capsys):
    assert_one_line_error(cli("export", str(tmp_path / "nope.h5"), cwd=tmp_path), "does not exist")

    def export(*args: str) -> subprocess.CompletedProcess:  # in this process: each interpreter start costs seconds
        capsys.readouterr()
        code = main(["export", *args])
        out, err = capsys.readouterr()
        return subprocess.CompletedProcess(args, code, out, err)

    (tmp_path / "junk.h5").write_bytes(b"not hdf5" * 100)
    assert_one_line_error(export(str(tmp_path / "junk.h5")), "corrupt")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = np.zeros(3)
    assert_one_line_error(export(str(tmp_path / "other.h5")), "not a ula dataset")
    (tmp_path / "empty").mkdir()
    assert_one_line_error(export(str(tmp_path / "empty"), "--datasets"), "holds no datasets")
    (tmp_path / "a_file").write_text("")
    assert_one_line_error(export(str(rollout_file), "--out", str(tmp_path / "a_file")), "is a file, not a directory")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "empty", "junk.h5", "other.h5"]
