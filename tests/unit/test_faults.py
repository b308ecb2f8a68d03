"""mock_autopilot.faults: seeded, per-stream deterministic fault decisions and the delay line (pure)."""
from __future__ import annotations

import pytest

from mock_autopilot.faults import FaultSettings, FaultyLink, parse_blackout


def _run(settings: FaultSettings, n: int = 20000, period_us: int = 1000, stream="s", direction="rx"):
    """Push n datagrams (item = index) every period_us, draining due items; returns (link, [(i, t_out, copy)])."""
    link = FaultyLink(settings, direction)
    out = []
    t = 0
    for i in range(n):
        t = i * period_us
        for item, copy in link.due(t):
            out.append((item, t, copy))
        for item, copy in link.push(t, stream, i):
            out.append((item, t, copy))
    t_end = t + 10 ** 8
    for item, copy in link.due(t_end):
        out.append((item, t_end, copy))
    return link, out


def test_no_faults_is_transparent():
    link, out = _run(FaultSettings(), n=1000)
    assert [(i, c) for i, _, c in out] == [(i, False) for i in range(1000)]
    assert all(t == i * 1000 for i, t, _ in out)
    assert not FaultSettings().active and FaultSettings(loss=0.1).applies_to("tx")
    assert not FaultSettings(loss=0.1, directions="rx").applies_to("tx")


def test_same_seed_same_decisions_other_seed_differs():
    s = FaultSettings(loss=0.2, delay_ms=20, jitter_ms=10, duplicate=0.05, reorder=0.05, seed=7)
    _, a = _run(s)
    _, b = _run(s)
    _, c = _run(FaultSettings(loss=0.2, delay_ms=20, jitter_ms=10, duplicate=0.05, reorder=0.05, seed=8))
    assert a == b and a != c


def test_loss_rate():
    link, out = _run(FaultSettings(loss=0.2, seed=3), n=50000)
    rate = link.counts.kinds["loss"] / 50000
    assert 0.19 < rate < 0.21
    assert len(out) == 50000 - link.counts.kinds["loss"] == link.counts.passed == link.counts.released


def test_delay_and_jitter_bounds():
    link = FaultyLink(FaultSettings(delay_ms=20, jitter_ms=10, seed=5), "tx")
    delays = []
    for i in range(5000):
        t = i * 50_000                      # far apart: the stream's FIFO bound never binds
        assert link.push(t, "s", i) == []
        ((item, copy),) = link.due(t + 10 ** 6)
        assert item == i and not copy
    # the release times themselves
    link = FaultyLink(FaultSettings(delay_ms=20, jitter_ms=10, seed=5), "tx")
    for i in range(5000):
        _, release, _, _ = link.decide(i * 50_000, "s")
        delays.append(release - i * 50_000)
    assert min(delays) >= 10_000 and max(delays) <= 30_000
    assert abs(sum(delays) / len(delays) - 20_000) < 500
    assert min(delays) < 11_000 and max(delays) > 29_000          # it spans the band
    # jitter larger than the delay never releases before entry
    link = FaultyLink(FaultSettings(delay_ms=2, jitter_ms=10, seed=5), "tx")
    assert all(link.decide(i * 50_000, "s")[1] >= i * 50_000 for i in range(2000))


def test_jitter_keeps_order_within_a_stream_reorder_breaks_it():
    _, out = _run(FaultSettings(delay_ms=20, jitter_ms=10, seed=2), n=5000)
    order = [i for i, _, _ in out]
    assert order == sorted(order)
    link, out = _run(FaultSettings(delay_ms=5, reorder=0.1, seed=2), n=5000)
    order = [i for i, _, _ in out]
    inversions = sum(1 for a, b in zip(order, order[1:]) if b < a)
    assert link.counts.kinds["reordered"] > 400 and inversions > 400
    assert sorted(order) == list(range(5000))


def test_duplicates():
    link, out = _run(FaultSettings(duplicate=0.1, seed=4), n=20000)
    copies = [i for i, _, c in out if c]
    assert 0.09 < len(copies) / 20000 < 0.11
    assert len(out) == 20000 + len(copies) == link.counts.released
    originals = {i: t for i, t, c in out if not c}
    assert all(originals[i] <= t for i, t, c in out if c)


def test_blackout_window_exact():
    s = FaultSettings(blackouts_s=((1.0, 0.5), (3.0, 0.001)), delay_ms=50)
    link = FaultyLink(s, "rx")
    got = []
    for t, name in ((999_999, "before"), (1_000_000, "start"), (1_499_999, "inside"), (1_500_000, "end"),
                    (3_000_500, "second")):
        got += [item for item, _ in link.push(t, "s", name)]
    assert link.counts.kinds["blackout"] == 3
    got += [item for item, _ in link.due(10 ** 9)]
    assert got == ["before", "end"]                               # in flight before the window: delivered
    with pytest.raises(ValueError):
        parse_blackout("1")
    assert parse_blackout("2.5:3") == (2.5, 3.0)
    with pytest.raises(ValueError):
        parse_blackout("2:0")


def test_streams_are_independent():
    """Decisions for stream A do not depend on how many datagrams of stream B came in between."""
    s = FaultSettings(loss=0.3, delay_ms=10, jitter_ms=5, seed=9)
    l1, l2 = FaultyLink(s, "rx"), FaultyLink(s, "rx")
    a1, a2 = [], []
    for i in range(2000):
        a1.append(l1.decide(i * 1000, "A"))
        a2.append(l2.decide(i * 1000, "A"))
        for _ in range(i % 3):
            l2.decide(i * 1000, "B")
    assert a1 == a2
    # changing only the duplicate probability leaves loss and delay decisions alone
    l3 = FaultyLink(FaultSettings(loss=0.3, delay_ms=10, jitter_ms=5, seed=9, duplicate=0.5), "rx")
    a3 = [l3.decide(i * 1000, "A") for i in range(2000)]
    assert [x[:3] for x in a3] == [x[:3] for x in a1]


@pytest.mark.parametrize("kw", [dict(loss=1.5), dict(duplicate=-0.1), dict(delay_ms=float("nan")),
                                dict(blackouts_s=((1.0, 0.0),)), dict(directions="up")])
def test_settings_validated(kw):
    with pytest.raises(ValueError):
        FaultSettings(**kw)
