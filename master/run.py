"""Run: announce what started, then tick the session at the link rate until the end.

:func:`announce` says on stdout what runs (pilot, transport, relay, compensation, slave,
page, log); :func:`run` ticks the session on :class:`common.timing.FixedRateLoop` until
Ctrl-C, ``--duration`` of link time, or a slave that never reports or dies, and fills in
:class:`Flight` (what the loop measured) for :mod:`master.report`.
"""

from __future__ import annotations

import logging
import signal
import sys
import time
from dataclasses import dataclass, replace
from types import FrameType
from typing import TYPE_CHECKING, Any

from common.control.ground_loop import ControlMode
from common.link import StateReport
from common.link.cli import describe
from common.realtime import request_realtime
from common.rounding import rounded
from common.stats import RollingWindow
from common.timing import FixedRateLoop
from master.cli import Setup
from master.session import MasterSession
from master.status import StatusLog
from master.ui.config import UiConfig
from master.wiring import Parts

if TYPE_CHECKING:
    from master.ui.bridge import UiBridge

log = logging.getLogger("master")


class StopFlag:
    def __init__(self) -> None:
        self.signal: str | None = None

    def handle(self, signum: int, _frame: FrameType | None) -> None:
        if self.signal is not None:  # second Ctrl-C: stop now
            raise KeyboardInterrupt
        self.signal = signal.Signals(signum).name


class LoopTiming:
    """How punctual the master's loop is: the period between tick starts and the
    overruns (a tick that starts more than one period after its scheduled time).

    ``started(now, scheduled)`` once per tick; bounded memory (the last ``window``
    periods for the percentiles, the counts over the whole run)."""

    def __init__(self, period_s: float, window: int = 60_000) -> None:
        self.period_s = period_s
        self.ticks = 0
        self.overruns = 0
        self.max_late_s = 0.0
        self._periods = RollingWindow(window)  # s
        self._last: float | None = None
        self._first: float | None = None

    def started(self, now: float, scheduled: float) -> None:
        self.ticks += 1
        if self._last is not None:
            self._periods.append(now - self._last)
        else:
            self._first = now
        self._last = now
        late = now - scheduled
        if late > self.period_s:
            self.overruns += 1
        self.max_late_s = max(self.max_late_s, late)

    def recent_periods_s(self) -> list[float]:
        """The tick periods in the window, oldest first (s)."""
        return list(self._periods)

    def summary(self) -> dict[str, Any]:
        p50, p99, p100 = self._periods.percentiles([50, 99, 100], of=lambda v: v * 1e3) \
            or [0.0, 0.0, 0.0]  # ms
        span = (self._last or 0.0) - (self._first or 0.0)
        return {
            "loop_hz": rounded((self.ticks - 1) / span if span > 0 else None, 2),
            "loop_period_ms_p50": rounded(p50, 3),
            "loop_period_ms_p99": rounded(p99, 3),
            "loop_period_ms_max": rounded(p100, 3),
            "loop_overruns": self.overruns,
            "loop_max_late_ms": rounded(1e3 * self.max_late_s, 3),
        }


@dataclass
class Flight:
    """What the loop measured: when the link came up, its timing, the exit status."""

    exit_code: int = 0
    t_link_up: float | None = None
    timing: LoopTiming | None = None
    ui_stats: dict[str, Any] | None = None
    page_fleet: dict[str, Any] | None = None


def announce(setup: Setup, parts: Parts) -> None:
    """What started, on stdout: pilot, transport, relay, compensation, slave, page, log."""
    lcfg, fcfg, session, relay = setup.lcfg, setup.fcfg, parts.session, parts.relay
    assert session is not None
    where = describe(lcfg if fcfg is None else replace(lcfg, zenoh_listener="master"),
                     "master", peer_port=parts.peer_port)
    say(f"master: pilot {setup.pilot_name}, " + (
        "training mode: the virtual drone alone (no slave, no link)" if parts.link is None
        else f"transport {where}, HMAC {'on' if lcfg.authenticated else 'off'}"))
    if fcfg is not None and parts.link is not None:
        say(f"master: fleet of {len(fcfg.vehicles)}: " + ", ".join(
            f"{v} at {list(o)} m" for v, o in zip(fcfg.vehicles, fcfg.offsets_r_m,
                                                  strict=True)))
    if relay is not None:
        what = (f"{relay.impairment.up} / {relay.impairment.down}"
                if relay.schedule is None else f"schedule {relay.schedule}")
        say(f"master: impairment relay up: {what} (master -> "
            f":{relay.ports.master_sends_to}, slave -> :{relay.ports.slave_sends_to})")
    say(f"master: {session.compensation.describe()}")
    ground = session.compensation.cfg.mode == ControlMode.GROUND
    if ground and lcfg.playout.mode == "off":
        log.warning("ground control without a playout buffer: the slave applies each F_u "
                    "at whatever delay it took; use the default playout (its buffer holds "
                    "F_u at an adaptive H) or --set link.playout='\"on\"' "
                    "--set link.playout_ms=<H> for a fixed loop delay")
    elif ground:
        say(f"master: loop delay h = H_up + H_down ≈ {2 * lcfg.playout.fixed_ms:.0f} ms "
            f"(fixed playout {lcfg.playout.fixed_ms:g} ms each way) + sampling")
    if parts.slave is not None:
        say(f"master: slave started, pid {parts.slave.pid}, log {parts.slave.log_path}")
        say(f"master: slave {_slave_realtime(parts.slave.realtime)}")
    if parts.ui is not None:
        from master.ui_exposure import page_warning

        ucfg = UiConfig.from_section(setup.cf.section("ui", required=False))
        warning = page_warning(ucfg.host, ucfg.port)
        if warning:
            say(warning)
            log.warning("%s", warning)
        say(f"UI: {parts.ui.url}")
    say(f"master: log {setup.log_path}" + (f", flight record {setup.args.record}"
                                           if setup.args.record else ""))


