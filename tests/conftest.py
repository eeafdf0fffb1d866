"""Shared test set-up. The shared builders (a synthetic run in the results schema, a
preset's spec, its engine run and its end-to-end run) are plain functions in
``tests/builders.py``, importable from any test file (``from builders import ...``).

The compiled kernels are loaded (compiled, on a cold cache) once per test process before
any test runs, so that tests which start ``coopmanip`` in a subprocess and wait for it
with a deadline (signals, exit codes, the networked runtime) find the numba cache warm
instead of racing a first compilation. With ``pytest -n 2`` each worker does this once
(``make test`` compiles before the workers start, so they only load).

Tests marked ``@pytest.mark.slow(seconds)`` run first, longest first: ``pytest -n auto``
hands the first quarter of the tests out round robin, so the long ones are spread over
the workers from the start instead of one of them ending the run alone. ``seconds`` is a
rough wall time on 2 busy cores, used only for this order.

Each test process freezes the garbage collector's objects when the session ends, as the
``coopmanip`` program does (``cli.console``): the interpreter's final collection over
what numba and matplotlib leave costs about half a second per process otherwise.

Hypothesis runs without its per-example deadline: a deadline is a timing assertion, and
on a shared machine the first example of a property also pays for a kernel's compilation.
"""

from __future__ import annotations

import signal

import pytest
from hypothesis import settings

settings.register_profile("coopmanip", deadline=None)
settings.load_profile("coopmanip")


def _slow_seconds(item: pytest.Item) -> float:
    mark = item.get_closest_marker("slow")
    if mark is None:
        return 0.0
    return float(mark.args[0]) if mark.args else 1.0


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    items.sort(key=lambda item: -_slow_seconds(item))  # stable: file order otherwise


@pytest.fixture(scope="session", autouse=True)
def _compiled_kernels() -> None:
    from coopmanip.campaign.trial import warm_up

    warm_up()


_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


@pytest.fixture(scope="session", autouse=True)
def _ctrl_c_raises():
    """Ctrl-C raises KeyboardInterrupt in the test process, as in a ``coopmanip`` started
    from a terminal, even when the suite was started with SIGINT ignored (a background job
    of a non-interactive shell, ``nohup``): the tests of interrupt handling raise SIGINT
    in this process and would otherwise see nothing happen."""
    old = signal.getsignal(signal.SIGINT)
    if old is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


@pytest.fixture(autouse=True)
def _signal_handlers_restored(_ctrl_c_raises):
    """Every test leaves this process's interrupt handlers as it found them: a test that
    left SIGINT ignored or held would make a later test of Ctrl-C handling (in the same
    worker) fail for a reason of its own. Such a test errors here, naming the signal."""
    before = {sig: signal.getsignal(sig) for sig in _SIGNALS}
    yield
    changed = [sig.name for sig in _SIGNALS if signal.getsignal(sig) is not before[sig]]
    for sig in _SIGNALS:
        signal.signal(sig, before[sig])
    if changed:
        pytest.fail(f"the test left the handler of {', '.join(changed)} changed")


def pytest_unconfigure(config: pytest.Config) -> None:
    import gc

    gc.freeze()
