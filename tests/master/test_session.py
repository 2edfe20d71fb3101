"""The master session tick by tick with a fake clock and an in-memory link."""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
import pytest

from common.config import ConfigFile
from common.link import Command, LinkEndpoint, MessageType, Mode, StateReport
from common.maths.frames import attitude_v_to_r, vector_v_to_r
from common.maths.quaternion import from_axis_angle
from master.commands import CommandChannel
from master.record.summary import SLAVE_TIMING_REPORTS as SLAVE_LOOP_WINDOW
from master.session import MasterSession

CF = ConfigFile.load("configs/default.toml")


class Pipe:
    """A pair of in-memory transports (what one sends, the other polls)."""

    def __init__(self) -> None:
        self.a: list[bytes] = []
        self.b: list[bytes] = []

    def end(self, inbox: list[bytes], outbox: list[bytes]):
        class T:
            def send(self, data: bytes) -> bool:
                outbox.append(data)
                return True

            def poll(self, max_items: int = 256) -> list[bytes]:
                out = inbox[:max_items]
                del inbox[:max_items]
                return out

            def wait(self, timeout_s: float) -> bool:
                return bool(inbox)

            def counters(self) -> dict[str, int]:
                return {}

            def close(self) -> None:
                pass

        return T()


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_command_channel_holds_each_command_and_repeats_the_last() -> None:
    """Before any state report (no ack known) each command is held ``repeats`` packets."""
    ch = CommandChannel(repeats=3)
    ch.push(Command.ARM)
    ch.push(Command.TAKEOFF)
    got = [ch.next(None) for _ in range(8)]
    assert got[:3] == [(Command.ARM, 1)] * 3
    assert got[3:] == [(Command.TAKEOFF, 2)] * 5
    ch.push(Command.LAND)
    assert ch.next(2) == (Command.LAND, 3)  # acked: no need to wait for the repeats


def test_a_queued_command_waits_for_the_ack_of_the_current_one() -> None:
    """LAND then DISARM at touchdown: DISARM must not go out before the slave has seen
    LAND, however many packets it takes (on a reordering link an early DISARM packet
    would overtake every LAND packet and the slave, newest-only, would never see LAND)."""
    ch = CommandChannel(repeats=3)
    ch.push(Command.ARM)
    assert ch.next(0) == (Command.ARM, 1)
    ch.push(Command.LAND)
    ch.push(Command.DISARM)
    assert [ch.next(0) for _ in range(50)] == [(Command.ARM, 1)] * 50  # ARM not acked yet
    assert ch.next(1) == (Command.LAND, 2)
    assert [ch.next(1) for _ in range(50)] == [(Command.LAND, 2)] * 50  # LAND not acked
    assert ch.next(2) == (Command.DISARM, 3)
    assert ch.next(3) == (Command.DISARM, 3)  # the last one keeps riding


def _linked_session(pilot: str) -> tuple[MasterSession, LinkEndpoint, Clock]:
    """A session whose link ends in an in-memory slave endpoint, on a settable clock."""
    pipe = Pipe()
    clock = Clock()
    ns = lambda: int(clock.t * 1e9)  # noqa: E731
    master_link = LinkEndpoint(pipe.end(pipe.a, pipe.b), sender_id="master",
                               sends=MessageType.REFERENCE, clock=ns)
    slave_link = LinkEndpoint(pipe.end(pipe.b, pipe.a), sender_id="slave",
                              sends=MessageType.STATE, clock=ns)
    return MasterSession(CF, pilot=pilot, link=master_link, clock=clock), slave_link, clock


