"""``_jit._InlineCopy``: numba's inliner copies an inlined kernel's IR the cheap way, and
the copy is the one numba's own deep copy makes."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from coopmanip import _jit
from coopmanip._jit import njit, njit_inline

numba_ir = pytest.importorskip("numba.core.ir")
inline_closurecall = pytest.importorskip("numba.core.inline_closurecall")
compiler = pytest.importorskip("numba.core.compiler")


def _branchy(x, n):
    acc = 0.0
    for i in range(n):
        if x[i] > 0.5:
            acc += x[i] * 2.0
        elif x[i] < -0.5:
            acc -= x[i]
        else:
            acc += 1.0
    return acc


def test_the_inliner_uses_the_cheap_copy():
    assert isinstance(inline_closurecall.copy, _jit._InlineCopy)
    assert inline_closurecall.copy.deepcopy is not copy.deepcopy


def test_a_block_copy_equals_numbas_deep_copy_and_shares_nothing_it_mutates():
    func_ir = compiler.run_frontend(_branchy)
    assert len(func_ir.blocks) > 3
    for block in func_ir.blocks.values():
        ours = _jit._InlineCopy.deepcopy(block)
        stock = copy.deepcopy(block)
        assert [str(s) for s in ours.body] == [str(s) for s in stock.body]
        assert ours.loc == block.loc
        assert all(a is not b for a, b in zip(ours.body, block.body, strict=True))
        # a new scope with its own variable map, holding the same names
        assert ours.scope is not block.scope
        assert ours.scope.localvars._con is not block.scope.localvars._con
        assert set(ours.scope.localvars._con) == set(block.scope.localvars._con)
        # every variable in the copied statements refers to the copied scope
        for stmt in ours.body:
            for v in stmt.list_vars():
                assert v.scope is ours.scope
        # defining a variable in the copy leaves the original untouched
        ours.scope.redefine("x", ours.loc)
        assert "x.1" in ours.scope.localvars._con
        assert "x.1" not in block.scope.localvars._con


@njit_inline
def _inner(a, b):
    if a > b:
        return a - b
    return (b - a) * 0.5


@njit_inline
def _middle(x, i):
    return _inner(x[i], x[i - 1]) + _inner(x[i - 1], 0.25)


@njit
def _outer(x):
    s = 0.0
    for i in range(1, x.shape[0]):
        s += _middle(x, i) * _inner(x[i], 0.0)
    return s


def test_kernels_inlined_through_the_cheap_copy_compute_what_python_does():
    x = np.random.default_rng(3).normal(size=257)

    def py_middle(x, i):  # the same arithmetic in plain Python
        return _inner.py_func(x[i], x[i - 1]) + _inner.py_func(x[i - 1], 0.25)

    s = 0.0
    for i in range(1, x.shape[0]):
        s += py_middle(x, i) * _inner.py_func(x[i], 0.0)
    assert _outer(x) == s
