"""Solved trims kept in the user cache: a trim read back is the solve's bytes,
only what is new is solved, and an entry that is not an equilibrium is
solved again, whoever wrote it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rcam_bench import cache as docs
from rcam_bench.model import backend
from rcam_bench.model import trim as T

FIELDS = ("state", "controls", "outputs", "residual", "ground_speed", "crab_angle")


@pytest.fixture
def solves(tmp_path, monkeypatch):
    """An empty user cache, a fresh trim cache in this process, and the aircraft each solve was asked for."""
    monkeypatch.setenv("RCAM_BENCH_CACHE", str(tmp_path))
    monkeypatch.setattr(T, "_TRIMS", T._TrimCache())
    asked = []
    solve = T._solve

    def counted(z0, args):
        asked.append(z0.shape[1])
        return solve(z0, args)

    monkeypatch.setattr(T, "_solve", counted)
    return asked


def _batch(VA):
    """Aircraft that exercise every part of a trim: a mass and cg corner, a wind, a turn, an engine out."""
    VA = np.asarray(VA, float)
    n = VA.size
    return T.trim(VA, np.full(n, -3.0 * np.pi / 180), mass=np.linspace(100e3, 150e3, n), xcg=np.linspace(0.15, 0.31, n),
                  wind_e=(np.full(n, 5.0), np.full(n, -8.0), np.zeros(n)), turn_rate=np.full(n, 0.01),
                  failed_engine=np.arange(n) % 2, lateral="zero_bank")


def _equal(a, b):
    for name in FIELDS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def _document(user_cache):
    (path,) = (user_cache / "trim").glob("*.json")
    return path, json.loads(path.read_text())


def test_a_trim_from_the_cache_is_the_solve_bit_for_bit_and_solves_nothing(solves):
    first = _batch([70.0, 80.0, 90.0])
    assert sum(solves) > 0
    solves.clear()
    T._TRIMS.entries = None  # as a new process: read from the file
    again = _batch([70.0, 80.0, 90.0])
    assert solves == []
    _equal(first, again)
    assert again.residual.max() < 1e-10  # an equilibrium, checked against the equations


def test_only_the_new_aircraft_are_solved_and_the_batch_equals_a_cold_one(solves, tmp_path, monkeypatch):
    masses = np.array([100e3, 110e3, 120e3])
    first = T.trim(np.array([70.0, 75.0, 80.0]), 0.0, mass=masses)
    solves.clear()
    part = T.trim(np.array([70.0, 77.0, 80.0]), 0.0, mass=masses)  # the middle aircraft is new
    assert solves == [1]
    assert np.array_equal(part.controls[:, [0, 2]], first.controls[:, [0, 2]])
    monkeypatch.setenv("RCAM_BENCH_CACHE", str(tmp_path / "cold"))
    monkeypatch.setattr(T, "_TRIMS", T._TrimCache())
    _equal(part, T.trim(np.array([70.0, 77.0, 80.0]), 0.0, mass=masses))


@pytest.mark.parametrize("damage", ["not an equilibrium", "not numbers", "short", "a residual of NaN", "a dict"])
def test_an_entry_that_is_not_an_equilibrium_is_solved_again(solves, tmp_path, damage):
    good = T.trim(np.array([80.0]), 0.0)
    path, doc = _document(tmp_path)
    (key,) = doc["payload"]
    z = np.frombuffer(bytes.fromhex(doc["payload"][key][0]), dtype="<f8").copy()
    if damage == "not an equilibrium":
        z[6] += 1e-3  # the tailplane, a thousandth of a radian off
        doc["payload"][key][0] = z.tobytes().hex()
    elif damage == "not numbers":
        doc["payload"][key][0] = "zz"
    elif damage == "a residual of NaN":
        doc["payload"][key][1] = float("nan")
    elif damage == "a dict":
        doc["payload"][key] = {"z": doc["payload"][key][0]}
    else:
        doc["payload"][key][0] = z[:4].tobytes().hex()
    # A well-formed document (its sha256 matches): what a careless or hostile writer of the cache could leave.
    docs.store("trim", path.stem, doc["payload"])
    T._TRIMS.entries = None
    solves.clear()
    again = T.trim(np.array([80.0]), 0.0)
    assert solves == [1]
    _equal(good, again)


def test_each_backend_reads_only_its_own_solves(solves):
    if not backend._numba_usable():
        pytest.skip("numba is not installed")
    with backend.use("numba"):
        T.trim(np.array([80.0]), 0.0)
    solves.clear()
    with backend.use("numpy"):
        T.trim(np.array([80.0]), 0.0)  # its residuals differ in their last bits: a solve of its own
    assert solves == [1]
    solves.clear()
    with backend.use("numpy"):
        T.trim(np.array([80.0]), 0.0)
    assert solves == []


def test_infeasible_trims_are_not_kept(solves, tmp_path):
    with pytest.raises(T.TrimInfeasibleError):
        T.trim(np.array([79.0]), 0.0, failed_engine=1, lateral="zero_rudder")
    assert not list((tmp_path / "trim").glob("*.json"))