def test_session_maps_the_phantom_back_and_measures_the_error() -> None:
    s, slave_link, clock = _linked_session("hover")
    refs = []
    xi_v_real = np.array([0.3, 1.2, -0.4])
    q_v_real = from_axis_angle([0, 1, 0], 0.3)
    for k in range(600):
        clock.t = k * 0.01
        s.tick()
        for rx in slave_link.poll():
            refs.append(rx.payload)
        armed = any(r.command is Command.ARM for r in refs)
        mode = Mode.FLYING if any(r.command is Command.TAKEOFF for r in refs) else \
            (Mode.ARMED if armed else Mode.IDLE)
        slave_link.send(StateReport(vector_v_to_r(xi_v_real), (0, 0, 0),
                                    attitude_v_to_r(q_v_real), (0, 0, 0), (0, 0, 0, 0),
                                    mode=mode, armed=armed, loop_hz=500.0,
                                    command_ack=refs[-1].command_counter if refs else 0))
    assert s.phantom is not None
    assert s.phantom.xi_v == pytest.approx(xi_v_real, abs=1e-12)
    assert s.phantom.q_v == pytest.approx(q_v_real, abs=1e-12)
    assert s.error == pytest.approx(s.drone.position - xi_v_real, abs=1e-12)
    assert [c for c in dict.fromkeys((r.command, r.command_counter) for r in refs)] == [
        (Command.NONE, 0), (Command.ARM, 1), (Command.TAKEOFF, 2)]
    assert s.drone.position[1] == pytest.approx(1.5, abs=0.05)   # the hover pilot flew
    summ = s.summary()
    assert summ["refs_sent"] == 600 and summ["states_received"] >= 590
    assert summ["error_samples"] > 0
    # the slave answers at once; the master reads the answer one period (10 ms) later
    assert summ["link_rtt_ms_p50"] == pytest.approx(10.0) == summ["link_rtt_ms_p99"]
    # references carry the virtual state in V
    assert refs[-1].xi_v == pytest.approx(tuple(s.drone.x[0:3]), abs=0.05)


def test_slave_loop_figures_keep_a_bounded_window_however_long_the_flight() -> None:
    """At 100 Hz for hours the session must not keep every report's loop figures: it
    holds the last SLAVE_LOOP_WINDOW and the summary is their median."""
    s, slave_link, clock = _linked_session("hover")
    n = 5 * SLAVE_LOOP_WINDOW
    for k in range(n):
        clock.t = k * 0.01
        slave_link.send(StateReport((0, 0, 0), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0),
                                    (0, 0, 0, 0), loop_hz=100.0 + k,
                                    period_error_p99_ms=0.01 * k))
        s.tick()
        slave_link.poll()
    assert s.counters.states_received == n
    assert len(s.slave_loop_hz_reports) == len(s.slave_period_p99_reports) == SLAVE_LOOP_WINDOW
    last = np.arange(n - SLAVE_LOOP_WINDOW, n)
    summ = s.summary()
    assert summ["slave_loop_hz"] == pytest.approx(100.0 + np.median(last))
    assert summ["slave_period_error_p99_ms"] == pytest.approx(0.01 * np.median(last))


class FakeSlave:
    """The slave's mode machine in miniature: arm, take off, land (1 s to touch down),
    disarm only once down; while flying it holds the floor margin (design §8)."""

    def __init__(self, floor_margin_m: float) -> None:
        self.mode, self.armed, self.ack = Mode.IDLE, False, 0
        self.floor = floor_margin_m
        self.y = 0.0
        self.landing_left_s = 0.0
        self.seen: list[tuple[Command, float]] = []
        self.ignored: list[Command] = []

    def on_reference(self, r, t_s: float) -> None:
        if r.command_counter == self.ack:
            return
        self.ack = r.command_counter
        self.seen.append((r.command, t_s))
        c = r.command
        if c is Command.ARM and self.mode in (Mode.IDLE, Mode.LANDED):
            self.mode, self.armed = Mode.ARMED, True
        elif c is Command.TAKEOFF and self.mode in (Mode.ARMED, Mode.LANDED):
            self.mode = Mode.FLYING
        elif c is Command.LAND and self.mode is Mode.FLYING:
            self.mode, self.landing_left_s = Mode.LANDING, 1.0
        elif c is Command.DISARM and self.mode in (Mode.ARMED, Mode.LANDED):
            self.mode, self.armed = Mode.IDLE, False
        else:
            self.ignored.append(c)

    def step(self, virtual_y: float, dt_s: float) -> None:
        if self.mode is Mode.FLYING:
            self.y = max(virtual_y, self.floor)
        elif self.mode is Mode.LANDING:
            self.landing_left_s -= dt_s
            self.y = max(0.0, self.y - 0.4 * dt_s)
            if self.landing_left_s <= 0.0:
                self.mode, self.y = Mode.LANDED, 0.0


