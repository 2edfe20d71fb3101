"""LinkStats: loss from gaps, RTT percentiles, RFC 3550 jitter, JSON-ready snapshot."""

from __future__ import annotations

import json

import pytest

from common.link.stats import LinkStats

MS = 1_000_000


def test_counts_loss_and_reordering() -> None:
    s = LinkStats()
    s.on_accepted(0, 1 * MS, gap=0, new_session=True)
    s.on_accepted(10 * MS, 11 * MS, gap=2, new_session=False)  # two skipped
    s.on_rejected("stale", reordered=True)  # one of them arrives late
    s.on_rejected("duplicate")
    s.on_rejected("bad_mac")
    assert s.lost == 1 and s.reordered == 1 and s.duplicates == 1
    snap = s.snapshot(12 * MS)
    assert snap["rejected"] == 3
    assert snap["rejected_by_reason"] == {"bad_mac": 1, "duplicate": 1, "stale": 1}
    assert snap["since_last_valid_s"] == pytest.approx(0.001)
    json.dumps(snap)


def test_rtt_percentiles() -> None:
    s = LinkStats(window=100)
    assert s.rtt_ms() is None
    for i in range(1, 101):
        s.on_rtt(i * MS)
    assert s.rtt_ms(50) == pytest.approx(50.5)
    assert s.rtt_ms(99) == pytest.approx(99.01)
    assert s.snapshot(0)["one_way_rtt_half_ms"] == pytest.approx(25.25)


def test_jitter_constant_delay_is_zero_and_alternating_converges() -> None:
    s = LinkStats()
    for k in range(50):
        s.on_accepted(k * 10 * MS, k * 10 * MS + 3 * MS, gap=0, new_session=k == 0)
    assert s.jitter_ns == 0.0
    s = LinkStats()
    for k in range(2000):  # transit alternates 2 ms / 4 ms: |D| = 2 ms, J → 2 ms
        s.on_accepted(k * 10 * MS, k * 10 * MS + (2 + 2 * (k % 2)) * MS, gap=0,
                      new_session=k == 0)
    assert s.snapshot(0)["jitter_ms"] == pytest.approx(2.0, rel=1e-3)
    assert s.one_way_ms(50) == pytest.approx(3.0)


def test_empty_snapshot_is_json_ready() -> None:
    snap = LinkStats().snapshot(0)
    assert snap["rtt_ms_p50"] is None and snap["since_last_valid_s"] is None
    assert snap["loss_ratio"] == 0.0
    json.dumps(snap)
