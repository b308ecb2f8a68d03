"""Compilation of the hot scalar kernels (controller tick, physics step) with numba.

`njit(fn)` compiles a plain-Python function of floats, tuples and numpy arrays to machine code at its first call
and caches the result on disk beside the module (`__pycache__`), so later processes load it in milliseconds. The
same source runs uncompiled when numba is not importable or with NUMBA_DISABLE_JIT=1 (numba's own switch, e.g. for
a debugger or coverage): the results are the same to rounding, only slower. Kernels keep Python semantics
(numba's default error model: a division by zero raises ZeroDivisionError in both modes).
"""
from __future__ import annotations

from typing import Callable, TypeVar

try:
    import numba
except ImportError:  # pragma: no cover - numba is a declared dependency; this keeps the package usable without it
    numba = None

F = TypeVar("F", bound=Callable)

COMPILED = numba is not None and not numba.config.DISABLE_JIT


def njit(fn: F) -> F:
    """`fn` compiled (nopython, cached on disk), or `fn` itself where numba is unavailable or disabled."""
    if numba is None:
        return fn
    try:
        return numba.njit(cache=True)(fn)
    except RuntimeError:          # no writable cache location (e.g. code without a file): compile per process
        return numba.njit(fn)
