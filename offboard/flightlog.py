"""The flight log: one CSV row per control tick, written as it flies, complete after any exit.

Columns (SI, world NED, body FRD, angles rad): wall time, autopilot time, tracking time (NaN outside tracking),
phase, state (position, velocity, quaternion, Euler, body rates), reference (position, velocity, yaw), error,
u (6), d_hat (6), the true disturbance the mock publishes (DEBUG_VECT DIST_F / DIST_T; NaN from a real autopilot),
the setpoint sent (quaternion, thrust, body rates, torque; NaN when nothing was sent) and link counters.

Rows are line-buffered and flushed each tick; the file is fsync'd at most once a second and on close. A reader
(`read_log`) skips a cut last line, so a log of a killed process stays readable.
"""
from __future__ import annotations

import csv
import math
import os
import time
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

NAN = float("nan")

STATE = ["x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "qw", "qx", "qy", "qz", "roll_rad", "pitch_rad",
         "yaw_rad", "p_rad_s", "q_rad_s", "r_rad_s"]
REFERENCE = ["ref_x_m", "ref_y_m", "ref_z_m", "ref_vx_m_s", "ref_vy_m_s", "ref_vz_m_s", "ref_yaw_rad"]
ERROR = ["err_x_m", "err_y_m", "err_z_m", "err_yaw_rad"]
CH = ["x", "y", "z", "roll", "pitch", "yaw"]
U = [f"u_{c}" for c in CH]
D_HAT = [f"d_hat_{c}" for c in CH]
D_TRUE = [f"d_true_{c}" for c in CH]
SETPOINT = ["sp_qw", "sp_qx", "sp_qy", "sp_qz", "sp_thrust", "sp_p_rad_s", "sp_q_rad_s", "sp_r_rad_s",
            "sp_tau_x", "sp_tau_y", "sp_tau_z"]
LINK = ["rx_messages", "rx_bad", "rx_foreign", "tx_messages", "tx_errors"]
HEAD = ["wall_s", "t_s", "time_boot_ms", "t_track_s", "phase", "controller", "output"]
COLUMNS = HEAD + STATE + REFERENCE + ERROR + U + D_HAT + D_TRUE + SETPOINT + LINK


class FlightLog:
    """Append-only CSV flight log. `row(values)` takes a dict of column -> value (missing -> NaN)."""

    def __init__(self, path: str | Path, fsync_period_s: float = 1.0) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "w", newline="", buffering=1)
        self._w = csv.writer(self._f)
        self._w.writerow(COLUMNS)
        self._fsync_period = fsync_period_s
        self._last_sync = time.monotonic()
        self.rows = 0

    def write(self, values: Sequence) -> None:
        """One row in COLUMNS order (floats are written with repr precision)."""
        if self._f.closed:
            return
        self._w.writerow([_fmt(v) for v in values])
        self.rows += 1
        now = time.monotonic()
        if now - self._last_sync >= self._fsync_period:
            self._f.flush()
            os.fsync(self._f.fileno())
            self._last_sync = now

    def close(self) -> None:
        if self._f.closed:
            return
        self._f.flush()
        try:
            os.fsync(self._f.fileno())
        except OSError:
            pass
        self._f.close()


def _fmt(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.9g}"
    return str(v)


def read_log(path: str | Path) -> tuple[dict[str, np.ndarray], list[str], int]:
    """(numeric columns, phase per row, rows cut) of a flight log; a truncated last line is skipped."""
    p = Path(path)
    with open(p, newline="") as f:
        rows = list(csv.reader(f))
    if not rows or rows[0][:len(HEAD)] != HEAD:
        raise ValueError(f"{p}: not a flight log (no header {','.join(HEAD[:3])},...)")
    header = rows[0]
    good, cut = [], 0
    for r in rows[1:]:
        if len(r) != len(header):
            cut += 1
            continue
        good.append(r)
    cols: dict[str, np.ndarray] = {}
    text = {"phase", "controller", "output"}
    for i, name in enumerate(header):
        if name in text:
            continue
        vals = []
        for r in good:
            try:
                vals.append(float(r[i]))
            except ValueError:
                vals.append(NAN)
        cols[name] = np.asarray(vals, dtype=float)
    phases = [r[header.index("phase")] for r in good]
    meta = {k: (good[0][header.index(k)] if good else "") for k in ("controller", "output")}
    cols["_meta"] = meta  # type: ignore[assignment]
    return cols, phases, cut


def track_rows(cols: dict, phases: Iterable[str]) -> np.ndarray:
    """Boolean mask of the rows that belong to the tracking phase."""
    return np.array([ph == "track" for ph in phases], dtype=bool)
