"""The slave's scans down the link (slave.scan_sender, docs/world.md "Scans on the wire"):
within the byte budget for every preset, whole scans left out beyond it, and under a
squeeze the state reports keep their rate while the scans give way, every drop counted.

Simulated time, real encoder and endpoint: a 500 Hz loop, a state every 5 ticks, a scan
completed at the sensor's rate."""

from __future__ import annotations

import dataclasses

import pytest

from common.link.endpoint import LinkEndpoint
from common.link.protocol import MessageType
from common.world.sensor import PRESETS
from slave.scan_sender import ScanSender
from tests.support.link_factories import KEY, state
from tests.support.scan_factories import moving_scan
from tests.support.scan_squeeze import DropTail, fly_squeeze

TICK_S = 0.002
BUDGET = 40_000.0


class Bottleneck:
    """A transport in front of a drop-tail queue of ``depth`` datagrams drained at
    ``rate`` bytes/s (netem's ``rate`` with its ``limit``): a datagram that finds the
    queue full is refused, as UdpTransport.send returns False on a full buffer."""

    def __init__(self, rate: float, depth: int) -> None:
        self.rate, self.depth, self.t, self.credit = rate, depth, 0.0, 0.0
        self.queue: list[int] = []
        self.sent: list[tuple[float, bytes]] = []
        self.refused = 0

    def send(self, data: bytes) -> bool:
        if len(self.queue) >= self.depth:
            self.refused += 1
            return False
        self.queue.append(len(data))
        self.sent.append((self.t, data))
        return True

    def advance(self, t: float) -> None:
        self.credit += (t - self.t) * self.rate
        self.t = t
        while self.queue and self.credit >= self.queue[0]:
            self.credit -= self.queue.pop(0)
        if not self.queue:
            self.credit = 0.0

    def poll(self, max_items: int = 256) -> list[bytes]:
        return []

    def wait(self, timeout_s: float) -> bool:
        return False

    def counters(self) -> dict[str, int]:
        return {"refused": self.refused}

    def close(self) -> None:
        pass


