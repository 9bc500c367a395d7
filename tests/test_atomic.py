"""Atomic writes: complete files or nothing, clear errors on a full disk."""
from __future__ import annotations

import errno
import json
import os

import pytest

from labelbot.service.dataset import atomic
from labelbot.service.dataset.atomic import DatasetError, atomic_write_bytes, atomic_write_json, atomic_writer


def _files(folder):
    return sorted(p.name for p in folder.iterdir())


def test_write_bytes_text_json_round_trip(tmp_path):
    atomic_write_bytes(tmp_path / "a.bin", b"\x00\x01" * 1000)
    atomic.atomic_write_text(tmp_path / "b.txt", "héllo\n")
    atomic_write_json(tmp_path / "c.json", {"x": [1, 2.5], "name": "tür"})
    assert (tmp_path / "a.bin").read_bytes() == b"\x00\x01" * 1000
    assert (tmp_path / "b.txt").read_text(encoding="utf-8") == "héllo\n"
    assert json.loads((tmp_path / "c.json").read_text(encoding="utf-8")) == {"x": [1, 2.5], "name": "tür"}
    assert _files(tmp_path) == ["a.bin", "b.txt", "c.json"]  # no temp files left


def test_replace_keeps_old_content_when_writer_fails(tmp_path):
    target = tmp_path / "index.json"
    atomic_write_json(target, {"version": 1})
    with pytest.raises(RuntimeError):
        with atomic_writer(target) as f:
            f.write(b'{"version": ')
            raise RuntimeError("writer crashed")
    assert json.loads(target.read_text()) == {"version": 1}
    assert _files(tmp_path) == ["index.json"]


def test_nan_is_refused_in_json(tmp_path):
    with pytest.raises(DatasetError, match="bad.json"):
        atomic_write_json(tmp_path / "bad.json", {"v": float("nan")})
    assert not (tmp_path / "bad.json").exists()


def test_disk_full_gives_clear_error_and_no_partial_file(tmp_path, monkeypatch):
    target = tmp_path / "big.bin"
    atomic_write_bytes(target, b"old")
    budget = [10]
    real_write = os.write

    def write_until_full(fd, data):
        if budget[0] <= 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        n = real_write(fd, bytes(memoryview(data)[: budget[0]]))
        budget[0] -= n
        return n

    monkeypatch.setattr(os, "write", write_until_full)
    with pytest.raises(DatasetError, match=r"no space left.*big\.bin"):
        atomic_write_bytes(target, b"x" * 1000)
    monkeypatch.undo()
    assert target.read_bytes() == b"old"
    assert _files(tmp_path) == ["big.bin"]


def test_missing_folder_is_a_dataset_error(tmp_path):
    with pytest.raises(DatasetError, match="nowhere"):
        atomic_write_bytes(tmp_path / "nowhere" / "f.bin", b"1")
