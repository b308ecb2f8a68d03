"""The flight log: one CSV row per control tick, written as it flies, complete after any exit.

Columns (SI, world NED, body FRD, angles rad): wall time, autopilot time, tracking time (NaN outside tracking),
phase, state (position, velocity, quaternion, Euler, body rates), reference (position, velocity, yaw), error,
u (6), d_hat (6), the true disturbance the mock publishes (DEBUG_VECT DIST_F / DIST_T; NaN from a real autopilot),
the setpoint sent (quaternion, thrust, body rates, torque; NaN when nothing was sent) and link counters.

Each row reaches the file (one write()) as it is made, and a background thread fsyncs at least once a second
while rows come, and on close. A reader (`read_log`) skips and counts a cut last row, so the log of a killed
process stays readable. The last column, `event`, is empty except on rows where something happened (a
hand-over: why).
"""
from __future__ import annotations

import math
import os
import threading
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
LINK = ["rx_messages", "rx_bad", "rx_foreign", "rx_rejected", "tx_messages", "tx_errors", "bad_samples"]
HEAD = ["wall_s", "t_s", "time_boot_ms", "t_track_s", "phase", "controller", "output"]
EVENT = ["event"]
COLUMNS = HEAD + STATE + REFERENCE + ERROR + U + D_HAT + D_TRUE + SETPOINT + LINK + EVENT
TEXT_COLUMNS = frozenset(("phase", "controller", "output", "event"))
_INT_COLUMNS = frozenset(["time_boot_ms"] + LINK)
_ROW_FORMAT = ",".join("{}" if c in TEXT_COLUMNS else "{:d}" if c in _INT_COLUMNS else "{:.9g}"
                       for c in COLUMNS) + "\n"


class FlightLog:
    """Append-only CSV flight log, one `write(values)` per row in COLUMNS order.

    Each row goes to the file in one write() as soon as it is made (a killed process loses at most the row being
    written, which `read_log` skips); a background thread fsyncs every `fsync_period_s` (<= 1 s) if rows were
    written since, so the hot path never waits for the disk; `close()` fsyncs once more."""

    def __init__(self, path: str | Path, fsync_period_s: float = 0.5) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._write(",".join(COLUMNS) + "\n")
        self._fsync_period = min(float(fsync_period_s), 1.0)
        self._dirty = False
        self.rows = 0
        self.syncs = 0
        self._stop = threading.Event()
        self._syncer = threading.Thread(target=self._sync_loop, name="flightlog-fsync", daemon=True)
        self._syncer.start()

    @property
    def closed(self) -> bool:
        return self._fd < 0

    def _write(self, text: str) -> None:
        data = text.encode()
        while data:
            n = os.write(self._fd, data)
            data = data[n:]

    def write(self, values: Sequence) -> None:
        """One row in COLUMNS order: floats as %.9g ('nan' for NaN), counters as integers, text as is."""
        if self._fd < 0:
            return
        if len(values) == len(COLUMNS) and values[-1]:
            values = list(values)
            values[-1] = clean_text(str(values[-1]))
        try:
            line = _ROW_FORMAT.format(*values)
        except (ValueError, TypeError, IndexError):          # a value of an unexpected type: the slow path
            line = ",".join(_fmt(v) for v in values) + "\n"
        try:
            self._write(line)
        except OSError:                                      # disk full: the flight goes on
            return
        self.rows += 1
        self._dirty = True

    def _sync_loop(self) -> None:
        while not self._stop.wait(self._fsync_period):
            if self._dirty:
                self._dirty = False
                try:
                    os.fsync(self._fd)
                    self.syncs += 1
                except OSError:
                    pass

    def close(self) -> None:
        if self._fd < 0:
            return
        self._stop.set()
        self._syncer.join()
        try:
            os.fsync(self._fd)
        except OSError:
            pass
        os.close(self._fd)
        self._fd = -1


def clean_text(text: str) -> str:
    """Free text for a CSV field of the log (no commas, no line breaks)."""
    return text.replace(",", ";").replace("\n", " ").replace("\r", " ")


def _fmt(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.9g}"
    if isinstance(v, str):
        return clean_text(v)
    return str(v)


def read_log(path: str | Path) -> tuple[dict[str, np.ndarray], list[str], int]:
    """(numeric columns, phase per row, rows cut) of a flight log. Rows cut short (a killed writer: the last line
    without its line end, or with too few fields) are skipped and counted; `_meta` holds controller and output
    and `_events` the (row index, text) of rows with an event."""
    p = Path(path)
    with open(p, newline="") as f:
        text = f.read()
    lines = text.split("\n")
    partial = lines.pop()               # "" if the file ends with a line end, else a row cut while written
    if not lines or lines[0].split(",")[:len(HEAD)] != HEAD:
        raise ValueError(f"{p}: not a flight log (no header {','.join(HEAD[:3])},...)")
    header = lines[0].split(",")
    good, cut = [], int(partial != "")
    for line in lines[1:]:
        r = line.split(",")
        if len(r) != len(header):
            cut += 1
            continue
        good.append(r)
    cols: dict[str, np.ndarray] = {}
    for i, name in enumerate(header):
        if name in TEXT_COLUMNS:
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
    if "event" in header:
        k = header.index("event")
        cols["_events"] = [(j, r[k]) for j, r in enumerate(good) if r[k]]  # type: ignore[assignment]
    return cols, phases, cut


def track_rows(cols: dict, phases: Iterable[str]) -> np.ndarray:
    """Boolean mask of the rows that belong to the tracking phase."""
    return np.array([ph == "track" for ph in phases], dtype=bool)
