"""The figures a controls engineer reads without asking: titled with the run, units and frames on every axis,
one legend outside the axes naming every run by its label."""
from __future__ import annotations

import numpy as np

from offboard import report
from offboard.report import Series


def _series(label: str, law: str, n: int = 200) -> Series:
    t = np.linspace(0.0, 2.0, n)
    ref = np.column_stack([np.cos(t), np.sin(t), -1.0 - 0.1 * t])
    d = np.column_stack([np.sin(t), np.cos(t), 0.5 + 0 * t, 0 * t, 0 * t, 0 * t])
    return Series(law, "attitude", t, ref + 0.01, ref, 0.1 * t, 0.1 * t, d, d + 0.02 if law == "smc_do" else None,
                  (0, 1, 2) if law == "smc_do" else (), label=label, u=np.tile([1.0, 0.0, -20.0, 0, 0, 0], (n, 1)),
                  thrust=np.full(n, 0.6), attitude_rad=np.zeros((n, 3)), attitude_sp_rad=np.zeros((n, 3)))


def test_figures_have_titles_units_and_one_legend_with_every_run(tmp_path, monkeypatch):
    seen = []
    save = report._save

    def keep(fig, path, files):
        seen.append((path.name, fig._suptitle.get_text() if fig._suptitle else "", fig.legends,
                     [a for a in fig.axes if a.has_data()]))
        save(fig, path, files)

    monkeypatch.setattr(report, "_save", keep)
    files = report.plot([_series("a.csv, smc", "smc"), _series("b.csv, smc_do", "smc_do")], tmp_path,
                        "flight log a.csv, b.csv", "2026-12-16")
    assert [f.name for f in files] == ["trajectory_3d.png", "tracking.png", "tracking_error.png",
                                       "control_effort.png", "disturbance.png"]
    assert all(f.stat().st_size > 10_000 for f in files)
    for name, title, legends, axes in seen:
        assert "flight log a.csv, b.csv" in title and "law smc, smc_do" in title and "output attitude" in title \
            and "2026-12-16" in title, name
        assert len(legends) == 1 and all(ax.get_legend() is None for ax in axes), name    # never over a curve
        labels = [t.get_text() for t in legends[0].get_texts()]
        if name != "disturbance.png":
            assert "a.csv, smc" in labels and "b.csv, smc_do" in labels, (name, labels)
        for ax in axes:
            if name != "trajectory_3d.png":
                assert "[" in ax.get_ylabel(), (name, ax.get_ylabel())    # a unit on every axis
    tracking = next(s for s in seen if s[0] == "tracking.png")
    assert "autopilot" in tracking[3][-1].get_title()                        # the yaw is the autopilot's
    dist = next(s for s in seen if s[0] == "disturbance.png")
    assert any("d^ - d" in ax.get_ylabel() for ax in dist[3])                 # the estimate-error panel
