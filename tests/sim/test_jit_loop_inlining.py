"""``_jit.compiling_the_loop``: the :data:`_jit.njit_inline_in_loop` kernels are inlined into
the loop compiled inside it, except those it is told the loop leaves out (``outside``),
which stay ordinary calls; and a path excluded by a constant of the loop is removed before
typing, so a kernel left out on it is never compiled."""

from __future__ import annotations

import os

import numba
import pytest

from coopmanip import _jit

pytestmark = pytest.mark.skipif(
    os.environ.get("NUMBA_DISABLE_JIT") == "1", reason="numba's inlining needs the JIT"
)


def _kernels():
    """Fresh (uncached) kernels: ``inner`` inlined in the loop by ``_jit``'s cost model,
    called on the path a loop's constant ``flag`` selects."""

    @numba.njit
    def leaf(x):
        return 2.0 * x

    @numba.njit(inline=_jit._into_the_loop)
    def inner(x):
        return leaf(x) + 1.0

    @numba.njit(inline="always")
    def step(flag, x):
        if flag:
            return inner(x)
        return x

    def loop_with(flag):
        @numba.njit
        def loop(x):
            return step(flag, x)

        return loop

    return leaf, inner, loop_with


def test_inside_the_loop_the_kernel_is_inlined():
    leaf, inner, loop_with = _kernels()
    with _jit.compiling_the_loop():
        assert loop_with(True)(3.0) == 7.0
    assert not inner.overloads  # its code is in the loop: never compiled on its own
    assert leaf.overloads  # (what it calls is)


def test_a_kernel_the_loop_leaves_out_stays_an_ordinary_call():
    leaf, inner, loop_with = _kernels()
    with _jit.compiling_the_loop(outside=(inner,)):
        assert loop_with(True)(3.0) == 7.0
    assert inner.overloads  # called, not inlined


def test_on_a_path_the_loops_constant_excludes_it_is_never_compiled():
    leaf, inner, loop_with = _kernels()
    with _jit.compiling_the_loop(outside=(inner,)):
        assert loop_with(False)(3.0) == 3.0
    assert not inner.overloads and not leaf.overloads


def test_outside_the_loop_it_is_an_ordinary_call():
    leaf, inner, loop_with = _kernels()
    assert loop_with(True)(3.0) == 7.0
    assert inner.overloads
