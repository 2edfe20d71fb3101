"""The fleet behind the one-link interface: formation offsets, commands to all (acked
per vehicle) and to one, the leader's report offset-corrected, a lost vehicle neither
blocking the others nor the commands, and the page's rows per vehicle."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from common.config import ConfigError, ConfigFile
from common.link import Command, Message, Received, Reference
from common.link.protocol import Header
from master.commands import CommandChannel
from master.fleet import FleetConfig, FleetLink, SharedWakeup, Vehicle
from master.session import MasterSession
from master.ui.page import status_html
from master.ui.snapshot import UiSnapshot
from tests.support.link_factories import state


class FakeEndpoint:
    """Records what is sent; delivers the state reports the test queues."""

    def __init__(self) -> None:
        self.sent: list[Reference] = []
        self.inbox: list[Received] = []
        self.key = None
        self.transport = object()

    def send(self, ref: Reference) -> Message:
        self.sent.append(ref)
        return Message(Header("master", 1, len(self.sent), 0), ref)

    def poll(self, max_items: int = 256) -> list[Received]:
        out, self.inbox = self.inbox, []
        return out

    def wait(self, timeout_s: float) -> bool:
        return bool(self.inbox)

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def snapshot(self) -> dict:
        return {"rejected": 0, "rejected_by_reason": {}}

    def close(self) -> None:
        pass

    def report(self, **kw: object) -> None:
        self.inbox.append(Received(Message(Header("slave", 2, len(self.inbox) + 1, 0),
                                           state(**kw)), time.monotonic_ns(), True))


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


OFFSETS = [(0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0)]


def _fleet() -> tuple[FleetLink, list[FakeEndpoint], Clock]:
    eps = [FakeEndpoint() for _ in OFFSETS]
    vs = [Vehicle(f"d{i + 1}", np.array(o), ep, CommandChannel(3))
          for i, (o, ep) in enumerate(zip(OFFSETS, eps, strict=True))]
    clock = Clock()
    return FleetLink(vs, link_timeout_s=0.5, clock=clock), eps, clock



class Queue:
    def __init__(self) -> None:
        self.pending = 0


@pytest.mark.realtime  # a wall-clock bound: not in make test's idle lane
def test_wait_sleeps_on_the_shared_wakeup_and_looks_at_every_vehicles_queue() -> None:
    """Over Zenoh every vehicle's transport sets one event: ``wait`` returns at once when
    any queue holds a datagram, else sleeps on the event; without it, on the leader."""
    eps = [FakeEndpoint() for _ in OFFSETS]
    vs = [Vehicle(f"d{i + 1}", np.array(o), ep, CommandChannel(3))
          for i, (o, ep) in enumerate(zip(OFFSETS, eps, strict=True))]
    event, queues = threading.Event(), (Queue(), Queue(), Queue())
    fleet = FleetLink(vs, wakeup=SharedWakeup(event, queues))
    assert not fleet.wait(0.0)
    queues[2].pending = 1
    eps[0].report()  # the leader's endpoint is not asked
    t0 = time.monotonic()
    assert fleet.wait(5.0) and time.monotonic() - t0 < 1.0
    queues[2].pending = 0
    event.set()  # woken with nothing queued (polled meanwhile): False, event cleared
    assert not fleet.wait(5.0) and not event.is_set()
    assert FleetLink(vs).wait(0.0)  # no wakeup: the leader's endpoint (its report)

def _ref(command: Command = Command.NONE, counter: int = 0) -> Reference:
    return Reference((1.0, 1.5, 0.0), (0.1, 0.0, 0.0), (1, 0, 0, 0), (1, 0, 0, 0), command,
                     counter, pilot="scripted")


def test_fleet_config_and_its_errors() -> None:
    cf = ConfigFile.from_dict({"fleet": {"vehicles": ["a", "b"],
                                         "offsets_m": [[0, 0, 0], [1, 2, 0]]}})
    fc = FleetConfig.from_section(cf.section("fleet"))
    assert fc.vehicles == ("a", "b") and fc.offsets_r_m[1] == (1.0, 2.0, 0.0)
    for bad, match in (({"vehicles": []}, "non-empty"), ({"vehicles": ["a", "a"]}, "repeated"),
                       ({"vehicles": ["a/b"]}, "vehicle ids"),
                       ({"vehicles": ["a", "b"], "offsets_m": [[0, 0, 0]]}, "one"),
                       ({"vehicles": ["a"], "offsets_m": [[0, 0]]}, "entry 0")):
        with pytest.raises(ConfigError, match=match):
            FleetConfig.from_section(ConfigFile.from_dict({"fleet": bad}).section("fleet"))
    default = FleetConfig.from_section(ConfigFile.load("configs/default.toml").section("fleet"))
    assert len(default.vehicles) == 3


def test_each_vehicle_gets_the_virtual_reference_at_its_offset() -> None:
    fleet, eps, _ = _fleet()
    fleet.send(_ref())
    # offsets are in R; in V they are (y_r, z_r, x_r): (0, 1, 0)_r -> (1, 0, 0)_v
    got = [np.array(ep.sent[-1].xi_v) for ep in eps]
    np.testing.assert_allclose(got, [[1.0, 1.5, 0.0], [2.0, 1.5, 0.0], [0.0, 1.5, 0.0]])
    assert all(ep.sent[-1].xi_dot_v == (0.1, 0.0, 0.0) for ep in eps)


def test_commands_to_all_are_acked_per_vehicle_and_lost_vehicles_do_not_block() -> None:
    fleet, eps, clock = _fleet()
    fleet.send(_ref(Command.ARM, 1))
    assert [(ep.sent[-1].command, ep.sent[-1].command_counter) for ep in eps] == [
        (Command.ARM, 1)] * 3
    for ep in eps[:2]:
        ep.report(command_ack=1, xi_r=(0.0, 1.0, 1.0))
    eps[2].report(command_ack=0)
    leader = fleet.poll()
    assert len(leader) == 1  # only the leader's report reaches the session
    assert leader[0].payload.command_ack == 0  # d3 has not acked yet
    np.testing.assert_allclose(fleet.vehicles[0].phantom.report.xi_r, (0, 1, 1))
    eps[2].report(command_ack=1)
    eps[0].report(command_ack=1, xi_r=(0.0, 1.0, 1.0))
    assert fleet.poll()[0].payload.command_ack == 1
    # a vehicle-only command: d2 lands, the others get nothing new
    fleet.command("d2", "land")
    fleet.send(_ref(Command.ARM, 1))
    assert [(ep.sent[-1].command, ep.sent[-1].command_counter) for ep in eps] == [
        (Command.ARM, 1), (Command.LAND, 2), (Command.ARM, 1)]
    with pytest.raises(ValueError, match="no vehicle"):
        fleet.command("d9", "land")
    # d3 goes silent: lost after the timeout; the next fleet command is acked without it
    clock.t += 1.0
    eps[0].report(command_ack=1)
    eps[1].report(command_ack=2)
    fleet.poll()
    assert [v.state for v in fleet.vehicles] == ["up", "up", "lost"]
    fleet.send(_ref(Command.TAKEOFF, 2))
    assert eps[2].sent[-1].command is Command.TAKEOFF  # still sent to it
    eps[0].report(command_ack=2)
    eps[1].report(command_ack=3)
    assert fleet.poll()[0].payload.command_ack == 2
    s = fleet.summary()
    assert s["lost"] == ["d3"] and s["vehicles"]["d3"]["lost_events"] == 1
    assert s["vehicles"]["d2"]["commands_issued"] == ["arm", "land", "takeoff"]


def test_a_vehicle_heard_late_gets_every_command_in_order_from_the_first() -> None:
    """A slave that connects after the others (seen: 0.2 s after the leader, while the
    arm went out) must be armed before it is told to take off: a vehicle never heard
    has acknowledged nothing, so its commands wait for it instead of running out after
    a fixed number of packets (it then sat idle on the ground for the whole square)."""
    fleet, eps, _clock = _fleet()
    fleet.send(_ref(Command.ARM, 1))
    for _ in range(10):  # far more than the 3 repeats of the channel
        for ep in eps[:2]:
            ep.report(command_ack=1)
        fleet.poll()
        fleet.send(_ref(Command.TAKEOFF, 2))
    assert [(ep.sent[-1].command, ep.sent[-1].command_counter) for ep in eps[:2]] == [
        (Command.TAKEOFF, 2)] * 2
    assert (eps[2].sent[-1].command, eps[2].sent[-1].command_counter) == (Command.ARM, 1)
    eps[2].report(command_ack=1)  # d3 comes up and takes the arm
    fleet.poll()
    fleet.send(_ref(Command.TAKEOFF, 2))
    assert (eps[2].sent[-1].command, eps[2].sent[-1].command_counter) == (Command.TAKEOFF, 2)
    assert fleet.summary()["vehicles"]["d3"]["commands_issued"] == ["arm", "takeoff"]


def test_leader_report_is_offset_corrected_and_the_leader_moves_on_when_lost() -> None:
    fleet, eps, clock = _fleet()
    for ep in eps:
        ep.report()
    fleet.poll()
    clock.t += 1.0
    eps[1].report(xi_r=(0.5, 2.0, 1.0))  # d1 silent: lost; d2 (offset y_r = 1) leads
    eps[2].report()
    assert fleet.poll() == []  # d2 became the leader after this poll's reports
    assert fleet.leader.id == "d2"
    eps[1].report(xi_r=(0.5, 2.0, 1.0))
    eps[2].report()
    (rx,) = fleet.poll()
    np.testing.assert_allclose(rx.payload.xi_r, (0.5, 1.0, 1.0))  # offset taken off
    views = fleet.vehicle_views()
    assert [(v.id, v.state, v.leader) for v in views] == [
        ("d1", "lost", False), ("d2", "up", True), ("d3", "up", False)]


def test_page_rows_show_each_vehicle_and_a_lost_one() -> None:
    fleet, eps, clock = _fleet()
    for ep in eps:
        ep.report()
    fleet.poll()
    clock.t += 1.0
    eps[0].report()
    eps[2].report()
    fleet.poll()
    views = fleet.vehicle_views()
    html = status_html(UiSnapshot(0.0, np.zeros(3), fleet=views))
    assert 'data-field="Vehicle d2"' in html and ">lost</b>" in html
    assert html.count(">up</b>") >= 2 and "leader" in html


class Wire:
    def __init__(self) -> None:
        self.sent: list[bytes] = []
        self.inbox: list[bytes] = []

    def send(self, data: bytes) -> bool:
        self.sent.append(data)
        return True

    def poll(self, max_items: int = 256) -> list[bytes]:
        out, self.inbox = self.inbox, []
        return out

    def wait(self, timeout_s: float) -> bool:
        return bool(self.inbox)

    def counters(self) -> dict[str, int]:
        return {}

    def close(self) -> None:
        pass


def test_a_datagram_of_one_vehicle_replayed_on_anothers_key_is_refused() -> None:
    from common.link import LinkEndpoint
    from common.link.protocol import MessageType

    key = b"fleet-test-key-0123456789"
    wires = {n: Wire() for n in ("m1", "m2", "s1", "s2")}
    m = {i: LinkEndpoint(wires[f"m{i}"], sender_id="master", sends=MessageType.REFERENCE,
                         key=key, accept_from="slave") for i in (1, 2)}
    s = {i: LinkEndpoint(wires[f"s{i}"], sender_id="slave", sends=MessageType.STATE,
                         key=key, accept_from="master") for i in (1, 2)}
    for _ in range(3):  # each vehicle's pair has heard each other
        for i in (1, 2):
            s[i].send(state())
            wires[f"m{i}"].inbox += wires[f"s{i}"].sent
            wires[f"s{i}"].sent.clear()
            m[i].poll()
            m[i].send(_ref())
            wires[f"s{i}"].inbox += wires[f"m{i}"].sent
            wires[f"m{i}"].sent.clear()
            assert all(rx.confirmed for rx in s[i].poll())
    m[1].send(_ref(Command.LAND, 9))  # genuine, for vehicle 1 ...
    wires["s2"].inbox += wires["m1"].sent  # ... put on vehicle 2's key
    assert s[2].poll() == []
    assert s[2].stats.rejected["unconfirmed_session"] == 1


class ChannelSink:
    def __init__(self) -> None:
        self.added: list[str] = []
        self.channels: list[str] = []

    def add_channel(self, topic: str, *, like: str) -> None:
        self.added.append(topic)

    def write(self, channel: str, t_s: float, message: dict) -> None:
        self.channels.append(channel)


def test_the_session_records_each_vehicle_through_its_tap_and_keeps_commands_to_all() -> None:
    """The one writer: the fleet hands its per-vehicle reports to the session's recorder
    tap; a page command for "all" is the session's own, one for a vehicle the fleet's."""
    fleet, eps, clock = _fleet()
    sink = ChannelSink()
    s = MasterSession(ConfigFile.load("configs/default.toml"), pilot="hover", link=fleet,
                      clock=clock, recorder=sink)
    assert sink.added == [f"/fleet/d{i}/{c}" for i in (1, 2, 3)
                          for c in ("real/state", "error/position")]
    for ep in eps:
        ep.report()
    s.tick()
    assert [c for c in sink.channels if c.startswith("/fleet/")] == [
        f"/fleet/d{i}/real/state" for i in (1, 2, 3)]
    assert s.fleet_views()[0].id == "d1" and s.fleet_views()[0].leader
    assert not s.operator_for_vehicle("all", "land")
    assert s.operator_for_vehicle("d2", "land")
    s.tick()
    assert eps[1].sent[-1].command is Command.LAND and eps[0].sent[-1].command is not Command.LAND
