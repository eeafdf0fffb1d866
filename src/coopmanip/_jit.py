"""One place for the numba decorator settings used by every compiled kernel.

All kernels are written so that ``NUMBA_DISABLE_JIT=1`` runs them as plain Python (for
debugging with pdb or coverage); with the JIT on they are compiled once and cached on disk.

numba's on-disk cache is keyed on each function's own source file, not on the files of
the functions it calls, so a kernel that calls into an edited module would silently keep
the old code. We therefore key the whole cache directory on a hash of the package's
sources: any edit anywhere compiles afresh (once), and stale machine code is never loaded.
Set ``NUMBA_CACHE_DIR`` to choose the location yourself.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import os
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numba

__all__ = [
    "is_cached",
    "njit",
    "njit_inline",
    "njit_inline_in_loop",
    "compiling_the_loop",
    "CACHE_DIR",
    "FixedTypesCall",
]


def _source_hash() -> str:
    root = Path(__file__).resolve().parent
    h = hashlib.sha1(numba.__version__.encode())
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


#: how many source versions' compiled code to keep in the default cache location
KEEP_VERSIONS = 6


def _cache_dir() -> str:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "coopmanip"
    here = base / f"numba-{_source_hash()}"
    if not here.is_dir():
        _prune(base)
    return str(here)


def _prune(base: Path) -> None:
    """Remove the compiled code of all but the newest source versions (an edit-heavy
    checkout would otherwise grow the cache by a few MB per edit)."""
    import shutil

    try:
        old = sorted(base.glob("numba-*"), key=lambda p: p.stat().st_mtime, reverse=True)
        for p in old[KEEP_VERSIONS - 1 :]:
            shutil.rmtree(p, ignore_errors=True)
    except OSError:  # a read-only or racing cache is not worth failing an import for
        pass


CACHE_DIR = _cache_dir()
numba.config.CACHE_DIR = CACHE_DIR

#: Decorator for every kernel: nopython, cached on disk. Of numba's ``fastmath`` flags
#: only ``contract``: LLVM may fuse a product and a sum into one fused multiply-add (one
#: rounding instead of two, where the CPU has the instruction); no flag that assumes no
#: NaN or infinity (the estimator marks what it lacks with NaN) or that reorders sums. A
#: run is reproducible bit for bit on one machine; between CPUs with and without FMA,
#: results differ at round-off (paper-n10's two-phase run: 4e-13 relative after 200 s).
#: The fusion made the full pipeline about 8 % faster and the partial law about 4 %
#: (benchmarks/HISTORY.md).
#: ``error_model="numpy"``: division by zero gives inf/nan instead of raising, so no
#: exception paths in hot loops. ``_nrt=False``: kernels never allocate, so numba's
#: reference counting is turned off; with it on, array views and calls inside branches
#: cost ~100 ns each in refcount traffic (measured: robot step 7 ns vs 180 ns per robot).
_SETTINGS: dict[str, Any] = dict(
    cache=True, nogil=True, error_model="numpy", _nrt=False, fastmath={"contract"}
)
njit = numba.njit(**_SETTINGS)

#: The same settings for small kernels called from other kernels: numba inlines them at
#: its IR level into every compiled caller (``inline="always"``), so a call costs nothing
#: beyond its arithmetic. numba's own calls between compiled functions pass every array
#: as its exploded descriptor and check a status after the call; measured on the
#: partial-law robot step: 72 -> 36 ns per robot-step for ``robot_step`` inlined into
#: the team loop. Called from Python, such a kernel is an ordinary compiled function.
njit_inline = numba.njit(**_SETTINGS, inline="always")


def is_cached(kernel: Any) -> bool:
    """Whether the numba cache holds compiled code of ``kernel`` (a dispatcher of this
    module's decorators) for this package's sources; True under ``NUMBA_DISABLE_JIT=1``
    (nothing to compile)."""
    cache = getattr(kernel, "_cache", None)
    if cache is None:
        return True
    try:
        return bool(cache._cache_file._load_index())
    except Exception:  # noqa: BLE001 - numba's internals moved: assume a cold cache
        return False


#: > 0 while the engine's compiled loop is being called (and so compiled, on its first call)
_IN_LOOP = [0]
#: for each such call, the ids of the Python functions of the kernels its loop leaves out
_OUTSIDE: list[frozenset[int]] = []


class _InlineCopy:
    """Stands in for the ``copy`` module inside ``numba.core.inline_closurecall``, whose
    only use of it is to deep-copy, block by block, the IR of a kernel it inlines.

    Each block's variables refer to the function's scope, whose variable map holds every
    variable of the function, so numba's deep copy of one block also deep-copied all of
    them (and each of their locations): an inlined kernel of B blocks and V variables
    cost B x V copies. That was about two thirds of the compilation of the engine's loop,
    which inlines the robot, estimator, network and sensor steps. Here a block's scope is
    copied with a new variable map holding the same variables (the inliner reads only their
    names and locations, defines new ones in the copy, and then moves the blocks to the
    caller's scope); everything else is deep-copied as numba does.
    """

    def __getattr__(self, name: str) -> Any:
        return getattr(copy, name)

    @staticmethod
    def deepcopy(x: Any, memo: dict | None = None) -> Any:
        from numba.core import ir

        if memo is None and isinstance(x, ir.Block) and isinstance(x.scope, ir.Scope):
            scope = copy.copy(x.scope)
            scope.localvars = copy.copy(x.scope.localvars)
            scope.localvars._con = dict(x.scope.localvars._con)
            scope.redefined = copy.copy(x.scope.redefined)
            scope.var_redefinitions = copy.deepcopy(x.scope.var_redefinitions)
            memo = {id(x.scope): scope}
            memo[id(memo)] = [x.scope]  # (deepcopy's keep-alive list)
        return copy.deepcopy(x, memo)


def _cheap_scope_copies_when_inlining() -> None:
    try:
        from numba.core import inline_closurecall, ir
    except ImportError:  # numba's internals moved: compile the slow way
        return
    expected = ("localvars", "redefined", "var_redefinitions")
    probe = ir.Scope(None, ir.Loc("", 0))
    if (
        getattr(inline_closurecall, "copy", None) is copy
        and all(hasattr(probe, a) for a in expected)
        and hasattr(probe.localvars, "_con")
    ):
        setattr(inline_closurecall, "copy", _InlineCopy())  # noqa: B010 - a module attribute


_cheap_scope_copies_when_inlining()


@contextlib.contextmanager
def compiling_the_loop(outside: Iterable[Any] = ()) -> Iterator[None]:
    """Around a call of the engine's compiled loop: a first call compiles it, and the
    :data:`njit_inline_in_loop` kernels are then inlined into it, but for those in
    ``outside`` (kernels on paths the loop's constants exclude): they stay ordinary calls,
    which numba removes with their path before it types the loop, so it never inlines
    nor compiles them (for the estimator's step, about 5 s of a cold compilation)."""
    _IN_LOOP[0] += 1
    _OUTSIDE.append(frozenset(id(getattr(k, "py_func", k)) for k in outside))
    try:
        yield
    finally:
        _OUTSIDE.pop()
        _IN_LOOP[0] -= 1


def _into_the_loop(expr: Any, caller_ir: Any, callee_ir: Any) -> bool:  # noqa: ARG001
    """numba's inlining cost model for :data:`njit_inline_in_loop` (consulted while a
    caller is compiled): inline while the engine's loop is compiled, unless the loop
    leaves the kernel out (:func:`compiling_the_loop`); else an ordinary call."""
    return _IN_LOOP[0] > 0 and id(callee_ir.func_id.func) not in _OUTSIDE[-1]


#: For a large kernel on the hot path (the estimator's step, the robot's step): inlined
#: into the engine's compiled loop (``sim.loops``, compiled inside
#: :func:`compiling_the_loop`), where the call would cost a few percent of a run; an
#: ordinary call from every other compiled entry point (the per-step entry point of other
#: physics backends, the standalone robot and team steps), which then share one
#: compilation of it per process instead of compiling it into each (for the estimator's
#: step that tripled their cold compilation; for the robot's step, measured: the
#: standalone robot and team steps took 4.3 s and about 4 s of a cold compilation of the
#: entry points, now 1.4 s together). Only where the kernel's machine code sits differs:
#: the arithmetic is the same.
njit_inline_in_loop = numba.njit(**_SETTINGS, inline=_into_the_loop)


class FixedTypesCall:
    """Calls a compiled kernel from Python, once per step, with arguments whose types never
    change between calls (the same arrays, dtypes and layouts; ints stay ints).

    numba's dispatcher finds the types of every argument on every call before it picks
    the machine code; for a named tuple it does so in Python, field by field (measured:
    a named tuple of 8 arrays and 2 scalars costs twice the call of the same 10 values
    as separate arguments). The first call goes through the dispatcher (compiling or
    loading the kernel); later calls go straight to the entry point of the machine code
    for the first call's types (``Dispatcher.get_overload``), which converts each
    argument without checking its type. Under ``NUMBA_DISABLE_JIT=1`` (no dispatcher)
    it calls the plain function.
    """

    def __init__(self, kernel: Callable[..., Any]) -> None:
        self.kernel = kernel
        self._entry: Callable[..., Any] | None = None

    def __call__(self, *args: Any) -> Any:
        if self._entry is not None:
            return self._entry(*args)
        out = self.kernel(*args)
        get_overload = getattr(self.kernel, "get_overload", None)
        if get_overload is not None:
            try:
                self._entry = get_overload(tuple(numba.typeof(a) for a in args))
            except KeyError:  # the dispatcher converted an argument: keep dispatching
                pass
        return out
