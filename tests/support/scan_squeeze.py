"""The slave's send path through a bottleneck, in simulated time, with the master's echo.

Real encoder, real endpoints (HMAC key) on both sides, and the slave's loop as
slave.site runs it: a 500 Hz tick, a state report every 5 ticks, a scan completed at the
sensor's rate, :meth:`ScanSender.send_due` every tick; the master polls every 1 ms
(on arrival, to the millisecond) and sends a reference every 10 ms, whose echo of the
last state is the slave's delay signal (slave.scan_congestion). The master's clock is
the slave's plus an offset that neither side knows.

The slave → master path is :class:`DropTail`: a drop-tail queue of ``depth`` datagrams
drained at ``rate`` bytes/s (netem's ``rate`` with its ``limit``; the network lab's
relay does the same) and then ``delay_s`` of propagation. ``refuse=True`` puts the queue
in the slave's own host (a full queue refuses the send, as UdpTransport.send returns
False on a full buffer); ``refuse=False`` puts it beyond (a relay or a router: a full
queue drops silently, the slave never knows). ``t_on_s``: the bottleneck appears then
(before, the path only delays). The master → slave path only delays.
"""

from __future__ import annotations

import dataclasses
import functools
import heapq
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from common.link.endpoint import LinkEndpoint
from common.link.protocol import Command, MessageType, StateReport
from common.world.sensor import PRESETS, Scan
from slave.scan_congestion import ScanCongestionConfig
from slave.scan_sender import ScanSender
from tests.support.fake_wire import Wire
from tests.support.link_factories import KEY, reference, state
from tests.support.scan_factories import moving_scan

TICK_S = 0.002
STEP_S = 0.001
STATE_EVERY = 5
REF_EVERY_STEPS = 10
OFFSET_NS = 3_700_000_123  # the master's clock minus the slave's: unknown to both
_SCAN_MARK = b"\xa1t\xa4scan"
DEFAULT_CONGESTION = ScanCongestionConfig()


@functools.cache
def _scan_of(preset: str) -> Scan:
    """One moving scan of ``preset`` (made once: lidar16's takes 0.3 s)."""
    return moving_scan(PRESETS[preset])


class DropTail:
    """A drop-tail bottleneck and a propagation delay (module docstring)."""

    def __init__(self, rate: float | None, depth: int, delay_s: float, *, refuse: bool,
                 t_on_s: float = 0.0, jitter_s: float = 0.0, seed: int = 0) -> None:
        self.rate, self.depth, self.delay_s = rate, depth, delay_s
        self.jitter_s, self._rng = jitter_s, np.random.default_rng(seed)
        self.refuse, self.t_on_s = refuse, t_on_s
        self._finish: deque[float] = deque()  # departures of the queued datagrams
        self._last_finish = 0.0
        self._flight: list[tuple[float, int, bytes]] = []  # a heap: jitter reorders
        self._n = 0
        self.dropped_states = 0
        self.dropped_scans = 0

    def send(self, t: float, data: bytes) -> bool:
        while self._finish and self._finish[0] <= t:
            self._finish.popleft()
        done = t
        if self.rate is not None and t >= self.t_on_s:
            if len(self._finish) >= self.depth:
                if _SCAN_MARK in data:
                    self.dropped_scans += 1
                else:
                    self.dropped_states += 1
                return not self.refuse
            done = max(t, self._last_finish) + len(data) / self.rate
            self._last_finish = done
            self._finish.append(done)
        jitter = self.jitter_s * float(self._rng.standard_normal()) if self.jitter_s else 0.0
        self._n += 1
        heapq.heappush(self._flight, (done + max(0.0, self.delay_s + jitter), self._n, data))
        return True

    def due(self, t: float) -> list[bytes]:
        out = []
        while self._flight and self._flight[0][0] <= t + 1e-12:
            out.append(heapq.heappop(self._flight)[2])
        return out


class SimTransport(Wire):
    """One endpoint's transport: sends into a path, polls what was delivered to it."""

    def __init__(self, path: DropTail, now_s: list[float]) -> None:
        super().__init__()
        self.path, self.now_s = path, now_s

    def send(self, data: bytes) -> bool:
        return self.path.send(self.now_s[0], data)


