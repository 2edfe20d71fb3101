"""SlaveSite in-process with a fake link and simulated time: a whole flight, exactly timed."""

from __future__ import annotations

from collections import Counter
from dataclasses import replace

import numpy as np
import pytest

from common.config import ConfigFile
from common.link import Command, Mode, Received, Reference, StateReport
from common.maths.quaternion import IDENTITY
from slave.site import SlaveSite, load_parts
from tests.support.fake_slave_link import PERIOD_NS, FakeLink
from tests.support.slave_process import ROOT, virtual_target

TARGET_R = (0.5, -0.3, 1.2)


class Sim:
    def __init__(self, *, bounded: bool = True) -> None:
        params, gains, cfg = load_parts(ConfigFile.load(ROOT / "configs" / "default.toml"))
        if not bounded:  # the thesis's law, no own box
            cfg = replace(cfg, envelope=None)
        self.link = FakeLink()
        self.site = SlaveSite(cfg, params, gains, self.link)
        self.t_ns = 10**12
        self.counter = 0
        self.command = Command.NONE
        self.xi_v = virtual_target(TARGET_R)
        self.timeline: list[tuple[float, Mode, str]] = []
        self.last_rx_s = 0.0

    def run(self, seconds: float, *, send: bool = True) -> StateReport:
        for k in range(round(seconds * 500)):
            self.t_ns += PERIOD_NS
            if send and k % 5 == 0:  # references at 100 Hz
                self.last_rx_s = self.t_ns / 1e9
                self.link.deliver(Reference(self.xi_v, (0, 0, 0), IDENTITY, IDENTITY,
                                            self.command, self.counter), self.t_ns)
            self.site.tick(self.t_ns / 1e9, self.t_ns)
            ms = self.site.mode
            if not self.timeline or self.timeline[-1][1:] != (ms.mode, ms.failsafe):
                self.timeline.append((self.t_ns / 1e9, ms.mode, ms.failsafe))
        return self.site.report()

    def issue(self, cmd: Command) -> None:
        self.counter += 1
        self.command = cmd

    def when(self, mode: Mode) -> float:
        return next(t for t, m, _ in self.timeline if m is mode)


def test_the_state_reports_carry_each_commands_result_and_the_summary_keeps_them() -> None:
    s = Sim()
    s.issue(Command.ARM)
    st = s.run(0.1)
    assert (st.command_ack, st.command_result, st.command_reason) == (1, "done", "")
    s.issue(Command.TAKEOFF)
    assert s.run(0.5).command_result == "accepted"  # climbing
    assert s.run(7.5).command_result == "done"  # flying
    s.issue(Command.DISARM)
    st = s.run(0.1)
    assert (st.mode, st.command_ack, st.command_result, st.command_reason) == (
        Mode.FLYING, 3, "refused", "flying")
    sm = s.site.summary()
    assert sm["command_refusals"] == {"refused: flying": 1}
    assert [(r["command"], r["result"]) for r in sm["command_results"]] == [
        ("arm", "done"), ("takeoff", "accepted"), ("takeoff", "done"), ("disarm", "refused")]


def test_a_flight_controller_that_refuses_to_arm_aborts_the_arm_on_the_wire(
        monkeypatch: pytest.MonkeyPatch) -> None:
    s = Sim()
    s.issue(Command.ARM)
    assert s.run(0.1).command_result == "done"
    monkeypatch.setattr(type(s.site.vehicle), "arm_refusals", property(lambda self: 1))
    st = s.run(0.1)
    assert (st.command_result, st.command_reason) == ("aborted", "fc_refused")
    assert s.site.summary()["command_refusals"] == {"aborted: fc_refused": 1}


def _err(st: StateReport) -> float:
    return float(np.linalg.norm(np.asarray(st.xi_r) - TARGET_R))


def test_flight_and_failsafe_in_simulated_time() -> None:
    s = Sim()
    assert s.run(0.1).mode is Mode.IDLE
    s.issue(Command.ARM)
    st = s.run(0.1)
    assert st.mode is Mode.ARMED and st.armed and st.xi_r == (0.0, 0.0, 0.0)
    assert np.all(np.asarray(st.rotor_speeds_rad_s) > 0)  # idle spin
    s.issue(Command.TAKEOFF)
    st = s.run(8.0)
    assert st.mode is Mode.FLYING and _err(st) < 0.01, st
    t_fly = s.when(Mode.FLYING) - s.when(Mode.TAKEOFF)
    assert 2.0 < t_fly < 6.0  # 1.25 m at 0.5 m/s, then capture
    assert st.ref_age_ms == pytest.approx(1.0, abs=10.0)
    assert st.command_ack == 2 and st.refs_accepted > 0
    assert len(s.link.sent) == pytest.approx(8.2 * 100, abs=3)  # 100 Hz reports

    t_lost = s.last_rx_s
    st = s.run(0.49, send=False)
    assert st.mode is Mode.FLYING
    st = s.run(0.02, send=False)
    assert st.mode is Mode.HOLD and st.failsafe == "link_lost_hold"
    assert s.when(Mode.HOLD) - t_lost == pytest.approx(0.5, abs=0.0021)
    st = s.run(4.6, send=False)
    assert st.mode is Mode.LANDING and st.failsafe == "link_lost_land"
    assert s.when(Mode.LANDING) - t_lost == pytest.approx(5.0, abs=0.0021)
    st = s.run(5.0, send=False)
    assert st.mode is Mode.LANDED and not st.armed
    assert st.xi_r[2] == 0.0 and np.allclose(st.xi_r[:2], TARGET_R[:2], atol=0.05)
    assert st.rotor_speeds_rad_s == (0.0, 0.0, 0.0, 0.0)
    t_touch = s.when(Mode.LANDED) - s.when(Mode.LANDING)
    assert t_touch == pytest.approx(1.2 / 0.4, abs=0.5)  # the landing speed
    summary = s.site.summary()
    assert summary["failsafe_events"] == {"link_lost_hold": 1, "link_lost_land": 1}
    assert Counter(t["to"] for t in summary["transitions"])["landed"] == 1


