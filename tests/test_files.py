"""Atomic file output."""

from __future__ import annotations

import json

import pytest

from ula.files import atomic_dir, write_json_atomic, write_text_atomic


def test_write_json_atomic_failure_leaves_nothing(tmp_path):
    with pytest.raises(TypeError):
        write_json_atomic(tmp_path / "r.json", {"a": [1.0] * 1000, "b": object()})
    assert list(tmp_path.iterdir()) == []


def test_failed_rewrite_keeps_the_previous_document(tmp_path):
    path = write_json_atomic(tmp_path / "sub" / "r.json", {"a": 1})
    with pytest.raises(TypeError):
        write_json_atomic(path, {"b": object()})
    assert json.loads(path.read_text()) == {"a": 1}
    assert [p.name for p in path.parent.iterdir()] == ["r.json"]


def test_rewrite_replaces_the_whole_file(tmp_path):
    path = write_text_atomic(tmp_path / "r.txt", "a long first version\n" * 100)
    assert write_text_atomic(path, "short\n") == path
    assert path.read_text() == "short\n"
    assert [p.name for p in tmp_path.iterdir()] == ["r.txt"]


def test_atomic_dir_replaces_a_folder_whole_or_not_at_all(tmp_path):
    target = tmp_path / "out.d"
    with atomic_dir(target) as tmp:
        tmp.mkdir()
        (tmp / "a").write_text("first")
    with pytest.raises(KeyboardInterrupt), atomic_dir(target) as tmp:
        tmp.mkdir()
        (tmp / "b").write_text("half")
        raise KeyboardInterrupt
    assert [p.name for p in tmp_path.iterdir()] == ["out.d"]
    assert [p.name for p in target.iterdir()] == ["a"]
    with atomic_dir(target) as tmp:
        tmp.mkdir()
        (tmp / "c").write_text("second")
    assert [p.name for p in tmp_path.iterdir()] == ["out.d"]
    assert [p.name for p in target.iterdir()] == ["c"]
