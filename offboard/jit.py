"""Compilation of the hot scalar kernels (controller tick, physics step) with numba.

`njit(fn)` compiles a plain-Python function of floats, tuples and numpy arrays to machine code at its first call
and caches the machine code on disk, so later processes load it in a fraction of a second instead of compiling
again (several seconds). The same source runs uncompiled when numba is not importable or with NUMBA_DISABLE_JIT=1
(numba's own switch, e.g. for a debugger or coverage): the results are the same to rounding, only slower. Kernels
keep Python semantics (numba's default error model: a division by zero raises ZeroDivisionError in both modes).

The cache: numba checks only the source file of the function it loads, so a kernel that calls a kernel in another
file would keep running stale machine code after that other file changed. The cache therefore lives in a folder
named by a hash of the contents of every source file of the package that defines kernels:
`$NUMBA_CACHE_DIR` (or `~/.cache/offboard-smcdo/numba`) `/<hash>/`. Any edit to a kernel file starts a fresh
cache; old folders are never read again (delete them at will).
"""
from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path
from typing import Callable, TypeVar

try:
    import numba
except ImportError:  # pragma: no cover - numba is a declared dependency; this keeps the package usable without it
    numba = None

F = TypeVar("F", bound=Callable)

COMPILED = numba is not None and not numba.config.DISABLE_JIT
PACKAGE_ROOTS = (Path(__file__).resolve().parent, Path(__file__).resolve().parent.parent / "mock_autopilot")


def kernel_sources_hash(roots=PACKAGE_ROOTS) -> str:
    """sha1 over (relative path, contents) of every .py file under `roots` that uses njit."""
    h = hashlib.sha1()
    for root in roots:
        if not root.is_dir():
            continue
        for path in sorted(root.rglob("*.py")):
            data = path.read_bytes()
            if b"njit" in data:
                h.update(f"{root.name}/{path.relative_to(root)}\0".encode())
                h.update(data)
    return h.hexdigest()[:16]


def cache_dir() -> str:
    """The folder of this source version's compiled kernels (created if missing; a temporary one if the user's
    cache folder is not writable)."""
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "offboard-smcdo",
        "numba")
    path = os.path.join(base, kernel_sources_hash())
    try:
        os.makedirs(path, exist_ok=True)
        if not os.access(path, os.W_OK):
            raise OSError(path)
    except OSError:
        path = os.path.join(tempfile.gettempdir(), f"offboard-smcdo-numba-{os.getuid()}", kernel_sources_hash())
        os.makedirs(path, exist_ok=True)
    return path


if COMPILED:
    numba.config.CACHE_DIR = cache_dir()


def njit(fn: F) -> F:
    """`fn` compiled (nopython, cached on disk), or `fn` itself where numba is unavailable or disabled."""
    if numba is None:
        return fn
    try:
        return numba.njit(cache=True)(fn)
    except RuntimeError:          # no usable cache location (e.g. code without a file): compile per process
        return numba.njit(fn)