def say(line: str) -> None:
    """A CLI line on stdout, flushed (a parent process reads it as it comes)."""
    print(line, flush=True)


def run(setup: Setup, parts: Parts, flight: Flight, stop: StopFlag) -> None:
    """Tick the session at ``[link] rate_hz`` on :class:`common.timing.FixedRateLoop`
    until Ctrl-C, ``--duration`` of link time, a slave that never reports or dies."""
    args, mcfg, session, link, ui = setup.args, setup.mcfg, parts.session, parts.link, parts.ui
    assert session is not None
    # wait on the link between ticks: receive stamps, RTT and phantom not held a period
    loop = FixedRateLoop(setup.lcfg.rate_hz, spin_s=0.0, resync_after_periods=10,
                         clock=time.monotonic,
                         sleep=lambda dt_s: _wait_until(session, time.monotonic() + dt_s))
    # The page's render thread shares the GIL with this loop: hand the GIL over
    # every 1 ms (default 5 ms) so the 100 Hz ticks are not delayed behind it.
    sys.setswitchinterval(0.001)
    if args.realtime is not None:
        _, msg = request_realtime(args.realtime, reset_on_fork=True)
        log.info("realtime (loop thread; children do not inherit it): %s", msg)
    session.restart_clock()
    t_start = time.monotonic()
    ui_every = max(1, round(setup.lcfg.rate_hz / mcfg.ui_rate_hz))
    timing = flight.timing = LoopTiming(loop.period_s)
    status = StatusLog(args.status, args.status_every) if args.status else None
    while stop.signal is None:
        t = loop.wait()
        assert loop.deadline is not None
        timing.started(t, loop.deadline)
        session.tick()  # link in, pilot, drone, reference out, prediction, record
        now = time.monotonic()
        if flight.t_link_up is None and (session.phantom is not None or link is None):
            flight.t_link_up = now  # training: the flight time counts from the start
            if link is not None:
                log.info("link up after %.2f s (slave mode %s)", now - t_start,
                         session.slave_mode)
        if ui is not None:
            _ui_step(ui, session, ui_every)
        if status is not None and status.due(now):
            _status_line(status, now, timing, session)
        if args.duration is not None and flight.t_link_up is not None \
                and now - flight.t_link_up >= args.duration:
            break
        if flight.t_link_up is None and now - t_start > mcfg.slave_startup_timeout_s \
                and (args.spawn_slave or args.duration is not None):
            log.error("no state report from the slave within %.0f s",
                      mcfg.slave_startup_timeout_s)
            flight.exit_code = 1
            break
        if parts.slave is not None and not parts.slave.alive():
            log.error("the slave exited (code %s)", parts.slave.exit_code())
            flight.exit_code = 1
            break
    if status is not None:
        status.close()
    if stop.signal is not None:
        log.info("stopping (%s)", stop.signal)


def _status_line(status: StatusLog, now: float, timing: LoopTiming,
                 session: MasterSession) -> None:
    """One ``--status`` line from the loop's timing and the session's public numbers."""
    rx = session.latest_rx
    rep = rx.payload if rx is not None else None
    slave = None if not isinstance(rep, StateReport) else {
        "mode": rep.mode.value, "loop_hz": rounded(rep.loop_hz, 2),
        "period_error_p99_ms": rounded(rep.period_error_p99_ms, 4),
        "overruns": rep.overruns}
    ls = session.link_snapshot()
    link = {k: ls.get(k) for k in ("rtt_ms_p50", "rtt_ms_p99", "accepted", "lost",
                                   "loss_ratio")} if ls else None
    e = session.errors
    status.write(now, ticks=timing.ticks, overruns=timing.overruns,
                 recent_periods_s=timing.recent_periods_s(), err_n=e.n,
                 err_sum_sq=e.sum_sq, err_max=e.max, slave=slave, link=link)


def _wait_until(session: MasterSession, deadline: float) -> None:
    """Sleep until ``deadline``, draining the link as soon as a datagram arrives (so the
    receive stamps, the RTT and the phantom are not delayed by the tick period)."""
    link = session.link
    while (remaining := deadline - time.monotonic()) > 0:
        if link is None:
            time.sleep(remaining)
            return
        if link.wait(remaining):
            session.poll_link()


def _slave_realtime(requested: bool) -> str:
    """What the spawned slave's 500 Hz loop runs with, in one phrase."""
    if not requested:
        return "at normal priority (add --realtime for SCHED_FIFO)"
    from common.realtime import realtime_permitted

    ok, msg = realtime_permitted()
    return ("asked for SCHED_FIFO (--realtime): permitted" if ok else
            f"asked for SCHED_FIFO (--realtime) but it is not permitted: {msg}")


def _ui_step(ui: UiBridge, session: MasterSession, every: int) -> None:
    ui.drain()
    if session.counters.ticks % every == 0:
        ui.publish()
