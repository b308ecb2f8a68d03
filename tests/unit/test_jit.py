"""Compilation (offboard/jit.py): the cache is keyed by the contents of every kernel source file (numba alone
checks only the caller's) and copes with an unwritable home; the commands that need no simulation speed never
import numba; a cold compile is announced before it starts."""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile

import pytest

from offboard import jit
from offboard.flightlog import COLUMNS, FlightLog


def _tree(tmp_path, kernel_body: str, other_body: str = "x = 1\n"):
    root = tmp_path / "pkg"
    (root / "sub").mkdir(parents=True)
    (root / "kernels.py").write_text("from offboard.jit import njit\n" + kernel_body)
    (root / "sub" / "other.py").write_text(other_body)
    return (root,)


def test_hash_changes_with_any_kernel_file_and_only_those(tmp_path):
    roots = _tree(tmp_path, "@njit\ndef f(x):\n    return x\n")
    h0 = jit.kernel_sources_hash(roots)
    assert jit.kernel_sources_hash(roots) == h0                      # stable
    (roots[0] / "kernels.py").write_text("from offboard.jit import njit\n@njit\ndef f(x):\n    return 2 * x\n")
    h1 = jit.kernel_sources_hash(roots)
    assert h1 != h0                                                  # an edited kernel file: a new cache folder
    (roots[0] / "sub" / "other.py").write_text("x = 2\n")
    assert jit.kernel_sources_hash(roots) == h1                      # a file without kernels does not matter
    (roots[0] / "sub" / "other.py").write_text("from offboard.jit import njit\n")
    assert jit.kernel_sources_hash(roots) != h1                      # ... until it uses njit


def test_cache_folder_follows_numba_cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "c"))
    path = jit.cache_dir()
    assert path.startswith(str(tmp_path / "c")) and path.endswith(jit.kernel_sources_hash())


def test_cache_copes_with_a_home_it_cannot_write(tmp_path, monkeypatch):
    home = tmp_path / "home"
    home.write_text("not a folder")                  # unwritable for root too (permission bits would not be)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(home))
    path = jit.cache_dir()
    assert path.startswith(tempfile.gettempdir()) and os.path.isdir(path) and os.access(path, os.W_OK)


# `offboard` commands that must never import numba (start-up in well under a second, nothing to compile)
NO_COMPILER = [["--help"], ["check-config", "configs/vehicles/x500.yaml", "configs/missions/spiral.yaml"],
               ["fly", "configs/missions/spiral.yaml", "--dry-run", "--connect", "udpout://127.0.0.1:14580"],
               ["report", "LOG"], ["sim", "--help"]]
_PROBE = ("import sys\nfrom offboard.cli import main\ntry:\n    code = main(sys.argv[1:])\nexcept SystemExit as e:\n"
          "    code = e.code\nprint('numba imported:', 'numba' in sys.modules)\nsys.exit(code)\n")


@pytest.mark.parametrize("args", NO_COMPILER, ids=lambda a: " ".join(a[:2]))
def test_commands_that_never_import_numba(args, tmp_path, repo_root):
    if args == ["report", "LOG"]:
        log = FlightLog(tmp_path / "f.csv")
        for i in range(3):
            log.write([0.01 * i, 0.01 * i, 10 * i, 0.01 * i, "track", "smc_do", "attitude"]
                      + [0.0] * (len(COLUMNS) - 8) + [""])
        log.close()
        args = ["report", str(tmp_path / "f.csv")]
    env = dict(os.environ, OFFBOARD_JIT="")           # the commands' own choice
    r = subprocess.run([sys.executable, "-c", _PROBE, *args], cwd=repo_root, env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "numba imported: False" in r.stdout and "compiling" not in r.stderr


def test_a_cold_compile_says_so_first(tmp_path):
    """With compilation on and an empty cache, the first compile is announced on stderr before it starts."""
    pytest.importorskip("numba")
    script = ("from offboard import jit\nassert jit.enable()\n@jit.njit\ndef f(x):\n    return x + 1.0\n"
              "import sys\nprint('before', file=sys.stderr, flush=True)\nassert f(1.0) == 2.0\n"
              "print('after', file=sys.stderr, flush=True)\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), OFFBOARD_JIT="")
    env.pop("NUMBA_DISABLE_JIT", None)
    r = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = r.stderr.splitlines()
    assert lines[0] == "before" and lines[1].startswith("offboard: compiling the simulation kernels") \
        and "about" in lines[1] and lines[-1] == "after", lines