@pytest.mark.parametrize("up_delay_s", [0.0, 0.5], ids=["no-delay", "LAND-late-0.5s"])
def test_landing_is_handed_to_the_slave_at_the_floor_margin_and_disarm_waits(
        up_delay_s: float) -> None:
    """The square's last leg: LAND goes out once, as the virtual drone descends through
    the envelope's floor margin (the slave never follows it lower while flying); the
    flight's error window closes there, and stays closed while the LAND is on its way
    (``up_delay_s``: the slave still reports flying, the virtual drone is still above
    the window's start; it had reopened there, and counted the real drone held at the
    margin against the virtual one going down, for the up-link's delay); the disarm is
    held until the slave is down."""
    s, slave_link, clock = _linked_session("square")
    margin = s.handoff_height_m
    assert margin > 0.0
    slave = FakeSlave(margin)
    virtual_y_at_land = None
    sent_at: dict[int, float] = {}  # the master's LAND, by command counter: when it left
    in_flight: deque[tuple[float, Any]] = deque()
    ys: list[float] = []  # the virtual drone's height, tick by tick
    for k in range(6000):
        clock.t = k * 0.01
        s.tick()
        ys.append(float(s.drone.position[1]))
        for rx in slave_link.poll():
            in_flight.append((clock.t + up_delay_s, rx.payload))
        while in_flight and in_flight[0][0] <= clock.t + 1e-9:
            ref = in_flight.popleft()[1]
            if ref.command is Command.LAND:
                sent_at.setdefault(ref.command_counter, clock.t - up_delay_s)
            before = len(slave.seen)
            slave.on_reference(ref, clock.t)
            if len(slave.seen) > before and slave.seen[-1][0] is Command.LAND:
                virtual_y_at_land = ys[round(sent_at[ref.command_counter] / 0.01)]
        slave.step(s.drone.position[1], 0.01)
        p = s.drone.position
        slave_link.send(StateReport(vector_v_to_r([p[0], slave.y, p[2]]), (0, 0, 0),
                                    (1, 0, 0, 0), (0, 0, 0), (0, 0, 0, 0),
                                    mode=slave.mode, armed=slave.armed, loop_hz=500.0,
                                    command_ack=slave.ack))
        if s.pilot.done and slave.mode is Mode.IDLE:
            break
    cmds = [c for c, _ in slave.seen]
    assert cmds == [Command.ARM, Command.TAKEOFF, Command.LAND, Command.DISARM], cmds
    assert slave.ignored == []                      # nothing sent that the slave refuses
    assert virtual_y_at_land is not None
    assert 0.0 < virtual_y_at_land <= margin + 0.02  # handed off at the margin, in the air
    t_land = dict((c, t) for c, t in slave.seen)
    assert t_land[Command.DISARM] - t_land[Command.LAND] >= 1.0  # after the touchdown
    summ = s.summary()
    # the descent below the margin never counts as an error: only the climb from the
    # error window's start (error_after_takeoff_m) up through the margin does
    assert summ["max_position_error_m"] <= margin - s.cfg.error_after_takeoff_m + 0.01, summ
    assert [e for _, e in s.events].count("flight_on") == 1, s.events
    assert slave.mode is Mode.IDLE


def test_arm_before_any_slave_answered_is_refused_by_the_master_and_said() -> None:
    """An Arm pressed before the link is up would wait in the command slot and be lost
    under the next command (the slave takes no command from before it heard the master):
    the master refuses it, the pilot reads why, and the same Arm once a state has come
    goes out."""
    s, slave_link, clock = _linked_session("hover")
    s.request("arm")
    assert not s.drone.armed
    notice = s.results.notice(s.now())
    assert notice is not None and notice.by == "master"
    assert notice.sentence().startswith("arm refused: no link to the real drone yet")
    assert s.summary()["commands_refused"] == {"refused by the master: arm": 1}
    slave_link.send(StateReport((0, 0, 0), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0),
                                (0, 0, 0, 0), loop_hz=500.0))
    clock.t = 0.01
    s.tick()
    s.request("arm")
    assert s.drone.armed
    s.tick()
    assert any(rx.payload.command is Command.ARM for rx in slave_link.poll())
