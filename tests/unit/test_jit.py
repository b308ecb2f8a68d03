"""Compilation (offboard/jit.py): each kernel module's cache is keyed by its contents and those of the files it
imports (numba alone checks only the kernel's own file) and copes with an unwritable home; the commands that need
no simulation speed never import numba; a cold compile is announced before it starts."""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile

import pytest

from offboard import jit
from offboard.flightlog import COLUMNS, FlightLog


def _tree(tmp_path):
    """pkg/kernels.py imports pkg/sub/other.py (inside a function too); pkg/sub/lone.py is imported by nobody."""
    root = tmp_path / "pkg"
    (root / "sub").mkdir(parents=True)
    (root / "__init__.py").write_text("")
    (root / "sub" / "__init__.py").write_text("")
    (root / "kernels.py").write_text("from offboard.jit import njit\nfrom .sub import other\n"
                                     "@njit\ndef f(x):\n    return other.K * x\n")
    (root / "sub" / "other.py").write_text("K = 1.0\ndef g():\n    from . import deep\n")
    (root / "sub" / "deep.py").write_text("D = 1\n")
    (root / "sub" / "lone.py").write_text("x = 1\n")
    return root, (root,)


def test_cache_key_is_the_module_and_what_it_imports(tmp_path):
    root, roots = _tree(tmp_path)
    kernels = root / "kernels.py"
    assert [p.name for p in jit.module_closure(kernels, roots)] == ["__init__.py", "kernels.py", "__init__.py",
                                                                   "deep.py", "other.py"]
    k0 = jit.kernel_key(kernels, roots)
    assert k0.startswith("pkg.kernels-") and jit.kernel_key(kernels, roots) == k0    # stable
    (root / "sub" / "lone.py").write_text("x = 2\n")
    assert jit.kernel_key(kernels, roots) == k0          # a file it does not import does not matter
    (root / "sub" / "deep.py").write_text("D = 2\n")
    k1 = jit.kernel_key(kernels, roots)
    assert k1 != k0                                      # one it imports through another (lazily) does
    (root / "sub" / "other.py").write_text("K = 2.0\ndef g():\n    from . import deep\n")
    assert jit.kernel_key(kernels, roots) not in (k0, k1)   # a constant numba would freeze into the code


def test_package_kernel_keys_are_per_module():
    keys = {f.name: jit.kernel_key(f) for f in jit.kernel_files()}
    assert {"law.py", "plant.py", "disturbance.py"} <= set(keys) and "jit.py" not in keys
    law = [p.name for p in jit.module_closure(jit.PACKAGE_ROOTS[0] / "control" / "law.py")]
    assert "observer.py" in law and "disturbance.py" not in law     # the mock's files are not the law's


def test_cache_folder_follows_numba_cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "c"))
    law = jit.PACKAGE_ROOTS[0] / "control" / "law.py"
    path = jit.cache_dir(law)
    assert path == os.path.join(str(tmp_path / "c"), jit.kernel_key(law))


def test_cached_means_every_kernel_module_is_in_the_cache(tmp_path, monkeypatch):
    pytest.importorskip("numba")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "c"))
    assert not jit.is_cached()
    files = jit.kernel_files()
    for f in files:                                   # numba's layout: an index per kernel in a subfolder
        sub = os.path.join(jit.cache_dir(f), "pkg_0123")
        os.makedirs(sub)
        open(os.path.join(sub, "k.f-1.py311.nbi"), "w").close()
    assert jit.is_cached()
    os.remove(os.path.join(jit.cache_dir(files[0]), "pkg_0123", "k.f-1.py311.nbi"))
    assert not jit.is_cached()


def test_an_edited_imported_file_is_recompiled(tmp_path):
    """numba alone checks only the kernel's own file: a constant changed in a file it imports must reach the
    cached kernel's next process."""
    pytest.importorskip("numba")
    root, _ = _tree(tmp_path)
    script = ("import sys\nsys.path.insert(0, sys.argv[1])\nfrom offboard import jit\nassert jit.enable()\n"
              "from pkg.kernels import f\nprint(f(1.0))\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), OFFBOARD_JIT="")
    env.pop("NUMBA_DISABLE_JIT", None)

    def run() -> str:
        r = subprocess.run([sys.executable, "-c", script, str(tmp_path)], env=env, capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 0, r.stderr
        return r.stdout.strip()
    assert run() == "1.0"
    assert run() == "1.0" and any((tmp_path / "cache").rglob("*.nbi"))     # cached
    (root / "sub" / "other.py").write_text("K = 3.0\n")
    assert run() == "3.0"


def test_cache_copes_with_a_home_it_cannot_write(tmp_path, monkeypatch):
    home = tmp_path / "home"
    home.write_text("not a folder")                  # unwritable for root too (permission bits would not be)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(home))
    path = jit.cache_root()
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