def test_the_own_box_keeps_a_basement_reference_above_the_floor_margin() -> None:
    s = Sim()
    s.xi_v = virtual_target((0.0, 0.0, -1.0))  # the pilot asks for the basement
    s.issue(Command.ARM)
    s.run(0.1)
    s.issue(Command.TAKEOFF)
    st = s.run(4.0)
    assert st.mode is Mode.FLYING  # take-off went to take-off altitude first
    lowest = 10.0
    for _ in range(30):
        st = s.run(0.1)
        lowest = min(lowest, st.xi_r[2])
    floor = s.site.cfg.envelope.floor_margin_m
    assert lowest > floor - 0.02 and st.xi_r[2] == pytest.approx(floor, abs=0.01)
    summary = s.site.summary()
    assert summary["ground_contacts_flying"] == 0  # (the take-off starts on the floor)
    assert summary["time_at_limits_s"]["box"] > 2.9  # clamped all the time it flew
    assert summary["min_flying_altitude_m"] == pytest.approx(lowest, abs=0.01)


def test_never_below_the_floor_without_the_envelope() -> None:
    s = Sim(bounded=False)
    s.xi_v = virtual_target((0.0, 0.0, -1.0))
    s.issue(Command.ARM)
    s.run(0.1)
    s.issue(Command.TAKEOFF)
    st = s.run(4.0)
    assert st.mode is Mode.FLYING
    lowest = 10.0
    for _ in range(30):
        st = s.run(0.1)
        lowest = min(lowest, st.xi_r[2])
    assert lowest == 0.0 and st.xi_r[2] == 0.0  # sitting on the floor, not through it
    assert s.site.vehicle.ground_contacts > 0
    summary = s.site.summary()
    assert summary["bounded_law"] is False and summary["own_box"] is False
    assert summary["ground_contacts_flying"] > 0
    assert summary["time_at_limits_s"] == {"tilt": 0.0, "thrust": 0.0, "rate": 0.0,
                                           "box": 0.0, "speed": 0.0}


class ArrivalLink(FakeLink):
    """A link whose datagrams arrive at given clock times while the slave idles."""

    def __init__(self, clock: list[float], arrivals: list[float]) -> None:
        super().__init__()
        self.clock = clock
        self.arrivals = sorted(arrivals)
        self.polled_at: list[float] = []

    def wait(self, timeout_s: float) -> bool:
        due = [t for t in self.arrivals if t <= self.clock[0] + timeout_s]
        if not due:
            self.clock[0] += timeout_s
            return False
        self.clock[0] = max(self.clock[0], due[0])
        return True

    def poll(self, max_items: int = 256) -> list[Received]:
        while self.arrivals and self.arrivals[0] <= self.clock[0] and max_items > 0:
            self.arrivals.pop(0)
            self.polled_at.append(self.clock[0])
            self.deliver(Reference(virtual_target(TARGET_R), (0, 0, 0), IDENTITY, IDENTITY),
                         round(self.clock[0] * 1e9))
            max_items -= 1
        return super().poll(max_items=256)


def test_idle_takes_datagrams_on_arrival_and_returns_by_its_deadline() -> None:
    """Between ticks the slave polls each datagram as it arrives (so the echoed stamp and
    the reference age exclude the loop period) and still returns when the time is up."""
    params, gains, cfg = load_parts(ConfigFile.load(ROOT / "configs" / "default.toml"))
    clock = [100.0]
    link = ArrivalLink(clock, arrivals=[100.0003, 100.0011])
    site = SlaveSite(cfg, params, gains, link)
    site.idle(0.0018, clock=lambda: clock[0])
    assert link.polled_at == [pytest.approx(100.0003), pytest.approx(100.0011)]
    assert clock[0] == pytest.approx(100.0018)
    got = site._poll()
    assert [rx.recv_ns for rx in got] == [round(100.0003e9), round(100.0011e9)]
    assert site._poll() == []  # taken once
