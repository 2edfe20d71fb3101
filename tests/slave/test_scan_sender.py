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
    """A 60 kB/s bottleneck with a 10-datagram queue under 33 kB/s of state and 40 kB/s
    of lidar16 scans: every state report goes (100 Hz), the scans get what is left,
    their drops counted by cause. (Chunks sent on every tick instead of right after a
    state lose 56 of the 600 states here.)"""
    seconds = 6.0
    wire = Bottleneck(rate=60_000.0, depth=10)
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
