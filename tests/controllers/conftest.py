"""Load the bundled controllers' modules the way rcam-bench loads a plugin."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from rcam_bench.plugins.loader import load_controller

CONTROLLERS = Path(__file__).resolve().parents[2] / "controllers"


def controller_module(name: str):
    controller, _identity = load_controller(str(CONTROLLERS / f"{name}.py"))
    return sys.modules[type(controller).__module__]


@pytest.fixture(scope="session")
def classical_module():
    return controller_module("classical")


@pytest.fixture(scope="session")
def lqi_module():
    return controller_module("lqi")
