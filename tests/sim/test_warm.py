"""The warm-up's split of a cold compilation over two processes (``sim/warm.py``)."""

from __future__ import annotations

import inspect
import os
import subprocess
import sys

import pytest

from coopmanip.sim import warm


def test_every_listed_estimator_kernel_takes_as_many_arguments_as_listed():
    from coopmanip.estimation.robot import step_kernels

    kernels = step_kernels()
    assert len({k for k, _ in kernels}) == len(kernels)  # each once
    for kernel, sig in kernels:
        params = inspect.signature(getattr(kernel, "py_func", kernel)).parameters
        assert len(params) == len(sig), kernel


def test_the_estimator_step_calls_every_listed_kernel():
    """A kernel the step no longer calls would be compiled by the helper for nothing."""
    import coopmanip.estimation.robot as robot
    import coopmanip.estimation.stages as stages

    called = robot.__dict__ | stages.__dict__
    for kernel, _ in robot.step_kernels():
        name = kernel.__name__
        assert called.get(name) is kernel, name
        users = [m for m in (robot, stages) if f"{name}(" in inspect.getsource(m)]
        assert users, f"{name} is listed but not called"


def test_a_kernel_compiled_for_other_types_than_listed_is_reported(monkeypatch):
    class Kernel:
        __name__ = "probe"

        def __init__(self, keys):
            self.overloads = dict.fromkeys(keys)

    import coopmanip.estimation.robot as robot

    listed = ("f8", "i8")
    monkeypatch.setattr(
        robot,
        "step_kernels",
        lambda: [(Kernel([listed]), listed), (Kernel([]), listed), (Kernel([("f8",)]), listed)],
    )
    assert warm.stale_estimator_kernels() == ["probe('f8',)"]


def test_this_process_found_the_loop_in_the_cache_and_an_empty_cache_does_not(tmp_path):
    from coopmanip.sim.loops import loop_is_cached

    assert loop_is_cached()  # conftest's warm-up ran the loop
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    code = "from coopmanip.sim.loops import loop_is_cached; print(loop_is_cached())"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == "False", out.stderr


@pytest.mark.parametrize("cold", [True, False])
def test_the_helper_runs_only_on_a_cold_cache_and_is_stopped_with_the_block(monkeypatch, cold):
    started: list[subprocess.Popen] = []
    real_popen = subprocess.Popen

    def popen(args, **kw):
        # the helper's command, with a body that outlives the block unless stopped
        proc = real_popen([sys.executable, "-c", "import time; time.sleep(60)"], **kw)
        started.append(proc)
        assert "compile_estimator_kernels" in args[-1] and "reverse=True" in args[-1]
        return proc

    import coopmanip.sim.loops as loops

    monkeypatch.setattr(loops, "loop_is_cached", lambda: not cold)
    monkeypatch.setattr(warm.subprocess, "Popen", popen)
    with warm.compile_helper():
        if cold:
            assert started and started[0].poll() is None  # running beside the block
    assert len(started) == (1 if cold else 0)
    if cold:
        assert started[0].returncode is not None  # stopped and reaped
    with warm.compile_helper(enabled=False):
        pass
    assert len(started) == (1 if cold else 0)


@pytest.mark.parametrize("partial", [True, False])
def test_coopmanip_run_starts_the_helper_only_for_a_team_with_the_estimator(
    monkeypatch, tmp_path, partial
):
    # a team without the estimator runs a loop without its code: no kernel of it to compile
    import contextlib

    from coopmanip import cli

    asked: list[bool] = []

    @contextlib.contextmanager
    def helper(enabled: bool = True, *, cold=None):
        asked.append(enabled)
        yield

    monkeypatch.setattr(warm, "compile_helper", helper)
    over = ["--set", "duration=0.01"] + (["--set", 'controller.type="partial"'] if partial else [])
    out = str(tmp_path / "r")
    assert cli.main(["run", "paper-n4", *over, "--out", out, "--no-plots", "-q"]) == 0
    assert asked == [not partial]
