"""`offboard report LOG.csv [LOG2.csv ...] [--plots DIR] [--json PATH]`: metrics and figures of flight logs.

Uses the tracking rows of each log (phase 'track', time since tracking began) and the same metrics and plots
as `offboard sim`. A log cut short (killed process) is read up to its last complete row; the cut rows are counted.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..config import ConfigError
from ..flightlog import CH, read_log, track_rows
from ..report import Series, metrics, table, write_outputs


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="metrics and plots of flight logs (offboard fly / demo)")
    p.add_argument("logs", nargs="+", help="flight log CSV files")
    p.add_argument("--plots", metavar="DIR", help="write PNG figures into DIR")
    p.add_argument("--json", metavar="PATH", help="write the metrics as JSON")
    p.set_defaults(func=run)


def series_from_log(path: str | Path) -> tuple[Series, int]:
    """The tracking part of a flight log as a Series, and the number of cut rows."""
    try:
        cols, phases, cut = read_log(path)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read file ({exc.strerror})") from None
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    mask = track_rows(cols, phases)
    if mask.sum() < 2:
        raise ConfigError(f"{path}: no tracking rows in this log (the flight ended before tracking began)")
    meta = cols["_meta"]
    law, output = meta.get("controller", "?"), meta.get("output", "?")

    def stack(names):
        return np.column_stack([cols[n][mask] for n in names])

    ch: tuple[int, ...] = ()
    if law == "smc_do":
        ch = (0, 1, 2, 3, 4, 5) if output == "torque" else (0, 1, 2)
    s = Series(law, output, cols["t_track_s"][mask], stack(["x_m", "y_m", "z_m"]),
               stack(["ref_x_m", "ref_y_m", "ref_z_m"]), cols["yaw_rad"][mask], cols["ref_yaw_rad"][mask],
               stack([f"d_true_{c}" for c in CH]), stack([f"d_hat_{c}" for c in CH]), ch)
    return s, cut


def run(args: argparse.Namespace) -> int:
    series, runs = [], []
    for log in args.logs:
        s, cut = series_from_log(log)
        if cut:
            print(f"{log}: {cut} incomplete row(s) at the end were skipped")
        series.append(s)
        runs.append(metrics(s))
    print(table(runs))
    write_outputs(runs, series, args.json, args.plots)
    return 0
