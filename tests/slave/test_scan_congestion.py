"""The scans' congestion response (slave.scan_congestion): the queueing delay from the
echo is free of the clock offset, a queue is answered once a round trip, and the gate,
the window and the growth do what the module docstring says."""

from __future__ import annotations

from slave.scan_congestion import (
    ScanCongestionConfig,
    ScanRate,
    one_way_raw_ns,
)

MS = 1_000_000
BUDGET = 40_000.0


def _rate() -> ScanRate:
    return ScanRate(BUDGET, ScanCongestionConfig(), chunk_bytes=960)


def _feed(r: ScanRate, t_ms: float, d_ms: float, offset_ms: float, rtt_ms: float = 20.0
          ) -> None:
    """A state sent at t (slave clock) that spent d on the way to a master whose clock is
    ``offset`` ahead; its echo arrives an RTT after it left."""
    sent = round((1000.0 + t_ms) * MS)
    t2_master = sent + round((d_ms + offset_ms) * MS)
    hold = round((3.0 + 7.0 * ((t_ms / 10.0) % 2)) * MS)  # the master holds it 3 or 10 ms
    raw = one_way_raw_ns(sent, t2_master + hold, hold)
    assert raw is not None
    r.observe(sent + round((rtt_ms + d_ms) * MS), sent, raw, round((rtt_ms + d_ms) * MS))


def test_the_queueing_delay_does_not_depend_on_the_clock_offset() -> None:
    for offset_ms in (-5000.0, 0.0, 3700.123):
        r = _rate()
        for i in range(50):
            _feed(r, 10.0 * i, 5.0, offset_ms)
        assert r.q_ns == 0 and r.q_now_ns == 0
        _feed(r, 500.0, 17.0, offset_ms)  # 12 ms behind a chunk
        assert r.q_now_ns == 12 * MS
        assert r.holds(900) == "queueing"


def test_no_echo_is_no_sample() -> None:
    assert one_way_raw_ns(0, 123, 4) is None


def test_a_standing_queue_is_cut_once_a_round_trip_and_an_empty_one_grows_back() -> None:
    r = _rate()
    for i in range(20):
        _feed(r, 10.0 * i, 5.0, 0.0)
    for i in range(20, 40):  # a 20 ms standing queue for 200 ms, echoes 45 ms behind
        _feed(r, 10.0 * i, 25.0, 0.0)
    # the first cut at the first queued sample; the next only for states sent after it
    # (the echo lags 45 ms: one more cut within the 200 ms, not twenty)
    assert r.cuts in (3, 4, 5) and r.rate_bytes_per_s == BUDGET * 0.5 ** r.cuts
    low = r.rate_bytes_per_s
    for i in range(40, 240):  # 2 s of an empty queue: + budget / ramp_s per second
        _feed(r, 10.0 * i, 5.0, 0.0)
    assert r.rate_bytes_per_s > low + 0.4 * BUDGET
    assert r.holds(900) is None


def test_the_chunks_after_a_state_are_in_flight_until_a_later_state_is_echoed() -> None:
    r = _rate()
    for i in range(5):
        _feed(r, 10.0 * i, 5.0, 0.0)
    r.state_sent(1100 * MS)
    for _ in range(3):  # r over (25 ms base RTT + 50 ms of echo lag + 5 ms target) =
        r.chunk_sent(900)  # 3.2 kB: 3 chunks
    assert abs(r.window_bytes() - BUDGET * 0.080) < 1e-6
    assert r.in_flight_bytes() == 2700 and r.holds(900) == "window"
    _feed(r, 100.0, 5.0, 0.0)  # the echo of the state the chunks followed: still behind
    assert r.in_flight_bytes() == 2700
    _feed(r, 110.0, 5.0, 0.0)  # a later state arrived: the chunk left the queue
    assert r.in_flight_bytes() == 0 and r.holds(900) is None


def test_the_target_grows_with_the_paths_own_jitter_not_with_our_queue() -> None:
    """(3): delays that jitter ±15 ms with no chunk of ours raise the target above them
    and leave the gate open; the same delays behind our chunks do not."""
    jitter = [0.0, 30.0, 10.0, 25.0, 5.0, 20.0, 0.0, 15.0]
    clean = _rate()
    for i in range(200):
        _feed(clean, 10.0 * i, 5.0 + jitter[i % 8], 0.0)
    assert clean.target_now_ns > 30 * MS and clean.holds(900) is None
    assert clean.rate_bytes_per_s == BUDGET
    ours = _rate()
    for i in range(200):
        ours.state_sent(round((1000.0 + 10.0 * i) * MS))
        ours.chunk_sent(300)  # a chunk after every state: these delays may be our queue
        _feed(ours, 10.0 * i, 5.0 + jitter[i % 8], 0.0)
    assert ours.noise_ns == 0 and ours.target_now_ns == 5 * MS and ours.cuts > 0


def test_a_queue_draining_steadily_is_not_taken_for_jitter() -> None:
    """Second differences: a delay falling 2 ms a state (a backlog draining at the link's
    spare rate), with no chunk sent, leaves σ̂ at 0 and the target at its floor."""
    r = _rate()
    for i in range(30):
        _feed(r, 10.0 * i, 5.0 + max(0.0, 60.0 - 2.0 * i), 0.0)
    assert r.noise_ns == 0 and r.target_now_ns == 5 * MS
