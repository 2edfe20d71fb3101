"""SlaveSite with the reference timeline (``[link] playout = "timeline"``) in simulated
time: the failsafe keeps its times on outages, and a moving reference is played smoothly
at t − H instead of as it came."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from common.config import ConfigFile
from common.link import Command, Mode, Received, Reference
from common.link.playout import PlayoutConfig
from common.link.protocol import Header, Message
from common.link.timeline import ReferenceTimeline, TimelineConfig
from common.maths.quaternion import IDENTITY
from slave.site import SlaveSite, load_parts
from tests.support.fake_slave_link import PERIOD_NS, FakeLink
from tests.support.slave_process import ROOT, virtual_target

MS = 1_000_000


class TimelineLink(FakeLink):
    """The fake link with the endpoint's ``arrivals`` (every reference as it arrives)."""

    def __init__(self) -> None:
        super().__init__()
        self.arrivals: deque[Received] = deque()
        self.buffer_holds = False  # the endpoint's buffer hands nothing on (it holds)

    def deliver_sent(self, ref: Reference, sent_ns: int, now_ns: int) -> None:
        self.seq += 1
        h = Header("master", 7, self.seq, sent_ns)
        rx = Received(Message(h, ref), now_ns, True, arrival_ns=now_ns, sent_local_ns=sent_ns,
                      one_way_ns=now_ns - sent_ns)
        if not self.buffer_holds:
            self.inbox.append(rx)
        self.arrivals.append(rx)
        self.stats.accepted += 1


