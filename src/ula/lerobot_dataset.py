"""A ula dataset as a LeRobotDataset (format v3.0), the layout robot-learning tools read: export and read back.

The export is written by the format's own library (``LeRobotDataset.create``, ``save_episode``, ``finalize``), all
on local disk (no hub access), so it is what LeRobot itself writes::

    NAME.lerobot/
        meta/info.json                          codebase_version "v3.0", fps, features (names and shapes)
        meta/stats.json                         per-feature statistics (the library's)
        meta/tasks.parquet                      the task strings
        meta/episodes/chunk-000/file-000.parquet    one row per episode (length, data file, statistics)
        data/chunk-000/file-000.parquet         one row per state-action pair
        meta/ula.json                           ula's provenance: env_id, state_layout, source, ula_version, ...

One frame per state-action pair, one LeRobot episode per ula episode, at the environments' control rate
(:data:`ula.envs.CONTROL_HZ`). Features, float64 unless said (the library stores them as given; the library's
``LeRobotDataset[i]`` hands them out as float32 tensors, :func:`read_dataset` reads the float64 values):

    observation.state       (n_obs,)  s_t, one name per entry of the state layout
    action                  (7,)      joint velocities sent to the arm, rad/s, named by joint
    next.observation.state  (n_obs,)  s_{t+1}, stored (not rebuilt from the next frame: an episode's last pair
                                      and a dataset cut short have no next frame)
    ee_to_object            (1,)      demonstration sets only (:class:`ula.demos.DemoDataset`), m
    off_table               (1,)      int64: objects off the table after the step (datasets that record it)

The task of every frame is ``"<env_id> <source kind>"`` (e.g. ``"ula/Opening-v0 sac-snapshots"``). ula's own
metadata lives in the sidecar ``meta/ula.json``, which LeRobot readers ignore, so :func:`read_dataset` gives back
the same :class:`ula.data.Dataset`.

Needs the optional extra ``pip install -e ".[lerobot]"`` (the standalone ``lerobot-dataset`` package, import name
``ledataset``; the full ``lerobot`` package is used where that is installed instead).
"""

from __future__ import annotations

import contextlib
import importlib
import json
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

import ula
from ula import envs
from ula.data import Dataset
from ula.envs.robot import JOINT_NAMES
from ula.errors import ArtifactError, MissingExtraError
from ula.files import atomic_dir
from ula.provenance import digest

FORMAT = "ula-lerobot"
FORMAT_VERSION = 1
SIDECAR = "meta/ula.json"
SUFFIX = ".lerobot"
"""Name ending of an exported dataset's folder."""
STATE, ACTION, NEXT_STATE, EE_TO_OBJECT = "observation.state", "action", "next.observation.state", "ee_to_object"
OFF_TABLE = "off_table"
_MODULES = ("ledataset.datasets.lerobot_dataset", "lerobot.datasets.lerobot_dataset")


