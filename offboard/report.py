"""Metrics and plots of a run (simulation or flight log): the paper's Figures 3-5 plus the tracking error.

Works on plain arrays so `offboard sim`, `offboard demo` and `offboard report LOG.csv` share one implementation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from .frames import wrap_pi

AXES = ("x", "y", "z")
CHANNELS = ("x", "y", "z", "roll", "pitch", "yaw")


@dataclass
class Series:
    """What the metrics need, one row per controller tick. Positions NED (m), angles rad, d in N / N m."""
    controller: str
    output: str
    t_s: np.ndarray
    position_ned_m: np.ndarray
    reference_ned_m: np.ndarray
    yaw_rad: np.ndarray
    yaw_ref_rad: np.ndarray
    d_true: Optional[np.ndarray] = None     # (n, 6), NaN where unknown
    d_hat: Optional[np.ndarray] = None      # (n, 6)
    estimated_channels: tuple[int, ...] = (0, 1, 2, 3, 4, 5)


def _rms(x: np.ndarray) -> float:
    return float(math.sqrt(np.mean(np.square(x)))) if len(x) else float("nan")


def metrics(s: Series, settle_s: float = 5.0) -> dict:
    """The numbers of the summary table, with the JSON keys of `offboard sim --json`."""
    err = s.position_ned_m - s.reference_ned_m
    yaw_err = np.array([wrap_pi(a) for a in (s.yaw_rad - s.yaw_ref_rad)])
    late = s.t_s >= settle_s
    norm = np.linalg.norm(err, axis=1)
    out = {
        "controller": s.controller,
        "output": s.output,
        "duration_s": float(s.t_s[-1] - s.t_s[0]) if len(s.t_s) else 0.0,
        "samples": int(len(s.t_s)),
        "rmse_position_m": _rms(norm),
        "rmse_position_after_5s_m": _rms(norm[late]),
        "rmse_axis_m": {a: _rms(err[:, i]) for i, a in enumerate(AXES)},
        "rmse_axis_after_5s_m": {a: _rms(err[late, i]) for i, a in enumerate(AXES)},
        "rmse_yaw_rad": _rms(yaw_err),
        "rmse_yaw_after_5s_rad": _rms(yaw_err[late]),
        "max_position_error_m": float(norm.max()) if len(norm) else float("nan"),
        "max_position_error_after_5s_m": float(norm[late].max()) if late.any() else float("nan"),
    }
    rmse, rel = {}, {}
    for i, ch in enumerate(CHANNELS):
        ok = s.d_true is not None and s.d_hat is not None and i in s.estimated_channels
        if ok:
            dt, dh = s.d_true[:, i], s.d_hat[:, i]
            good = np.isfinite(dt) & np.isfinite(dh)
            ok = bool(good.any())
        if not ok:
            rmse[ch] = rel[ch] = None
            continue
        e = _rms(dh[good] - dt[good])
        rmse[ch] = e
        scale = _rms(dt[good])
        rel[ch] = e / scale if scale > 0 else None
    out["disturbance_estimate_rmse"] = rmse
    out["disturbance_estimate_relative"] = rel
    return out


def _fmt(v, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.{digits}f}"
    return str(v)


def table(runs: list[dict]) -> str:
    """Side-by-side text table of one or more metric dicts (columns = runs)."""
    rows = [("controller", lambda m: m["controller"]), ("output", lambda m: m["output"])]
    rows += [("RMSE 3-D position [m]", lambda m: m["rmse_position_m"]),
             ("RMSE 3-D position t>=5s [m]", lambda m: m["rmse_position_after_5s_m"])]
    rows += [(f"RMSE {a} [m]", lambda m, a=a: m["rmse_axis_m"][a]) for a in AXES]
    rows += [(f"RMSE {a} t>=5s [m]", lambda m, a=a: m["rmse_axis_after_5s_m"][a]) for a in AXES]
    rows += [("RMSE yaw [rad]", lambda m: m["rmse_yaw_rad"]),
             ("RMSE yaw t>=5s [rad]", lambda m: m["rmse_yaw_after_5s_rad"]),
             ("max position error [m]", lambda m: m["max_position_error_m"])]
    rows += [(f"d-estimate RMSE {c} [{'N' if c in AXES else 'N m'}]",
              lambda m, c=c: m["disturbance_estimate_rmse"][c]) for c in CHANNELS]
    rows += [(f"d-estimate error/RMS(d) {c}", lambda m, c=c: m["disturbance_estimate_relative"][c])
             for c in CHANNELS]
    extra = sorted({k for m in runs for k in m.get("link", {})})
    rows += [(f"link {k}", lambda m, k=k: m.get("link", {}).get(k)) for k in extra]
    width = max(len(r[0]) for r in rows) + 2
    lines = []
    for name, get in rows:
        cells = [_fmt(get(m)) for m in runs]
        lines.append(name.ljust(width) + "".join(c.rjust(14) for c in cells))
    lines.insert(2, "-" * (width + 14 * len(runs)))
    return "\n".join(lines)


def write_outputs(runs: list[dict], series: list[Series], json_path: str | None, plots_dir: str | None) -> None:
    """The `--json` and `--plots` outputs shared by sim, demo and report: one run -> one JSON object, several ->
    {"runs": [...]}; the figures of `plot`."""
    if json_path:
        import json
        doc = runs[0] if len(runs) == 1 else {"runs": runs}
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(doc, indent=2) + "\n")
    if plots_dir:
        files = plot(series, plots_dir)
        print(f"plots: {', '.join(str(f) for f in files)}")


def plot(series: list[Series], out_dir: str | Path) -> list[Path]:
    """PNG figures like the paper's: 3-D trajectory, x/y/z/yaw vs time, true vs estimated d, tracking error."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    styles = ["b--", "g-.", "m:", "c-"]
    ref = series[0]

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(ref.reference_ned_m[:, 1], ref.reference_ned_m[:, 0], -ref.reference_ned_m[:, 2], "r-", label="reference")
    for s, st in zip(series, styles):
        ax.plot(s.position_ned_m[:, 1], s.position_ned_m[:, 0], -s.position_ned_m[:, 2], st, label=s.controller)
    ax.set_xlabel("east [m]"), ax.set_ylabel("north [m]"), ax.set_zlabel("altitude [m]")
    ax.legend(), ax.set_title("3-D trajectory")
    files.append(out / "trajectory_3d.png")
    fig.savefig(files[-1], dpi=110), plt.close(fig)

    fig, axs = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    labels = ["north x [m]", "east y [m]", "altitude [m]", "yaw [rad]"]
    for i, axi in enumerate(axs):
        sign = -1.0 if i == 2 else 1.0
        r = ref.yaw_ref_rad if i == 3 else sign * ref.reference_ned_m[:, i]
        axi.plot(ref.t_s, r, "r-", label="reference")
        for s, st in zip(series, styles):
            v = s.yaw_rad if i == 3 else sign * s.position_ned_m[:, i]
            axi.plot(s.t_s, v, st, label=s.controller)
        axi.set_ylabel(labels[i]), axi.grid(True)
    axs[0].legend(), axs[-1].set_xlabel("t [s]")
    files.append(out / "tracking.png")
    fig.savefig(files[-1], dpi=110), plt.close(fig)

    fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for s, st in zip(series, styles):
        e = np.linalg.norm(s.position_ned_m - s.reference_ned_m, axis=1)
        axs[0].plot(s.t_s, e, st, label=s.controller)
        axs[1].plot(s.t_s, [wrap_pi(a) for a in s.yaw_rad - s.yaw_ref_rad], st, label=s.controller)
    axs[0].set_ylabel("|position error| [m]"), axs[1].set_ylabel("yaw error [rad]"), axs[1].set_xlabel("t [s]")
    for a in axs:
        a.grid(True)
    axs[0].legend()
    files.append(out / "tracking_error.png")
    fig.savefig(files[-1], dpi=110), plt.close(fig)

    est = [s for s in series if s.d_hat is not None and np.any(s.d_hat)]
    if est and est[0].d_true is not None:
        s0 = est[0]
        chans = [i for i in (0, 1, 2, 5) if i in s0.estimated_channels] or [0, 1, 2]
        fig, axs = plt.subplots(len(chans), 1, figsize=(8, 2.2 * len(chans)), sharex=True)
        axs = np.atleast_1d(axs)
        for axi, i in zip(axs, chans):
            axi.plot(s0.t_s, s0.d_true[:, i], "r-", label="true (lumped)")
            for s, st in zip(est, styles[1:]):
                axi.plot(s.t_s, s.d_hat[:, i], st, label=f"estimate ({s.controller})")
            axi.set_ylabel(f"d {CHANNELS[i]} [{'N' if i < 3 else 'N m'}]"), axi.grid(True)
        axs[0].legend(), axs[-1].set_xlabel("t [s]")
        files.append(out / "disturbance.png")
        fig.savefig(files[-1], dpi=110), plt.close(fig)
    return files
