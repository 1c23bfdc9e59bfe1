"""The report's cached open-loop analysis: used only when its key and content
check out; stale, corrupt or tampered files are recomputed, never trusted."""

from __future__ import annotations

import json

import pytest

from rcam_bench.analysis import cache


@pytest.fixture
def user_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RCAM_BENCH_CACHE", str(tmp_path))
    return tmp_path


def counting(value):
    calls = []

    def compute():
        calls.append(1)
        return value

    return compute, calls


def test_computed_once_then_read_back(user_cache):
    compute, calls = counting({"speeds": [61.2, 70.0]})
    first, hit1 = cache.cached([[80.0, 120000.0]], compute)
    second, hit2 = cache.cached([[80.0, 120000.0]], compute)
    assert (hit1, hit2) == (False, True) and len(calls) == 1
    assert first == second == {"speeds": [61.2, 70.0]}


@pytest.mark.parametrize("damage", ["truncated", "tampered", "other key", "not json", "nested too deep"])
def test_a_damaged_cache_is_recomputed(user_cache, damage):
    compute, calls = counting({"vmc": 57.0})
    cache.cached([[70.0, 120000.0]], compute)
    (path,) = (user_cache / "analysis").glob("*.json")
    text = path.read_text()
    if damage == "truncated":
        path.write_text(text[: len(text) // 2])
    elif damage == "tampered":  # the payload changed, its sha256 not
        doc = json.loads(text)
        doc["payload"]["vmc"] = 1.0
        path.write_text(json.dumps(doc))
    elif damage == "other key":
        doc = json.loads(text)
        doc["key"] = "0" * 32
        path.write_text(json.dumps(doc))
    elif damage == "nested too deep":  # past json's recursion: its RecursionError, not a ValueError
        path.write_text("[" * 50_000 + "]" * 50_000)
    else:
        path.write_bytes(b"\x00\xff" * 10)
    value, hit = cache.cached([[70.0, 120000.0]], compute)
    assert not hit and value == {"vmc": 57.0} and len(calls) == 2
    assert cache.load(cache.cache_key([[70.0, 120000.0]])) == {"vmc": 57.0}  # rewritten whole


def test_the_key_follows_the_version_and_the_conditions(user_cache, monkeypatch):
    k80, k70 = cache.cache_key([[80.0, 120000.0]]), cache.cache_key([[70.0, 120000.0]])
    assert k80 != k70
    monkeypatch.setattr(cache, "package_version", lambda: "99.0")
    assert cache.cache_key([[80.0, 120000.0]]) != k80


def test_an_unwritable_cache_still_gives_the_analysis(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("RCAM_BENCH_CACHE", str(blocker))  # a file where the folder should be
    compute, calls = counting([1, 2])
    assert cache.cached([[80.0, 1.0]], compute) == ([1, 2], False)


def test_entries_of_other_sources_unused_for_a_month_are_removed_when_a_new_one_is_written(user_cache):
    """Every change of the sources makes new keys: what they leave is removed once unused for a month; an
    entry read since (in use) and a recent one stay, and so do the compiled kernels' folder in use."""
    import os
    import time

    from rcam_bench import cache as docs
    from rcam_bench.model import backend

    month_ago = time.time() - backend.UNUSED_FOR - 3600
    old, read, recent = (docs.store("analysis", key, {"k": key}) for key in ("old", "read", "recent"))
    for path in (old, read):
        os.utime(path, (month_ago, month_ago))
    assert docs.load("analysis", "read") == {"k": "read"}  # a read marks it in use
    docs.store("analysis", "new", {"k": "new"})
    assert sorted(p.stem for p in (user_cache / "analysis").glob("*.json")) == ["new", "read", "recent"]
    # The compiled kernels: a folder per version of their sources, its probe touched by each process using it.
    stale = user_cache / "numba" / "0123456789abcdef"
    stale.mkdir(parents=True)
    (stale / ".writable").write_text("")
    os.utime(stale / ".writable", (month_ago, month_ago))
    in_use = user_cache / "numba" / "fedcba9876543210"
    in_use.mkdir()
    (in_use / ".writable").write_text("")
    backend.remove_unused((user_cache / "numba").iterdir(), None,
                          used_at=lambda p: (p / ".writable").stat().st_mtime)
    assert not stale.exists() and in_use.exists()