class Sim:
    def __init__(self, *, timeline: bool) -> None:
        params, gains, cfg = load_parts(ConfigFile.load(ROOT / "configs" / "default.toml"))
        self.link = TimelineLink()
        tl = ReferenceTimeline(TimelineConfig(), PlayoutConfig()) if timeline else None
        self.site = SlaveSite(cfg, params, gains, self.link, timeline=tl,
                              arrivals=self.link.arrivals if timeline else None)
        self.t_ns = 10**12
        self.counter = 0
        self.command = Command.NONE
        self.modes: list[tuple[float, Mode, str]] = []
        self.last_rx_s = 0.0
        self.circle = False
        self.pending: list[tuple[int, int, Reference]] = []  # (arrival, sent, reference)

    def xi_v(self, t_ns: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        target = virtual_target((0.0, 0.0, 1.2))
        if not self.circle:
            return tuple(target), (0.0, 0.0, 0.0)
        w, t = 1.0, t_ns / 1e9  # a 0.5 m circle at 0.5 m/s in the virtual frame's x-z
        return ((target[0] + 0.5 * np.cos(w * t), target[1], target[2] + 0.5 * np.sin(w * t)),
                (-0.5 * w * np.sin(w * t), 0.0, 0.5 * w * np.cos(w * t)))

    def run(self, seconds: float, *, send: bool = True, delay_ms: float = 40.0) -> None:
        pending = self.pending
        for _ in range(round(seconds * 500)):
            self.t_ns += PERIOD_NS
            if send and self.t_ns // PERIOD_NS % 5 == 0:  # 100 Hz, 40 ms ± 10 ms late
                xi, v = self.xi_v(self.t_ns)
                ref = Reference(xi, v, IDENTITY, IDENTITY, self.command, self.counter)
                jitter = (self.t_ns // PERIOD_NS * 7919 % 21 - 10) * MS if delay_ms else 0
                pending.append((self.t_ns + round(delay_ms * MS) + jitter, self.t_ns, ref))
            pending.sort(key=lambda p: p[0])
            while pending and pending[0][0] <= self.t_ns:
                _, sent, ref = pending.pop(0)
                self.last_rx_s = self.t_ns / 1e9
                self.link.deliver_sent(ref, sent, self.t_ns)
            self.site.tick(self.t_ns / 1e9, self.t_ns)
            ms = self.site.mode
            if not self.modes or self.modes[-1][1:] != (ms.mode, ms.failsafe):
                self.modes.append((self.t_ns / 1e9, ms.mode, ms.failsafe))

    def fly(self) -> None:
        self.counter, self.command = 1, Command.ARM
        self.run(0.1)
        self.counter, self.command = 2, Command.TAKEOFF
        self.run(8.0)
        assert self.site.mode.mode is Mode.FLYING

    def when(self, mode: Mode, after_s: float) -> float:
        return next(t for t, m, _ in self.modes if m is mode and t > after_s)


@pytest.mark.parametrize("outage_s", [0.35, 0.8])
def test_the_failsafe_keeps_its_times_on_outages(outage_s: float) -> None:
    times = []
    for timeline in (False, True):
        s = Sim(timeline=timeline)
        s.fly()
        s.run(outage_s, send=False)
        t_lost = s.last_rx_s  # the last arrival: those in flight land in the outage
        s.run(1.0)
        if outage_s < 0.5:
            assert all(m is Mode.FLYING for t, m, _ in s.modes if t > t_lost), s.modes
            times.append(None)
        else:
            hold = s.when(Mode.HOLD, t_lost)
            assert hold - t_lost == pytest.approx(0.5, abs=0.0021)
            times.append(hold - t_lost)
    assert times[0] == times[1]
    assert s.site.timeline is not None and s.site.timeline.counts.played > 0


def test_a_moving_reference_is_played_without_steps_at_t_minus_h() -> None:
    s = Sim(timeline=True)
    s.fly()
    s.circle = True
    s.run(1.0)
    steps, ages = [], []
    prev = None
    for _ in range(1000):
        s.run(0.002)
        p = s.site._played
        assert p is not None
        if prev is not None:
            steps.append(float(np.linalg.norm(p.xi - prev)))
        prev = p.xi
        ages.append(s.site.last_ref_age_ms)
    tl = s.site.timeline
    assert tl is not None and tl.H_ns is not None
    assert s.site.mode.mode is Mode.FLYING
    # H at its floor, the median of d + Δ: the sample after an interval's start has come
    # about half the time there, and nearly always by its end (85 % interpolated)
    assert tl.counts.interpolated > 0.8 * tl.counts.played
    # 0.5 m/s × 2 ms = 1 mm per tick; the references came 30-50 ms late and out of order
    assert max(steps) < 1.5e-3, max(steps)
    assert np.median(ages) == pytest.approx(tl.H_ns / 1e6, abs=1.0)
    assert 50 <= tl.H_ns / 1e6 <= 62  # p98 of 30..50 ms, + the 10 ms interval at most
    assert tl.counts.stale / tl.counts.inserted <= 0.02
    st = s.site.report()  # what the page shows (wire v5): the H applied
    assert (st.playout, st.playout_ms) == ("timeline", round(tl.H_ns / 1e6))  # whole ms
    assert st.late_fraction == pytest.approx(tl.counts.late_fraction, abs=5e-5)
    assert st.extrapolated_fraction == pytest.approx(tl.counts.extrapolated_fraction,
                                                     abs=5e-5)


def test_without_the_timeline_the_report_says_off() -> None:
    s = Sim(timeline=False)
    s.fly()
    st = s.site.report()
    assert (st.playout, st.playout_ms, st.late_fraction) == ("off", None, 0.0)


def test_in_an_outage_the_reference_age_grows_as_without_the_timeline() -> None:
    """The age the slave reports (the master's lead and the outage tests read it) is that
    of what it knows of the played instant: H while interpolating, and from the newest
    reference on once it plays past it."""
    ages = []
    for timeline in (False, True):
        s = Sim(timeline=timeline)
        s.fly()
        s.run(0.3, send=False)
        ages.append(s.site.last_ref_age_ms)
    no_tl, tl = ages
    assert no_tl is not None and tl is not None
    assert no_tl > 250 and abs(tl - no_tl) < 15.0, ages  # the 40 ms ± 10 in flight


def test_while_references_arrive_a_holding_buffer_is_no_link_loss() -> None:
    """With the timeline the failsafe times run from the newest reference to arrive, as
    without a buffer: the completeness-first buffer beside it (which still orders the
    commands) may hold its stream for a while (switching on, a heavy tail), and that is
    not silence. When the arrivals stop too, the hold comes 0.5 s after the last one."""
    s = Sim(timeline=True)
    s.fly()
    s.link.buffer_holds = True
    s.run(1.0)  # 1 s of references arriving, none handed on by the buffer
    assert s.site.mode.mode is Mode.FLYING, s.modes
    s.run(0.8, send=False)
    t_lost = s.last_rx_s
    hold = s.when(Mode.HOLD, t_lost)
    assert hold - t_lost == pytest.approx(0.5, abs=0.0021)
