"""Make this folder's subset of ../shared/px4-sih-data (PX4 v1.16.0 SIH offboard recordings; see its README).

    python tests/data/px4_sih/extract.py /work/shared/px4-sih-data

Writes (gzip CSV, header row, autopilot time in s):
  steps_setpoints.csv.gz / steps_px4.csv.gz  the setpoints sent and PX4's EKF attitude (Euler ZYX, deg) from 1 s
      before to 0.3 s after six attitude steps of hover_steps (roll +10, -20; pitch +10, -20; yaw +30, +90)
  chirp_setpoints.csv.gz / chirp_px4.csv.gz  the roll chirp (0.2 -> 4 Hz in 20 s) of chirp_roll and PX4's roll
  estimate_error.csv.gz  hover_steps while airborne (z < -0.5 m) at 25 Hz: EKF2 minus SIH truth, position (m),
      velocity (m/s) NED, attitude error about the body axes (deg)
"""
from __future__ import annotations

import csv
import gzip
import math
import sys
from pathlib import Path

import numpy as np

from mock_autopilot.replay import load_table

HERE = Path(__file__).resolve().parent
SP_COLUMNS = ("sp_t_sync_s", "sp_type", "sp_type_mask", "sp_q_w", "sp_q_x", "sp_q_y", "sp_q_z", "sp_thrust",
              "sp_rate_x_rad_s", "sp_rate_y_rad_s", "sp_rate_z_rad_s", "sp_roll_deg", "sp_pitch_deg", "sp_yaw_deg")
STEPS = (("step_roll", 10.0), ("step_roll", -20.0), ("step_pitch", 10.0), ("step_pitch", -20.0),
         ("step_yaw", 30.0), ("step_yaw", 90.0))


def _fmt(v) -> str:
    if isinstance(v, str):
        return v
    return "" if not math.isfinite(v) else f"{v:.7g}"


def write(name: str, columns: dict[str, np.ndarray]) -> None:
    keys = list(columns)
    with gzip.open(HERE / name, "wt", newline="", compresslevel=9) as f:
        w = csv.writer(f)
        w.writerow(keys)
        for i in range(len(columns[keys[0]])):
            w.writerow([_fmt(columns[k][i]) for k in keys])


def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def main(src: Path) -> None:
    sp = load_table(src / "hover_steps_setpoints.csv.gz")
    d = load_table(src / "hover_steps.csv.gz")
    typ, ts = sp["sp_type"], sp["sp_t_sync_s"]
    keep_sp = np.zeros(ts.size, bool)
    keep_d = np.zeros(d["t_boot_s"].size, bool)
    for kind, deg in STEPS:
        axis = {"step_roll": "sp_roll_deg", "step_pitch": "sp_pitch_deg", "step_yaw": "sp_yaw_deg"}[kind]
        for i in range(1, ts.size):
            if typ[i] == kind and typ[i - 1] != kind:
                rel = sp[axis][i] - (sp[axis][i - 1] if kind != "step_yaw" else sp[axis][i - 1])
                if abs(rel - deg) < 1.5:
                    end = i
                    while typ[end] == kind:
                        end += 1
                    lo, hi = ts[i] - 1.0, ts[end] + 0.3
                    keep_sp |= (ts >= lo) & (ts < hi)
                    keep_d |= (d["t_boot_s"] >= lo) & (d["t_boot_s"] < hi)
                    break
    write("steps_setpoints.csv.gz", {k: sp[k][keep_sp] for k in SP_COLUMNS})
    write("steps_px4.csv.gz", {k: d[k][keep_d] for k in ("t_boot_s", "roll_deg", "pitch_deg", "yaw_deg")})

    sp = load_table(src / "chirp_roll_setpoints.csv.gz")
    d = load_table(src / "chirp_roll.csv.gz")
    ic = np.nonzero(sp["sp_type"] == "chirp_roll")[0]
    lo, hi = sp["sp_t_sync_s"][ic[0]] - 1.0, sp["sp_t_sync_s"][ic[-1]] + 0.2
    m = (sp["sp_t_sync_s"] >= lo) & (sp["sp_t_sync_s"] < hi)
    write("chirp_setpoints.csv.gz", {k: sp[k][m] for k in SP_COLUMNS})
    m = (d["t_boot_s"] >= lo) & (d["t_boot_s"] < hi)
    write("chirp_px4.csv.gz", {k: d[k][m] for k in ("t_boot_s", "roll_deg")})

    d = load_table(src / "hover_steps.csv.gz")
    air = (d["armed"] == 1) & (d["z_m"] < -0.5)
    t = d["t_boot_s"][air]
    grid = np.arange(t[0], t[-1], 0.04)
    idx = np.searchsorted(t, grid)
    out: dict[str, np.ndarray] = {"t_boot_s": t[idx]}
    for a in "xyz":
        out[f"e_{a}_m"] = (d[f"{a}_m"] - d[f"gt_{a}_m"])[air][idx]
        out[f"e_v{a}_m_s"] = (d[f"v{a}_m_s"] - d[f"gt_v{a}_m_s"])[air][idx]
    qe = [d[k][air][idx] for k in ("q_w", "q_x", "q_y", "q_z")]
    qg = [d[k][air][idx] for k in ("gt_q_w", "gt_q_x", "gt_q_y", "gt_q_z")]
    dq = _qmul((qg[0], -qg[1], -qg[2], -qg[3]), qe)
    s = np.sign(dq[0])
    for j, name in enumerate(("roll", "pitch", "yaw")):
        out[f"e_{name}_deg"] = np.degrees(2.0 * s * dq[j + 1])
    write("estimate_error.csv.gz", out)


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "/work/shared/px4-sih-data"))
