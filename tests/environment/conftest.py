"""Every environment test runs on both backends (numpy, the
reference, and numba, the compiled default): trim, linearisation and
simulation all call the kernels through rcam_bench.model.backend."""

from __future__ import annotations

import pytest

from rcam_bench.model import backend


@pytest.fixture(autouse=True, params=["numpy", "numba"])
def plant_backend(request):
    with backend.use(request.param) as name:
        yield name
