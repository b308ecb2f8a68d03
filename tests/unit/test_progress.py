"""The live flight line (offboard/progress.py) and the STATUSTEXT chunk joiner (offboard/statustext.py)."""
import json
import math

from offboard.progress import Progress, snapshot
from offboard.statustext import StatusTextJoiner


def _snap(t_s=10.0, samples=1000, phase="track", t_track=3.0, d_hat=(1.0, -0.5, 0.25, 0, 0, 0)):
    return snapshot(t_s, phase, t_track, (1.0, 2.0, -3.0), (1.0, 2.0, -2.9), (0.0, 0.0, 0.5), d_hat, 0.61,
                    samples, 2, 1, 0.004)


def test_snapshot_error_height_and_estimate():
    s = _snap()
    assert math.isclose(s.error_m, 0.1, abs_tol=1e-9)
    assert math.isclose(s.height_m, 3.5)                  # home z 0.5 (NED), vehicle at z -3: 3.5 m up
    assert s.d_hat_ned_n == (1.0, -0.5, 0.25)
    no_ref = snapshot(1.0, "takeoff", math.nan, (0, 0, -1), None, (0, 0, 0), None, math.nan, 1, 0, 0)
    assert math.isnan(no_ref.error_m) and all(math.isnan(v) for v in no_ref.d_hat_ned_n)


def test_progress_is_due_once_per_period_and_reports_the_sample_rate():
    p = Progress(period_s=1.0)
    assert p.due(100.0)
    first = p.line(100.0, _snap(t_s=10.0, samples=1000))
    assert not p.due(100.5) and p.due(101.0)
    second = p.line(101.0, _snap(t_s=11.0, samples=1100))
    assert "track" in first and "err 0.100 m" in first and "h  3.50 m" in first
    assert "d^ (+1.00, -0.50, +0.25) N" in first and "thr 0.610" in first
    assert "- samples/s" in first and "100 samples/s" in second          # (1100 - 1000) / (11 - 10) s
    assert "latency 4 ms" in second and "2 dropped, 1 bad" in second


def test_progress_json_lines_are_json_without_nan():
    p = Progress(period_s=1.0, json_lines=True)
    doc = json.loads(p.line(0.0, _snap(d_hat=None)))
    assert doc["type"] == "progress" and doc["phase"] == "track" and doc["d_hat_ned_n"] == [None, None, None]
    assert doc["sample_rate_hz"] is None and math.isclose(doc["error_m"], 0.1)


def test_json_safe_replaces_nan_everywhere():
    from offboard.progress import json_safe
    doc = json_safe({"a": math.nan, "b": [1.0, math.inf], "c": {"d": (math.nan, 2)}})
    assert json.loads(json.dumps(doc, allow_nan=False)) == {"a": None, "b": [1.0, None], "c": {"d": [None, 2]}}


def test_statustext_chunks_are_joined():
    j = StatusTextJoiner()
    assert j.feed("Armed") == ["Armed"]
    first, second = "x" * 50, "y" * 12
    assert j.feed(first, 7, 0) == []
    assert j.feed(second, 7, 1) == [first + second]
    # a lost last chunk does not swallow the next message
    assert j.feed("a" * 50, 8, 0) == []
    assert j.feed("next") == ["a" * 50, "next"]
    # exactly 50 characters: ended by an empty chunk
    assert j.feed("b" * 50, 9, 0) == [] and j.feed("", 9, 1) == ["b" * 50]