@dataclass
class Squeeze:
    """What went through: the states the slave sent and the master kept, the scans."""

    seconds: float
    states_sent: int
    states_kept: int
    states_refused: int
    states_dropped_beyond: int
    state_extra_delay_ms: list[float]  # one-way minus propagation, per kept state
    scan_bytes_delivered: int
    scans_complete: int
    dropped_scans: int
    sender: ScanSender
    slave: LinkEndpoint = field(repr=False)

    @property
    def states_lost(self) -> int:
        return self.states_sent - self.states_kept

    @property
    def scan_bytes_per_s(self) -> float:
        return self.scan_bytes_delivered / self.seconds

    def line(self, label: str) -> str:
        d = np.asarray(self.state_extra_delay_ms)
        c = self.sender.counts
        cc = self.sender.summary()["congestion"]
        keys = ("cuts", "loss_cuts", "rate_min_bytes_per_s", "time_queueing_s", "rtt_base_ms",
                "jitter_ms", "noise_ms", "target_now_ms")
        return (f"{label}: states kept {self.states_kept} of {self.states_sent} (refused "
                f"{self.states_refused}, dropped beyond {self.states_dropped_beyond}); state "
                f"queueing p50 {np.median(d):.1f} p99 {np.percentile(d, 99):.1f} max "
                f"{d.max():.1f} ms; scans delivered {self.scan_bytes_per_s:.0f} B/s, "
                f"{self.scans_complete} complete, chunks dropped beyond {self.dropped_scans}"
                f" (sent {c.sent}, cut {c.cut_by_send}, "
                f"waits {c.held}, dropped {c.chunks_dropped}); "
                f"congestion {cc and {k: cc[k] for k in keys}}")


def fly_squeeze(preset: str, seconds: float, up: DropTail, *, down_delay_s: float | None = None,
                budget: float = 40_000.0,
                congestion: ScanCongestionConfig | None = DEFAULT_CONGESTION,
                drain_s: float = 1.0) -> Squeeze:
    """The slave's send path of slave.site for ``seconds`` through ``up`` (module
    docstring), then ``drain_s`` for what is still on its way."""
    spec = PRESETS[preset]
    now = [0.0]
    down = DropTail(None, 0, up.delay_s if down_delay_s is None else down_delay_s,
                    refuse=False)
    slave = LinkEndpoint(SimTransport(up, now), sender_id="slave", sends=MessageType.STATE,
                         key=KEY, clock=lambda: round(now[0] * 1e9), confirmed_only=True)
    master = LinkEndpoint(SimTransport(down, now), sender_id="master",
                          sends=MessageType.REFERENCE, key=KEY,
                          clock=lambda: round(now[0] * 1e9) + OFFSET_NS)
    sender = ScanSender(spec, budget_bytes_per_s=budget, sender_id="slave", key=KEY,
                        congestion=congestion)
    scan = _scan_of(preset)
    period_ticks = round(1.0 / spec.rate_hz / TICK_S)
    rep, ref = state(), reference(command=Command.NONE, command_counter=0)
    extra_ms: list[float] = []
    ticks = round(seconds / TICK_S)
    steps = round((seconds + drain_s) / STEP_S)
    states_arrived = 0
    for step in range(steps):
        t = step * STEP_S
        now[0] = t
        assert isinstance(master.transport, SimTransport)
        arrived = up.due(t)
        states_arrived += sum(_SCAN_MARK not in d for d in arrived)
        master.transport.inbox += arrived
        for rx in master.poll() if arrived else ():
            if isinstance(rx.payload, StateReport):
                one_way_ns = rx.recv_ns - OFFSET_NS - rx.header.stamp_ns
                extra_ms.append(one_way_ns / 1e6 - up.delay_s * 1e3)
        if step % REF_EVERY_STEPS == 0:
            master.send(ref)
            master.drain_scans()
        assert isinstance(slave.transport, SimTransport)
        slave.transport.inbox += down.due(t)
        if step % 2 or step // 2 >= ticks:
            continue
        tick = step // 2
        for rx in slave.poll():  # slave.site._poll: the echo of a state is a sample
            h = rx.header
            if rx.confirmed:
                sender.echoed(rx.arrival_ns or rx.recv_ns, h.echo_stamp_ns, h.stamp_ns,
                              h.echo_hold_ns)
        if tick % period_ticks == period_ticks - 1:
            sender.offer(dataclasses.replace(scan, index=tick // period_ticks), t,
                         lambda s: round(s * 1e9))
        state_tick = tick % STATE_EVERY == 0
        if state_tick:
            errors = slave.stats.send_errors
            sender.state_sent(slave.send(rep).header.stamp_ns)
            if slave.stats.send_errors > errors:
                sender.state_send_failed(t)
        sender.send_due(t, slave.send_scan, after_state=state_tick)
    sent = slave.stats.sent + slave.stats.send_errors
    return Squeeze(seconds, sent, states_arrived, slave.stats.send_errors,
                   up.dropped_states if not up.refuse else 0, extra_ms,
                   master.scan_bytes_received, master.scans.counts.complete, up.dropped_scans,
                   sender, slave)
