"""The live line of a real flight (lockstep mock, real UDP): the hook is called on every state sample and the
lines cover every flying phase; the demo's plots come from its flight logs, and its temporary folder is gone."""
from __future__ import annotations

import json
import tempfile
from pathlib import Path

from offboard.commands.fly import fly_async, live_line
from offboard.settings import load_mission

from flight_helpers import lockstep_mock, write_mission


async def test_live_line_during_a_flight(tmp_path):
    mission = load_mission(write_mission(tmp_path, duration_s=3.0))
    lines: list[str] = []
    # period 0: a line at every sample, so the test does not depend on wall-clock speed
    hook = live_line(lines.append, json_lines=True, period_s=0.0)
    async with lockstep_mock("px4") as mock:
        res = await fly_async(mission, connect=f"udpout://127.0.0.1:{mock.port}", say=lambda s: None,
                              install_signals=False, on_sample=hook)
    assert res.code == 0, res.message
    docs = [json.loads(line) for line in lines]
    assert {"takeoff", "track", "land"} <= {d["phase"] for d in docs}
    track = [d for d in docs if d["phase"] == "track"]
    assert len(track) >= 250                        # 3 s at 100 Hz (a few samples may be bridged)
    assert all(d["error_m"] < 0.5 and d["height_m"] > 0.5 for d in track)
    assert all(None not in d["d_hat_ned_n"] and 0.0 < d["thrust"] < 1.0 for d in track)
    assert track[-1]["t_track_s"] > 2.9 and track[-1]["sample_rate_hz"] > 50


def test_demo_leaves_no_temporary_folder(tmp_path, capsys, monkeypatch):
    from offboard.cli import main
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    plots = tmp_path / "plots"
    assert main(["demo", "--controller", "smc_do", "--plots", str(plots)]) == 0
    assert list(tmp.iterdir()) == []
    names = sorted(p.name for p in plots.iterdir())
    assert names == ["control_effort.png", "disturbance.png", "tracking.png", "tracking_error.png",
                     "trajectory_3d.png"]
    out = capsys.readouterr().out
    assert out.count("link: received") == 1          # the link line once per flight, not as table rows
    assert "link rx_" not in out and "d-estimate RMSE roll" not in out     # rows that do not apply are left out
    assert Path(plots).is_dir()
