"""The converted-model cache stays bounded: least recently used weights' entries go first, never the one in use."""

import os
import time

import pytest

from trailnav.deploy.cache import cached
from trailnav.errors import BadInputError


def _build(nbytes):
    def build(folder):
        (folder / "model.onnx").write_bytes(b"x" * nbytes)
    return build


def test_least_recently_used_entries_are_pruned_past_the_limit(tmp_path, monkeypatch):
    monkeypatch.setenv("TRAILNAV_CACHE_MAX_MB", str(2.5 * 100_000 / 1024 / 1024))  # room for two 100 kB entries
    built = []

    def build(folder):
        built.append(folder)
        _build(100_000)(folder)

    for digest in ("aaa", "bbb"):
        cached(digest, "onnx", "model.onnx", build, root=tmp_path)
    os.utime(tmp_path / "aaa", (time.time() - 60, time.time() - 60))
    os.utime(tmp_path / "bbb", (time.time() - 30, time.time() - 30))
    cached("aaa", "onnx", "model.onnx", build, root=tmp_path)  # a hit: aaa is now the most recently used
    assert len(built) == 2
    cached("ccc", "onnx", "model.onnx", build, root=tmp_path)  # over the limit: bbb (least recent) goes
    assert sorted(p.name for p in tmp_path.iterdir()) == ["aaa", "ccc"]
    # an entry bigger than the whole limit is still kept while it is the one in use
    monkeypatch.setenv("TRAILNAV_CACHE_MAX_MB", "0.01")
    path = cached("ddd", "onnx", "model.onnx", _build(100_000), root=tmp_path)
    assert path.is_file() and sorted(p.name for p in tmp_path.iterdir()) == ["ddd"]


@pytest.mark.parametrize("limit", ["lots", "nan", "-5"])
def test_a_bad_cache_limit_is_a_clear_error(tmp_path, monkeypatch, limit):
    monkeypatch.setenv("TRAILNAV_CACHE_MAX_MB", limit)
    with pytest.raises(BadInputError, match="TRAILNAV_CACHE_MAX_MB"):
        cached("aaa", "onnx", "model.onnx", _build(10), root=tmp_path)
    assert not (tmp_path / "aaa").exists()  # refused before converting anything


def test_an_infinite_cache_limit_keeps_everything(tmp_path, monkeypatch):
    monkeypatch.setenv("TRAILNAV_CACHE_MAX_MB", "inf")  # was an OverflowError
    for digest in ("aaa", "bbb", "ccc"):
        cached(digest, "onnx", "model.onnx", _build(100_000), root=tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["aaa", "bbb", "ccc"]


def test_a_killed_builds_temporary_folder_is_removed_by_the_next_build_of_its_kind(tmp_path):
    from trailnav.deploy.cache import STALE_BUILD_S

    entry = tmp_path / "eee"
    (entry / ".openvino-killed").mkdir(parents=True)  # what a SIGKILL mid-build leaves
    (entry / ".openvino-killed" / "model.bin").write_bytes(b"x" * 1000)
    old = time.time() - STALE_BUILD_S - 60
    os.utime(entry / ".openvino-killed", (old, old))
    (entry / ".openvino-building").mkdir()  # another process's build, still going
    (entry / ".onnx-other").mkdir()  # another kind's
    os.utime(entry / ".onnx-other", (old, old))
    cached("eee", "openvino", "model.xml", lambda folder: (folder / "model.xml").write_text("<net/>"), root=tmp_path)
    assert sorted(p.name for p in entry.iterdir()) == [".onnx-other", ".openvino-building", "openvino"]
