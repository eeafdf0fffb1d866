"""Shared test set-up.

The compiled kernels are loaded (compiled, on a cold cache) once per test process before
any test runs, so that tests which start ``coopmanip`` in a subprocess and wait for it
with a deadline (signals, exit codes, the networked runtime) find the numba cache warm
instead of racing a first compilation. With ``pytest -n 2`` each worker does this once.
"""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session", autouse=True)
def _compiled_kernels() -> None:
    from coopmanip.campaign.trial import warm_up

    warm_up()