def _fly(preset: str, seconds: float, wire: Bottleneck, budget: float = BUDGET
         ) -> tuple[LinkEndpoint, ScanSender]:
    """The slave's send path of slave.site for ``seconds``: state first, then scans."""
    spec = PRESETS[preset]
    clock = [0]
    link = LinkEndpoint(wire, sender_id="slave", sends=MessageType.STATE, key=KEY,
                        clock=lambda: clock[0])
    sender = ScanSender(spec, budget_bytes_per_s=budget, sender_id="slave", key=KEY)
    scan = moving_scan(spec)
    period_ticks = round(1.0 / spec.rate_hz / TICK_S)
    rep = state()
    for tick in range(round(seconds / TICK_S)):
        t = tick * TICK_S
        clock[0] = round(t * 1e9)
        wire.advance(t)
        if tick % period_ticks == period_ticks - 1:
            sender.offer(dataclasses.replace(scan, index=tick // period_ticks), t,
                         lambda s: round(s * 1e9))
        state_tick = tick % 5 == 0
        if state_tick:
            errors = link.stats.send_errors
            link.send(rep)
            if link.stats.send_errors > errors:
                sender.state_send_failed(t)
        sender.send_due(t, link.send_scan, after_state=state_tick)  # every tick, as the site
    return link, sender


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_every_preset_keeps_the_scan_budget_and_sends_whole_scans(preset: str) -> None:
    seconds = 6.0
    wire = Bottleneck(rate=1e9, depth=10**6)  # no squeeze: only the budget
    link, sender = _fly(preset, seconds, wire)
    c = sender.counts
    scan_bytes = [(t, len(d)) for t, d in wire.sent if b"\xa1t\xa4scan" in d]
    # over every interval from the start, within the budget (the bucket starts empty)
    total = 0
    for t, n in scan_bytes:
        total += n
        assert total <= BUDGET * (t + TICK_S), (t, total)
    rate = total / seconds
    print(f"\n{preset}: {rate:.0f} scan bytes/s of {BUDGET:.0f}; scans offered {c.offered}, "
          f"sent {c.sent}, over budget {c.over_budget}, busy {c.skipped_busy}; "
          f"{c.chunks_sent} chunks, "
          f"largest {max(n for _, n in scan_bytes)} B")
    assert rate <= BUDGET and c.chunks_sent == len(scan_bytes) == link.scan_chunks_sent
    assert c.cut_by_send == 0 and sum(c.chunks_dropped.values()) == 0
    # whole scans, sent or left out (the last one may still be on its way)
    assert c.offered - 1 <= c.sent + c.over_budget + c.skipped_busy <= c.offered
    if preset == "lidar16":  # ~89 kB/s of scans: decimated to fit
        assert 0.35 * c.offered <= c.sent <= 0.5 * c.offered and rate > 0.85 * BUDGET
    else:  # fit whole: only the very first scan waits for the bucket
        assert c.over_budget <= 1
    assert link.stats.sent == seconds / TICK_S / 5 and link.stats.send_errors == 0


def test_squeezed_scans_give_way_and_the_state_keeps_its_rate() -> None:
    """A 62.5 kB/s bottleneck with a 10-datagram queue under 35 kB/s of state and 40 kB/s
    of lidar16 scans: every state report goes (100 Hz), the scans get what is left,
    their drops counted by cause. (Chunks sent on every tick instead of right after a
    state lose 56 of the 600 states here. The wire v5 report is 19 B longer: at the 60 kB/s
    of v4 this refuses 14 states, 61.5 to 63.5 kB/s none.)"""
    seconds = 6.0
    wire = Bottleneck(rate=62_500.0, depth=10)
    link, sender = _fly("lidar16", seconds, wire)
    c = sender.counts
    states = link.stats.sent
    print(f"\nsqueezed: states {states} of {seconds / TICK_S / 5:.0f} (refused "
          f"{link.stats.send_errors}); scans sent {c.sent}, cut by a refused send "
          f"{c.cut_by_send}, skipped paused {c.skipped_paused}, busy {c.skipped_busy}, over "
          f"budget {c.over_budget}; "
          f"chunks dropped {c.chunks_dropped}; scan bytes/s {c.bytes_sent / seconds:.0f}")
    assert link.stats.send_errors == 0 and states == seconds / TICK_S / 5
    assert c.cut_by_send > 0 and c.chunks_dropped["send_refused"] > 0
    assert link.scan_send_errors == c.cut_by_send == wire.refused


# -- the congestion response (slave.scan_congestion): the master's echo as the signal ----
# tests/support/scan_squeeze.py: real endpoints both ways, the master's clock offset by
# 3.7 s, a drop-tail queue beyond the slave's host (it never refuses: a full queue drops
# silently, as the relay's netem ``rate`` and ``limit`` do), 5 ms each way.

NARROW = {  # rate bytes/s, queue datagrams, the bottleneck appears at (s)
    "45kB/s-queue10": (45_000.0, 10, 0.0),
    "60kB/s-queue3": (60_000.0, 3, 0.0),
    "60kB/s-queue4": (60_000.0, 4, 0.0),
    "60kB/s-queue5": (60_000.0, 5, 0.0),
    "45kB/s-queue3": (45_000.0, 3, 0.0),
    "45kB/s-queue5-from-2s": (45_000.0, 5, 2.0),
}


# simulated time and deterministic, but ~0.5 s each: make test runs them in its idle lane
@pytest.mark.slow
@pytest.mark.untimed
@pytest.mark.parametrize("case", sorted(NARROW))
def test_through_a_narrow_link_the_states_keep_their_rate_and_scans_still_flow(case: str
                                                                               ) -> None:
    """lidar16 (~89 kB/s of scans, budget 40 kB/s) beside 37 kB/s of state reports: the
    scans yield to the queue they see in the echoed states' one-way delay, so at least
    599 of the 600 states arrive, and whole scans still reach the master. Without the
    rule, 48-75 of the 600 are lost on these links (test below)."""
    rate, depth, t_on = NARROW[case]
    r = fly_squeeze("lidar16", 6.0, DropTail(rate, depth, 0.005, refuse=False, t_on_s=t_on))
    print("\n" + r.line(case))
    assert r.states_sent == 600 and r.states_kept >= 599, r.line(case)
    assert r.scan_bytes_per_s > 2_000, r.line(case)
    if depth > 3 or rate < 50_000:  # (60 kB/s, 3: the chunks, not the states, find the
        assert r.scans_complete >= 1, r.line(case)  # queue full: scans arrive partial)
    cc = r.sender.summary()["congestion"]
    assert cc["samples"] > 400 and r.sender.counts.held["queueing"] > 0, cc


def test_without_the_congestion_response_the_narrow_link_loses_states() -> None:
    """The same 45 kB/s link with a 3-datagram queue, the rule off: the states the scans
    push out of the queue are lost (the test above can fail)."""
    r = fly_squeeze("lidar16", 6.0, DropTail(45_000.0, 3, 0.005, refuse=False),
                    congestion=None)
    print("\n" + r.line("off, 45kB/s-queue3"))
    assert r.states_lost >= 20, r.line("off")


def test_on_a_free_link_the_scans_go_as_without_the_rule() -> None:
    """No bottleneck: the rule never holds a chunk for a queue and the scans deliver what
    they did without it (scan2d ~14 kB/s)."""
    preset = "scan2d"
    on = fly_squeeze(preset, 6.0, DropTail(None, 10, 0.005, refuse=False))
    off = fly_squeeze(preset, 6.0, DropTail(None, 10, 0.005, refuse=False), congestion=None)
    print(f"\n{preset}: {on.scan_bytes_per_s:.0f} B/s with the rule, "
          f"{off.scan_bytes_per_s:.0f} without; {on.sender.counts.held}")
    assert on.scan_bytes_per_s == pytest.approx(off.scan_bytes_per_s, rel=0.01)
    assert on.scans_complete >= off.scans_complete - 1
    assert on.sender.counts.held["queueing"] == 0 and on.states_kept == 600


JITTERY = {  # netem ``delay`` (mean, jitter, both s), normal, no rate: no queue at all
    "50ms-5ms": (0.05, 0.005),
    "50ms-10ms": (0.05, 0.010),
    "100ms-20ms": (0.10, 0.020),
    "250ms-50ms": (0.25, 0.050),
}


# (simulated, as above: the idle lane of make test)
@pytest.mark.slow
@pytest.mark.untimed
@pytest.mark.parametrize("case", sorted(JITTERY))
def test_a_path_that_jitters_keeps_nine_tenths_of_the_scans(case: str) -> None:
    """A path that only jitters (no bottleneck, no queue): scan2d delivers at least 90 %
    (80 % at 250 ± 50 ms) of what it delivers through the same path without the rule.
    (The rule of the 40 ms minimum against a 10 s base, with a fixed 5 ms target,
    delivered 968 and 726 B/s of 14 042 through 50 ms ± 5 and ± 10 ms.)"""
    delay_s, jitter_s = JITTERY[case]
    on = fly_squeeze("scan2d", 6.0, DropTail(None, 10, delay_s, refuse=False,
                                             jitter_s=jitter_s, seed=3))
    off = fly_squeeze("scan2d", 6.0, DropTail(None, 10, delay_s, refuse=False,
                                              jitter_s=jitter_s, seed=3), congestion=None)
    cc = on.sender.summary()["congestion"]
    print(f"\n{case}: {on.scan_bytes_per_s:.0f} B/s with the rule, "
          f"{off.scan_bytes_per_s:.0f} without ({on.scan_bytes_per_s / off.scan_bytes_per_s:.1%}"
          f"); waits {on.sender.counts.held}; {cc}")
    # scan2d with its down cone (21.4 kB/s, 3 chunks a scan; 14 kB/s and 2 before): at
    # 250 ± 50 ms the rule cut twice in the 6 s and delivered 84.5 % (the ramp back takes
    # 4 s); at 90 % elsewhere
    share = 0.8 if case == "250ms-50ms" else 0.9
    assert on.scan_bytes_per_s >= share * off.scan_bytes_per_s, cc
    assert on.states_kept == off.states_kept
