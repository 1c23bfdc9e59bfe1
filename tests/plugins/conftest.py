from pathlib import Path

import pytest

HOSTILE = Path(__file__).parent / "hostile"


@pytest.fixture
def hostile():
    """Path of a hostile plugin file by stem: hostile("raises")."""
    return lambda stem: str(HOSTILE / f"{stem}.py")
