"""Tests against real autopilots (PX4 SITL with SIH, ArduPilot Copter SITL); skipped unless PX4_SITL_BUILD /
ARDUPILOT_SITL_BINARY name a build (see docs/sitl.md and sitl_harness.py)."""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))   # sitl_harness for the tests here and elsewhere
