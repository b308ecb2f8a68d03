"""Checks of the command line's output paths, before anything connects or flies.

`--log FILE`, `--json FILE` and `--plots DIR` must be writable. A missing folder is created only if its parent
exists (one level, e.g. `logs/` or `out/` in the working folder) and the program says so; anything deeper is
refused, so a mistyped path never grows a tree of folders. Each refusal is a ConfigError naming the option.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Optional

from ..config import ConfigError


def _folder_ready(option: str, folder: Path, say: Callable[[str], None], create: bool = True) -> None:
    """`folder` exists and is writable, or is created (its parent exists and is writable; `create` False: only
    checked, e.g. for a dry run)."""
    if folder.is_dir():
        if not os.access(folder, os.W_OK | os.X_OK):
            raise ConfigError(f"{option}: folder {folder} is not writable")
        return
    if folder.exists():
        raise ConfigError(f"{option}: {folder} is not a folder")
    parent = folder.parent
    if not parent.is_dir():
        raise ConfigError(f"{option}: folder {parent} does not exist (create it first)")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{option}: cannot create folder {folder}: {parent} is not writable")
    if not create:
        return
    try:
        folder.mkdir()
    except OSError as exc:
        raise ConfigError(f"{option}: cannot create folder {folder}: {exc.strerror or exc}") from None
    say(f"offboard: created folder {folder}")


def output_file(option: str, path: Optional[str], say: Callable[[str], None] = print,
                create: bool = True) -> Optional[Path]:
    """Check that `path` can be written (its folder ready, the file itself writable if it exists)."""
    if path is None:
        return None
    p = Path(path)
    if p.is_dir() or path.endswith(("/", os.sep)):
        raise ConfigError(f"{option}: {path} is a folder; give a file name")
    _folder_ready(option, p.parent, say, create)
    if p.exists() and not os.access(p, os.W_OK):
        raise ConfigError(f"{option}: {p} is not writable")
    return p


def output_dir(option: str, path: Optional[str], say: Callable[[str], None] = print,
               create: bool = True) -> Optional[Path]:
    """Check that `path` is (or can be made) a writable folder."""
    if path is None:
        return None
    p = Path(path)
    _folder_ready(option, p, say, create)
    return p
