"""The command-line pieces `offboard sweep` and `offboard tune` share (offboard/commands/batch_cli.py): the
progress line on a terminal and on a pipe, the number options, the JSON file."""
from __future__ import annotations

import io
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from offboard.commands.batch_cli import OneLineError, ProgressLine, json_ready, number, write_json

ROOT = Path(__file__).resolve().parents[2]


class _Clock:
    def __init__(self) -> None:
        self.t_s = 0.0

    def __call__(self) -> float:
        return self.t_s


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def _drive(stream, seconds: float, updates: int) -> _Clock:
    """`updates` evenly spread progress updates over `seconds` of (fake) time, then close."""
    clock = _Clock()
    line = ProgressLine("work", stream, clock)
    for i in range(1, updates + 1):
        clock.t_s = seconds * i / updates
        line.show(i / updates, f"{i} done")
    line.close()
    return clock


def test_pipe_gets_a_line_per_10_percent_at_most_every_10_s():
    out = io.StringIO()
    _drive(out, 300.0, 30_000)                     # 5 min of work, 100 updates a second
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert len(lines) == 10                        # 10 %, 20 %, ... 100 %: 30 s apart
    assert lines[0].startswith("work:  10%") and lines[-1].startswith("work: 100%  30000 done")


def test_pipe_quick_work_is_limited_by_time_and_ends_with_the_last_line():
    out = io.StringIO()
    _drive(out, 25.0, 10_000)                      # 10 % every 2.5 s: the 10 s limit decides
    lines = out.getvalue().splitlines()
    times = [float(ln.rsplit(" ", 2)[-2]) for ln in lines]
    assert 3 <= len(lines) <= 4, lines
    assert all(b - a >= 10.0 for a, b in zip(times[:-2], times[1:-1]))
    assert lines[-1].startswith("work: 100%")      # the end is always reported


def test_pipe_close_does_not_repeat_the_last_line():
    out = io.StringIO()
    clock = _Clock()
    line = ProgressLine("work", out, clock)
    clock.t_s = 20.0
    line.show(1.0, "all")
    line.close()
    assert out.getvalue().count("\n") == 1


def test_terminal_redraws_in_place_a_few_times_a_second():
    out = _Tty()
    _drive(out, 10.0, 10_000)
    text = out.getvalue()
    assert text.endswith("\n") and text.count("\n") == 1
    assert 36 <= text.count("\r") <= 42            # every 0.25 s of 10 s, and the end
    assert "[##############################] 100%" in text


def test_number_names_the_option_and_the_range():
    assert number("3", "--n", int, 1, 10) == 3
    for text, kind in (("x", int), ("0", int), ("nan", float), ("1e9", float)):
        with pytest.raises(OneLineError, match="--n"):
            number(text, "--n", kind, 1, 10)


def test_json_ready_is_strict_json(tmp_path):
    doc = {"a": np.float32(1.5), "b": [math.inf, np.nan, np.int64(3)], "c": np.array([1.0, math.inf])}
    assert json_ready(doc) == {"a": 1.5, "b": [None, None, 3], "c": [1.0, None]}
    path = write_json(str(tmp_path / "sub" / "x.json"), doc)
    assert json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(c))["c"] == [1.0, None]


def test_sweep_progress_into_a_pipe_is_whole_lines(tmp_path):
    """`offboard sweep` with stderr a pipe (a CI log): whole progress lines, no carriage-return redraws."""
    p = subprocess.run([sys.executable, "-m", "offboard", "sweep", str(ROOT / "configs/scenarios/paper_spiral.yaml"),
                        "--n", "4", "--duration-s", "2", "--controller", "smc_do"], cwd=tmp_path,
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    progress = [ln for ln in p.stderr.splitlines() if ln.startswith("sweep 4 runs x smc_do:")]
    assert "\r" not in p.stderr
    assert 1 <= len(progress) <= 11, p.stderr
    assert progress[-1].startswith("sweep 4 runs x smc_do: 100%")
