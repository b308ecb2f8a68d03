"""Shared by the compiled-vs-source tests: run numba kernels as their plain-Python source."""
from __future__ import annotations

import sys


def uncompiled(monkeypatch, module_names) -> None:
    """Every compiled function of the named modules replaced, where the modules look it up, by its Python source
    (so a call of a kernel runs its source, and the source's calls of other kernels run theirs)."""
    import numba
    for name in module_names:
        module = sys.modules[name]
        for attr, value in list(vars(module).items()):
            if isinstance(value, numba.core.dispatcher.Dispatcher):
                monkeypatch.setattr(module, attr, value.py_func)
