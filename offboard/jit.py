"""Optional compilation of the hot scalar kernels (controller tick, physics step, batch loop) with numba.

Every kernel is plain Python decorated with `njit`. Whether a process compiles them is decided once, before the
first kernel module is imported: `configure(default)` (the commands call it first thing; `OFFBOARD_JIT=1` / `0`
in the environment overrides their default, and `OFFBOARD_JIT=1` also compiles in a script that never calls it).
Without it, and wherever numba is not installed (it is the optional extra `pip install ".[sim]"`), `njit` returns the
function itself and nothing imports numba: the flight, `--help`,
`check-config`, `fly --dry-run` and `report` never compile. Compiled or not, the results are the same to
rounding (numba's libm and FMA contraction may differ in the last bits); kernels keep Python semantics (numba's
default error model: a division by zero raises ZeroDivisionError in both modes). NUMBA_DISABLE_JIT=1 (numba's
own switch) also keeps everything uncompiled.

When compiling, the first compilation of a process says so on stderr before it starts, with an estimate, and
says every 10 s that it is still at it (numba's compile events), so no command is silent for long.

The cache: numba checks only the source file of the function it loads, so a kernel that calls a kernel in another
file would keep running stale machine code after that other file changed. The cache therefore lives in a folder
named by a hash of the contents of every source file of the package that defines kernels:
`$NUMBA_CACHE_DIR` (or `~/.cache/offboard-smcdo/numba`) `/<hash>/`, or a folder under the system's temporary
folder if that is not writable (a read-only home). Any edit to a kernel file starts a fresh cache; old folders
are never read again (delete them at will).
"""
from __future__ import annotations

import hashlib
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable, TypeVar

R = TypeVar("R")

PACKAGE_ROOTS = (Path(__file__).resolve().parent, Path(__file__).resolve().parent.parent / "mock_autopilot")
# a cold compile of every kernel (controller, filter, allocation, physics, log row, batch loop), measured on the
# 2-core x86_64 development machine under load ~1 (docs/performance.md); said before a compile starts
COMPILE_ESTIMATE_S = 60
PROGRESS_PERIOD_S = 10.0

COMPILED = False        # kernels made from now on are numba-compiled (set by configure / enable)
_frozen = False         # a kernel was made: the mode can no longer change in this process
_numba: Any = None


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


def _writable_dir(path: str) -> bool:
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK)


def cache_dir() -> str:
    """The folder of this source version's compiled kernels (created if missing; one under the temporary folder
    if the user's cache folder is not writable)."""
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "offboard-smcdo",
        "numba")
    path = os.path.join(base, kernel_sources_hash())
    if not _writable_dir(path):
        path = os.path.join(tempfile.gettempdir(), f"offboard-smcdo-numba-{os.getuid()}", kernel_sources_hash())
        os.makedirs(path, exist_ok=True)
    return path


def configure(default: bool | str) -> bool:
    """Decide for this process, before any kernel module is imported: compile if `default` is True, or if it is
    "cached" and this source version's kernels are already in the cache (loading them takes about a second,
    compiling them tens of seconds); OFFBOARD_JIT overrides ('1' compile, '0' do not). Returns whether kernels
    will be compiled."""
    env = os.environ.get("OFFBOARD_JIT", "").strip()
    if env in ("0", "1"):
        want = env == "1"
    elif default == "cached":
        want = is_cached()
    else:
        want = bool(default)
    return enable() if want else COMPILED


def is_cached() -> bool:
    """numba is installed and the cache folder of this source version holds compiled kernels."""
    import importlib.util
    if importlib.util.find_spec("numba") is None:
        return False
    try:
        return any(name.endswith(".nbi") for name in os.listdir(cache_dir()))
    except OSError:
        return False


def enable() -> bool:
    """Compile the kernels made from now on, if numba is installed and not disabled. Too late (a kernel was
    already made uncompiled) or without numba: stays uncompiled. Returns whether kernels will be compiled."""
    global COMPILED, _numba
    if COMPILED or _frozen:
        return COMPILED
    try:
        import numba
    except ImportError:
        return False
    config: Any = numba.config
    if config.DISABLE_JIT:
        return False
    config.CACHE_DIR = cache_dir()
    _numba = numba
    _Announcer.install(numba)
    COMPILED = True
    return True


def njit(fn: Callable[..., R]) -> Callable[..., R]:
    """`fn` compiled (nopython, cached on disk) if this process compiles, else `fn` itself."""
    global _frozen
    if not _frozen and not COMPILED and os.environ.get("OFFBOARD_JIT", "").strip() == "1":
        enable()                  # a script that did not call configure (e.g. a benchmark) asked by environment
    _frozen = True
    if not COMPILED:
        return fn
    try:
        return _numba.njit(cache=True)(fn)
    except RuntimeError:          # no usable cache location (e.g. code without a file): compile per process
        return _numba.njit(fn)


class _Announcer:
    """Says on stderr that kernels are being compiled (the first time in a process, with the estimate) and, every
    PROGRESS_PERIOD_S while a compilation lasts, that it still is. Loading from the cache says nothing."""

    def __init__(self) -> None:
        self.depth = 0
        self.kernels = 0
        self.t0 = 0.0
        self.announced = False
        self.lock = threading.Lock()
        self.busy = threading.Event()

    @classmethod
    def install(cls, numba) -> None:
        from numba.core import event
        self = cls()
        event.register("numba:compile", _Listener(self, event))
        threading.Thread(target=self._progress, name="jit-progress", daemon=True).start()

    def start(self) -> None:
        with self.lock:
            if not self.announced:
                self.announced = True
                self.t0 = time.monotonic()
                print(f"offboard: compiling the simulation kernels (numba, once per source version; about "
                      f"{COMPILE_ESTIMATE_S} s, cached in {_numba.config.CACHE_DIR}) ...", file=sys.stderr,
                      flush=True)
            self.depth += 1
            self.busy.set()

    def end(self) -> None:
        with self.lock:
            self.depth -= 1
            self.kernels += 1
            if self.depth == 0:
                self.busy.clear()

    def _progress(self) -> None:
        while True:
            self.busy.wait()
            time.sleep(PROGRESS_PERIOD_S)
            if self.busy.is_set():
                print(f"offboard: still compiling ({self.kernels} kernels done, "
                      f"{time.monotonic() - self.t0:.0f} s)", file=sys.stderr, flush=True)


def _Listener(announcer: _Announcer, event):
    class Listener(event.Listener):
        def on_start(self, ev) -> None:
            announcer.start()

        def on_end(self, ev) -> None:
            announcer.end()
    return Listener()