def library() -> Any:
    """The module holding ``LeRobotDataset`` (the standalone package's, or the full lerobot's); raises
    :class:`ula.errors.MissingExtraError`, naming the extra, where neither imports."""
    failures = []
    for name in _MODULES:
        try:
            return importlib.import_module(name)
        except ImportError as exc:
            if exc.name and not name.startswith(exc.name):  # installed, but one of its own imports is missing
                failures.append(f"{name.split('.')[0]} needs {exc.name}")
        except (RuntimeError, OSError) as exc:  # torchvision built for another torch (a CUDA one beside a CPU one)
            failures.append(f"{name.split('.')[0]} does not import: {type(exc).__name__}: {exc}; install the "
                            "torchvision built for this torch")
    why = "; ".join(failures) or "lerobot-dataset is not installed"
    raise MissingExtraError(f"LeRobot datasets need the optional extra: pip install -e \".[lerobot]\" ({why})")


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Without the library's per-episode progress bars and its note that no torchcodec video decoder is installed
    (ula's datasets have no video)."""
    tqdm = importlib.import_module("datasets.utils.tqdm")
    enabled = not tqdm.are_progress_bars_disabled()
    root = logging.getLogger()
    level = root.level
    tqdm.disable_progress_bars()
    root.setLevel(logging.ERROR)
    try:
        yield
    finally:
        root.setLevel(level)
        if enabled:
            tqdm.enable_progress_bars()


def task_of(dataset: Dataset) -> str:
    """The task string of every frame: the environment and what collected the data."""
    kind = dataset.source.get("kind") or dataset.source.get("policy") or "unknown-source"
    return f"{dataset.env_id} {kind}"


def features(dataset: Dataset) -> dict[str, dict[str, Any]]:
    """The LeRobot feature description of ``dataset``'s arrays (dtype, shape, per-entry names)."""
    state = {"dtype": "float64", "shape": (len(dataset.layout.names),), "names": list(dataset.layout.names)}
    out = {STATE: state, ACTION: {"dtype": "float64", "shape": (len(JOINT_NAMES),), "names": list(JOINT_NAMES)},
           NEXT_STATE: dict(state)}
    if getattr(dataset, "ee_to_object", None) is not None:
        out[EE_TO_OBJECT] = {"dtype": "float64", "shape": (1,), "names": None}
    if dataset.off_table is not None:
        out[OFF_TABLE] = {"dtype": "int64", "shape": (1,), "names": None}
    return out


def export_dataset(dataset_path: Path, out_dir: Path) -> Path:
    """Write the ula dataset file ``dataset_path`` as a LeRobotDataset to ``out_dir/<stem>.lerobot`` (atomically:
    a folder of that name always holds a whole export; an existing one is replaced).

    Returns the export's folder.
    """
    from ula.demos import DemoDataset

    dataset_path = Path(dataset_path)
    dataset = DemoDataset.load(dataset_path)  # a plain dataset where the file has no /ee_to_object
    if len(dataset) == 0:
        raise ArtifactError(f"dataset file {dataset_path} holds no pairs; nothing to export")
    lib = library()
    target = Path(out_dir) / f"{dataset_path.stem}{SUFFIX}"
    task = task_of(dataset)
    episodes = dataset.episode_slices()
    extra = dataset.ee_to_object
    with atomic_dir(target) as tmp, _quiet():
        out = lib.LeRobotDataset.create(repo_id=f"ula/{dataset_path.stem}", fps=int(envs.CONTROL_HZ),
                                        features=features(dataset), root=tmp, robot_type="franka_panda",
                                        use_videos=False)
        try:
            for rows in episodes:
                n = rows.stop - rows.start
                buffer = out.create_episode_buffer()
                buffer.update(size=n, task=[task] * n, frame_index=list(range(n)),
                              timestamp=[i / envs.CONTROL_HZ for i in range(n)])
                buffer[STATE] = list(dataset.observations[rows])
                buffer[ACTION] = list(dataset.actions[rows])
                buffer[NEXT_STATE] = list(dataset.next_observations[rows])
                if extra is not None:
                    buffer[EE_TO_OBJECT] = list(np.asarray(extra[rows], dtype=np.float64)[:, None])
                if dataset.off_table is not None:
                    buffer[OFF_TABLE] = list(np.asarray(dataset.off_table[rows], dtype=np.int64)[:, None])
                out.save_episode(episode_data=buffer)
        finally:  # closes the library's parquet writers: left open, they write into the folder when collected
            out.finalize()
        sidecar = {"format": FORMAT, "format_version": FORMAT_VERSION, "env_id": dataset.env_id,
                   "state_layout": dataset.layout.to_dict(), "source": dataset.source, "ula_version": ula.__version__,
                   "episode_ids": [int(dataset.episode[r.start]) for r in episodes],
                   "exported_from": {"file": dataset_path.name, "sha256": digest(dataset_path)}}
        (tmp / SIDECAR).write_text(json.dumps(sidecar, indent=2))
    return target


def _column(table: Any, name: str) -> np.ndarray:
    return np.stack(table.column(name).to_numpy(zero_copy_only=False)).astype(np.float64, copy=False)


def read_dataset(lerobot_dir: Path) -> Dataset:
    """Read an export of :func:`export_dataset` back as the :class:`ula.data.Dataset` it was made from (a
    :class:`ula.demos.DemoDataset` where it carries ``ee_to_object``), through the format's library."""
    from ula.demos import DemoDataset

    root = Path(lerobot_dir)
    sidecar = root / SIDECAR
    # Checked before the library sees the folder: for a folder without metadata it would ask the hub.
    if not (root / "meta" / "info.json").is_file():
        raise ArtifactError(f"{root} is not a LeRobot dataset (no meta/info.json); export one with `ula export`")
    try:
        meta = json.loads(sidecar.read_text())
    except (OSError, ValueError) as exc:
        raise ArtifactError(f"{root} is a LeRobot dataset without ula's {SIDECAR}; only exports of `ula export` "
                            "read back as ula datasets") from exc
    if meta.get("format") != FORMAT or not 1 <= int(meta.get("format_version", 0)) <= FORMAT_VERSION:
        raise ArtifactError(f"{sidecar} is not a ula export this ula reads (format {meta.get('format')!r}, version "
                            f"{meta.get('format_version')!r}); export the dataset again")
    lib = library()
    with _quiet():
        try:
            lerobot = lib.LeRobotDataset(f"ula/{root.name.removesuffix(SUFFIX)}", root=root)
        except Exception as exc:  # the library raises many types for a damaged folder
            raise ArtifactError(f"{root} is not a readable LeRobot dataset ({type(exc).__name__}: {exc})") from exc
        table = lerobot.hf_dataset.with_format("arrow")[:]
    table = table.sort_by("index")
    ids = np.asarray(meta["episode_ids"])
    fields: dict[str, Any] = {
        "observations": _column(table, STATE), "actions": _column(table, ACTION),
        "next_observations": _column(table, NEXT_STATE),
        "episode": ids[table.column("episode_index").to_numpy()].astype(np.int32),
        "env_id": meta["env_id"], "layout": envs.StateLayout.from_dict(meta["state_layout"]), "source": meta["source"],
    }
    if OFF_TABLE in table.column_names:
        fields["off_table"] = _column(table, OFF_TABLE).reshape(-1).astype(np.int64)
    if EE_TO_OBJECT in table.column_names:
        dataset: Dataset = DemoDataset(**fields, ee_to_object=_column(table, EE_TO_OBJECT).reshape(-1))
    else:
        dataset = Dataset(**fields)
    dataset.check(root)
    return dataset
