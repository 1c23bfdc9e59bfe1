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


@pytest.mark.parametrize("damage", ["truncated", "tampered", "other key", "not json"])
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
