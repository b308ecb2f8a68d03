"""The event loop our programs run on: uvloop where it is installed (Linux, macOS), asyncio's own otherwise.

uvloop (libuv) costs a fraction of asyncio's pure-Python selector loop per datagram and per callback (the lockstep
figures are in docs/performance.md). Everything the programs use (datagram endpoints,
signal handlers, call_later, subprocess-free) behaves the same on both loops; the tests run the library code on
asyncio's loop and the command-line programs on uvloop. OFFBOARD_EVENT_LOOP=asyncio forces asyncio's loop.
"""
from __future__ import annotations

import asyncio
import os
from typing import Any, Coroutine

try:
    import uvloop
except ImportError:  # pragma: no cover - a declared dependency except on Windows
    uvloop = None


def loop_name() -> str:
    """'uvloop' or 'asyncio': the loop `run` will use."""
    return "uvloop" if uvloop is not None and os.environ.get("OFFBOARD_EVENT_LOOP", "") != "asyncio" else "asyncio"


def run(main: Coroutine[Any, Any, Any]) -> Any:
    """asyncio.run(main) on the loop `loop_name()` names."""
    if loop_name() == "uvloop":
        return uvloop.run(main)
    return asyncio.run(main)
