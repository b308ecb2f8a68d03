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
file (or reads a constant from one: numba freezes globals into the machine code) would keep running stale machine
code after that other file changed. Each kernel module's kernels are therefore cached in a folder of their own,
named by the module and a hash of the contents of the module and of every package file it imports, directly or
through others (`module_closure`): `$NUMBA_CACHE_DIR` (or `~/.cache/offboard-smcdo/numba`)
`/<module>-<hash>/`, or the same under the system's temporary folder if that is not writable (a read-only home).
An edit starts fresh caches for the edited file and the kernel modules that import it; the others keep theirs
(docs/performance.md#compilation).
Old folders are never read again (delete them at will).
"""
from __future__ import annotations

import ast
import functools
import hashlib
import inspect
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable, Optional, TypeVar

R = TypeVar("R")

PACKAGE_ROOTS = (Path(__file__).resolve().parent, Path(__file__).resolve().parent.parent / "mock_autopilot")
# a cold compile of every kernel (controller, filter, allocation, physics, log row, batch loop), measured on the
# 2-core x86_64 development machine under load ~1 (docs/performance.md); said before a compile starts
COMPILE_ESTIMATE_S = 60
PROGRESS_PERIOD_S = 10.0

COMPILED = False        # kernels made from now on are numba-compiled (set by configure / enable)
_frozen = False         # a kernel was made: the mode can no longer change in this process
_numba: Any = None
_cache_dirs: dict[str, str] = {}    # kernel source file -> its cache folder, once per process


def _module_file(name: str, roots: tuple[Path, ...]) -> Optional[Path]:
    """The file of module `name` ('offboard.control.law') under one of `roots` (packages by folder name)."""
    top, _, rest = name.partition(".")
    for root in roots:
        if root.name == top:
            base = root.joinpath(*rest.split(".")) if rest else root
            for path in (base.with_suffix(".py") if rest else None, base / "__init__.py"):
                if path is not None and path.is_file():
                    return path
    return None


def _module_name(path: Path, roots: tuple[Path, ...]) -> str:
    for root in roots:
        try:
            rel = path.relative_to(root)
        except ValueError:
            continue
        parts = [root.name, *rel.with_suffix("").parts]
        return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
    return path.stem


def _imports(path: Path, roots: tuple[Path, ...]) -> frozenset[Path]:
    """The package files `path` imports anywhere in it (module level or inside functions), each package
    `__init__` on the way included."""
    st = path.stat()
    return _parsed_imports(path, roots, st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=None)
def _parsed_imports(path: Path, roots: tuple[Path, ...], mtime_ns: int, size: int) -> frozenset[Path]:
    tree = ast.parse(path.read_bytes(), str(path))
    package = _module_name(path, roots)
    if path.name != "__init__.py":
        package = package.rpartition(".")[0]
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            names += [base] + [f"{base}.{a.name}" for a in node.names]
    found = set()
    for name in names:
        parts = name.split(".")
        for i in range(1, len(parts) + 1):         # the packages on the way, and the module itself
            f = _module_file(".".join(parts[:i]), roots)
            if f is not None:
                found.add(f.resolve())
    return frozenset(found)


def module_closure(path: Path, roots: tuple[Path, ...] = PACKAGE_ROOTS) -> list[Path]:
    """`path` and every file under `roots` it imports, directly or through the files it imports, sorted."""
    seen, todo = set(), [Path(path).resolve()]
    while todo:
        f = todo.pop()
        if f in seen:
            continue
        seen.add(f)
        todo += [g for g in _imports(f, roots) if g not in seen]
    return sorted(seen)


def kernel_key(path: Path, roots: tuple[Path, ...] = PACKAGE_ROOTS) -> str:
    """'<module>-<sha1 over (path, contents) of the module_closure of path>' (16 hex digits): the name of the
    cache folder of the kernels defined in `path`."""
    h = hashlib.sha1()
    for f in module_closure(path, roots):
        h.update(f"{_module_name(f, roots)}\0".encode())
        h.update(f.read_bytes())
    return f"{_module_name(Path(path).resolve(), roots)}-{h.hexdigest()[:16]}"


def kernel_files(roots: tuple[Path, ...] = PACKAGE_ROOTS) -> list[Path]:
    """The files under `roots` that make kernels (use njit), this one aside."""
    return [p for root in roots if root.is_dir() for p in sorted(root.rglob("*.py"))
            if p.resolve() != Path(__file__).resolve() and b"njit" in p.read_bytes()]


def _writable_dir(path: str) -> bool:
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK)


def cache_root() -> str:
    """The folder the kernel caches live in (created if missing; one under the temporary folder if the user's
    cache folder is not writable)."""
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "offboard-smcdo",
        "numba")
    if not _writable_dir(base):
        base = os.path.join(tempfile.gettempdir(), f"offboard-smcdo-numba-{os.getuid()}")
        os.makedirs(base, exist_ok=True)
    return base


def _package_root(path: Path) -> Optional[Path]:
    """The top-level package folder `path` is in (the highest folder up with an __init__.py), if any."""
    top = None
    folder = path.parent
    while (folder / "__init__.py").is_file():
        top, folder = folder, folder.parent
    return top


def cache_dir(source_file: str | Path) -> str:
    """The folder of the compiled kernels of `source_file` as it and what it imports (in this package and its
    own) are now."""
    path = Path(source_file).resolve()
    own = _package_root(path)
    roots = PACKAGE_ROOTS if own is None or own in PACKAGE_ROOTS else (*PACKAGE_ROOTS, own)
    return os.path.join(cache_root(), kernel_key(path, roots))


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
    """numba is installed and every kernel module's folder, as its sources are now, holds compiled kernels (the
    whole source version is in the cache: loading it takes about a second, compiling the rest tens)."""
    import importlib.util
    if importlib.util.find_spec("numba") is None:
        return False
    try:
        return all(any(name.endswith(".nbi") for _, _, names in os.walk(cache_dir(f)) for name in names)
                   for f in kernel_files())
    except (OSError, SyntaxError):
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
    config.CACHE_DIR = cache_root()     # each kernel module's own folder below it: njit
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
        source = inspect.getfile(fn)
        if source not in _cache_dirs:
            _cache_dirs[source] = cache_dir(source)
        _numba.config.CACHE_DIR = _cache_dirs[source]        # numba reads it when the kernel is made
        return _numba.njit(cache=True)(fn)
    except (RuntimeError, TypeError, OSError, SyntaxError):   # no usable cache location (e.g. code without a
        # file): compile per process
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
                      f"{COMPILE_ESTIMATE_S} s, cached in {cache_root()}) ...", file=sys.stderr,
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
