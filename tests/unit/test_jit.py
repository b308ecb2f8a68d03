"""The kernel cache is keyed by the contents of every kernel source file (numba alone checks only the caller's)."""
from __future__ import annotations

from offboard import jit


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
