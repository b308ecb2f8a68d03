"""Where the bundled config files are: ./configs, the source checkout, or the installed share folder."""
from __future__ import annotations

import sys
from pathlib import Path

SHARE = Path(sys.prefix) / "share" / "offboard-smcdo" / "configs"


def bundled_config(relative: str) -> Path:
    """Path of a bundled file such as 'scenarios/paper_spiral.yaml' (first hit of cwd, checkout, install)."""
    for base in (Path.cwd() / "configs", Path(__file__).resolve().parents[1] / "configs", SHARE):
        candidate = base / relative
        if candidate.exists():
            return candidate
    return Path("configs") / relative


def package_version() -> str:
    """The installed version of offboard-smcdo (both programs' --version)."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("offboard-smcdo")
    except PackageNotFoundError:
        return "unknown (not installed)"
