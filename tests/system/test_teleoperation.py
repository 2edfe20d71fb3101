"""End to end: real master and slave processes, real sockets on 127.0.0.1.

Each test uses fresh ports, its own log directory and kills every process it started.
Independent flights fly two at a time (:mod:`tests.support.pairs`): the UDP and the
Zenoh loopback square; the master restart and the garbage flood; the virtual joystick
and the pilot who stops.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import msgpack
import pytest

from common.link import Command, Reference, StateReport
from common.link.codec import encode, seal
from common.link.protocol import Header, Message
from tests.support.collisions import assert_no_collision
from tests.support.pairs import Outcomes, fly_two_at_a_time
from tests.support.processes import (
    ROOT,
    SHORT_SQUARE,
    Ports,
    Proc,
    master_cmd,
    read_json,
    slave_cmd,
    stop_after_disarm,
    wait_for,
)
from tests.support.robustness import udp_drops
from tests.support.virtual_pad import ATTACH_VIRTUAL_PAD

pytestmark = pytest.mark.slow

KEY_ENV = "QUADTELE_TEST_KEY"


def _assert_clean_flight(s: dict, *, min_path_m: float, max_lost: int = 0) -> None:
    assert s["states_received"] > 0.9 * 100 * s["duration_s"] * 0.9
    assert s["virtual_path_length_m"] >= min_path_m
    assert s["rms_position_error_m"] is not None and s["rms_position_error_m"] <= 0.15, s
    assert s["max_position_error_m"] <= 0.40, s
    assert s["failsafe_events"] == 0, s
    assert_no_collision(s.get("slave"))
    assert s["link_lost_down"] <= max_lost, s["link_lost_down"]
    assert s["mission_done"] is True
    assert s["commands_issued"] == ["arm", "takeoff", "land", "disarm"]
    # wire v3: every command came back carried out, none refused
    assert s["commands_refused"] == {}, s["command_results"]
    assert {(r["command"], r["result"]) for r in s["command_results"]} >= {
        ("arm", "done"), ("takeoff", "done"), ("land", "done")}, s["command_results"]
    assert s["slave_final_mode"] in ("idle", "landed")
    assert s["slave_loop_hz"] == pytest.approx(500.0, rel=0.05)


#: The link's RTT (time on the wire both ways, the peer's hold removed) on one host.
LOOPBACK_RTT_P50_MS = 20.0


def _fly_loopback_square(transport: str) -> Callable[[Path], tuple[int, str, Path]]:
    def fly(tmp_path: Path) -> tuple[int, str, Path]:
        ports = Ports()
        summary = tmp_path / "loop.json"
        rec = tmp_path / "flight.mcap"
        with Proc(master_cmd(tmp_path, ports, "--pilot", "square", "--spawn-slave",
                             "--transport", transport, "--duration", "20", "--summary",
                             str(summary), "--record", str(rec), sets=SHORT_SQUARE),
                  log=tmp_path / "master.out") as m:
            rc = stop_after_disarm(m, 60)
            out = m.output()
        return rc, out, tmp_path
    return fly


@pytest.fixture(scope="module")
def loopback_flights(request: pytest.FixtureRequest,
                     tmp_path_factory: pytest.TempPathFactory) -> Outcomes:
    """The UDP and the Zenoh loopback square, at the same time (independent ports/dirs)."""
    return fly_two_at_a_time(request, tmp_path_factory, {
        f"test_loopback_square_flight[{t}]": _fly_loopback_square(t) for t in ("udp", "zenoh")})


@pytest.fixture(scope="module")
def flights(request: pytest.FixtureRequest,
            tmp_path_factory: pytest.TempPathFactory) -> Outcomes:
    """Four independent flights of this module, two at a time, the longest first: the
    master restart with the garbage flood, then the virtual joystick with the pilot who
    stops (the functions are defined below, next to their tests)."""
    return fly_two_at_a_time(request, tmp_path_factory, {
        "test_master_restart_mid_flight_slave_holds_then_follows_again":
            _fly_with_a_master_restart,
        "test_garbage_and_forged_datagrams_are_rejected_and_harmless": _fly_through_garbage,
        "test_virtual_joystick_drives_the_master": _fly_the_virtual_joystick,
        "test_pilot_stops_mid_flight_slave_holds_then_lands": _fly_until_the_pilot_stops,
    })


@pytest.mark.parametrize("transport", ["udp", "zenoh"])
def test_loopback_square_flight(loopback_flights: Outcomes, request: pytest.FixtureRequest,
                                transport: str) -> None:
    rc, out, tmp_path = loopback_flights.take(request.node.name)
    summary = tmp_path / "loop.json"
    rec = tmp_path / "flight.mcap"
    assert rc == 0, out[-3000:]
    s = read_json(summary)
    assert s["transport"] == transport
    # 1.5 m square + 2 × 1.2 m up/down = 8.4 m
    _assert_clean_flight(s, min_path_m=8.0)
    assert s["datagrams_rejected"] == 0
    assert s["refs_sent"] >= 1500
    print(f"\n{transport}: RTT p50 {s['link_rtt_ms_p50']} ms, p99 {s['link_rtt_ms_p99']} ms")
    assert 0.0 < s["link_rtt_ms_p50"] <= LOOPBACK_RTT_P50_MS, s["link_rtt_ms_p50"]
    assert s["slave"]["refs_rejected"] == 0
    # the printed start-up lines
    assert "master: pilot square" in out and "master: slave started" in out
    # the flight log plots
    from lab.plots.flight import make_plots

    pngs = make_plots(rec, tmp_path / "plots")
    assert all(p.stat().st_size > 10_000 for p in pngs)


def _forged_reference(sender: str) -> bytes:
    h = Header(sender, 0x1234, 1, time.monotonic_ns())
    ref = Reference((0, 50, 0), (0, 0, 0), (1, 0, 0, 0), (1, 0, 0, 0), Command.LAND, 99)
    return encode(Message(h, ref), None)


def _forged_state(sender: str) -> bytes:
    h = Header(sender, 0x4321, 1, time.monotonic_ns())
    st = StateReport((9, 9, 9), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (0, 0, 0, 0))
    return encode(Message(h, st), None)


# at a keyed receiver: raw bytes are bad_mac (too_large over 1024 B); msgpack sealed with
# a CRC-32 trailer as a keyless sender would send it is missing_mac (a map) or bad_mac
GARBAGE = [
    b"", b"\x00" * 7, b"hello", os.urandom(64), os.urandom(2000),
    seal(msgpack.packb({"v": 1, "t": "ref"})), seal(msgpack.packb([1, 2, 3])),
    seal(msgpack.packb({"v": 99, "t": "state", "s": "slave"})),
]


@dataclass
class GarbageFlight:
    rc: int
    output: str
    summary: dict
    sent: dict[str, int]
    #: the kernel's receive-buffer drops on each port while the flood ran
    dropped: dict[str, int]


def _fly_through_garbage(tmp_path: Path) -> GarbageFlight:
    ports = Ports()
    summary = tmp_path / "s.json"
    env = {KEY_ENV: "k" * 32}
    sets = [*SHORT_SQUARE, f'link.hmac_key_env="{KEY_ENV}"']
    with Proc(master_cmd(tmp_path, ports, "--pilot", "square", "--spawn-slave",
                         "--duration", "20", "--summary", str(summary), sets=sets),
              env=env, log=tmp_path / "master.out") as m:
        stop = threading.Event()
        sent = {"master": 0, "slave": 0}
        dropped = {"master": 0, "slave": 0}
        failed: list[BaseException] = []

        def flood() -> None:
            try:
                _flood()
            except BaseException as e:  # the test says so, not a thread's warning
                failed.append(e)

        def _flood() -> None:
            # mid-flight: after the take-off's command (a loaded host may take 40 s to
            # get there), with both sockets bound
            assert wait_for(lambda: "command takeoff" in m.output() or stop.is_set(), 60,
                            0.1), "the master never sent its take-off"
            time.sleep(1.0)
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                at = {name: udp_drops(port) for port, name in ((ports.master, "master"),
                                                                (ports.slave, "slave"))}
                while not stop.is_set() and sent["master"] < 600:
                    for port, name in ((ports.master, "master"), (ports.slave, "slave")):
                        for g in (*GARBAGE, _forged_reference("master"),
                                  _forged_state("slave"), _forged_reference("evil")):
                            s.sendto(g, ("127.0.0.1", port))
                            sent[name] += 1
                    time.sleep(0.05)
                time.sleep(0.5)  # what is queued is read (or was dropped) by now
                for port, name in ((ports.master, "master"), (ports.slave, "slave")):
                    dropped[name] = udp_drops(port) - at[name]

        th = threading.Thread(target=flood, daemon=True)
        th.start()
        rc = stop_after_disarm(m, 60)
        stop.set()
        th.join(5)
    out = m.output()
    assert not failed, f"the flood failed: {failed[0]!r}\n{out[-3000:]}"
    assert sent["master"] > 0, f"the flood never ran\n{out[-3000:]}"
    return GarbageFlight(rc, out, read_json(summary) if rc == 0 else {}, sent, dropped)


def test_garbage_and_forged_datagrams_are_rejected_and_harmless(
        flights: Outcomes, request: pytest.FixtureRequest) -> None:
    """With an HMAC key on both sides: garbage and forged (untagged or wrongly keyed)
    datagrams sent to both ports mid-flight are counted as rejected; the flight is
    unaffected (no failsafe, small error, the square completed)."""
    f: GarbageFlight = flights.take(request.node.name)
    assert f.rc == 0, f.output[-3000:]
    s, sent = f.summary, f.sent
    assert s["authenticated"] is True
    assert s["datagrams_rejected_master"] >= 0.9 * (sent["master"] - f.dropped["master"])
    # the slave decodes a bounded number of datagrams per tick (flood protection) and
    # the kernel drops what overflows its socket buffer (2 kB datagrams fill the default
    # one in ~50: a CPU stall of a loaded host drops many): most of the rest are counted
    print(f"\ngarbage: sent {sent}, kernel drops {f.dropped}, rejected by the slave "
          f"{s['slave']['refs_rejected']}, by the master {s['datagrams_rejected_master']}")
    assert s["slave"]["refs_rejected"] >= 0.5 * (sent["slave"] - f.dropped["slave"])
    assert s["datagrams_rejected_slave"] > 0
    assert {"bad_mac", "missing_mac", "too_large"} <= set(s["rejected_by_reason"]), \
        s["rejected_by_reason"]
    # a flood of 2 kB datagrams can overflow the master's socket buffer during a CPU
    # stall and push out a few state reports: allow 1 %
    _assert_clean_flight(s, min_path_m=8.0, max_lost=s["states_received"] // 100)


def test_wrong_hmac_key_is_rejected(tmp_path: Path) -> None:
    ports = Ports()
    ssum = tmp_path / "slave.json"
    msum = tmp_path / "master.json"
    key_sets = [f'link.hmac_key_env="{KEY_ENV}"']
    with Proc(slave_cmd(ports, ssum, sets=key_sets), env={KEY_ENV: "a" * 32},
              log=tmp_path / "slave.out") as sl:
        with Proc(master_cmd(tmp_path, ports, "--pilot", "square", "--duration", "3",
                             "--summary", str(msum),
                             sets=[*key_sets, "master.slave_startup_timeout_s=5"]),
                  env={KEY_ENV: "b" * 32}, log=tmp_path / "master.out") as m:
            rc = m.wait(40)
        sl.stop()
    assert rc == 1  # the link never came up
    s = read_json(msum)
    assert s["states_received"] == 0
    assert s["datagrams_rejected_master"] > 100
    assert set(s["rejected_by_reason"]) == {"bad_mac"}, s["rejected_by_reason"]
    ss = read_json(ssum)
    assert ss["refs_accepted"] == 0 and ss["refs_rejected"] > 100
    assert ss["final_mode"] == "idle" and not ss["armed"]


def _slave_transitions(ss: dict) -> list[tuple[str, str, str]]:
    """(from, to, cause) of each mode change, as the slave's summary lists them."""
    return [(t["from"], t["to"], t["cause"]) for t in ss["transitions"]]


def _fly_until_the_pilot_stops(tmp_path: Path) -> dict:
    """The slave's summary after its master was killed while hovering."""
    ports = Ports()
    ssum = tmp_path / "slave.json"
    msum = tmp_path / "master.json"
    with Proc(slave_cmd(ports, ssum), log=tmp_path / "slave.out") as sl:
        m = Proc(master_cmd(tmp_path, ports, "--pilot", "hover", "--summary", str(msum)),
                 log=tmp_path / "master.out").start()
        try:
            # airborne and tracking: wait for the hover to settle
            assert wait_for(lambda: "command takeoff" in m.output(), 20), m.output()[-2000:]
            time.sleep(5.0)
            m.signal(signal.SIGKILL)
            m.wait(10)
        finally:
            m.kill()
        time.sleep(9.0)  # 0.5 s → hold, 5 s → land at 0.4 m/s from 1.5 m
        sl.stop()
    return read_json(ssum)


def test_pilot_stops_mid_flight_slave_holds_then_lands(flights: Outcomes,
                                                       request: pytest.FixtureRequest) -> None:
    """The master is killed (SIGKILL) while hovering: the slave holds after 0.5 s of
    silence, lands after 5 s, and ends landed and disarmed."""
    ss = flights.take(request.node.name)
    tr = _slave_transitions(ss)
    modes = [b for _, b, _ in tr]
    assert "flying" in modes and "hold" in modes and "landing" in modes, tr
    assert modes.index("hold") < modes.index("landing")
    assert ss["failsafe_events"].get("link_lost_hold", 0) >= 1
    assert ss["failsafe_events"].get("link_lost_land", 0) >= 1
    assert ss["final_mode"] == "landed" and not ss["armed"]


#: Bound on ‖e‖ over the last 2 s of the second master's hover (measured below 0.1 mm;
#: a hovering slave settles on its reference).
RESTART_FINAL_ERROR_M = 0.01


@dataclass
class RestartFlight:
    rc: int
    output: str
    slave: dict
    master: dict
    recording: Path


def _fly_with_a_master_restart(tmp_path: Path) -> RestartFlight:
    ports = Ports()
    ssum = tmp_path / "slave.json"
    with Proc(slave_cmd(ports, ssum), log=tmp_path / "slave.out") as sl:
        m1 = Proc(master_cmd(tmp_path, ports, "--pilot", "hover"),
                  log=tmp_path / "master1.out").start()
        try:
            assert wait_for(lambda: "command takeoff" in m1.output(), 20), m1.output()[-2000:]
            time.sleep(5.0)
            m1.signal(signal.SIGKILL)
            m1.wait(10)
        finally:
            m1.kill()
        time.sleep(1.5)  # the slave is in hold now (0.5 s of silence)
        msum = tmp_path / "master2.json"
        rec = tmp_path / "master2.mcap"
        with Proc(master_cmd(tmp_path, ports, "--pilot", "hover", "--duration", "10",
                             "--summary", str(msum), "--record", str(rec)),
                  log=tmp_path / "master2.out") as m2:
            rc = m2.wait(40)
        sl.stop()
    return RestartFlight(rc, m2.output(), read_json(ssum),
                         read_json(msum) if rc == 0 else {}, rec)


def test_master_restart_mid_flight_slave_holds_then_follows_again(
        flights: Outcomes, request: pytest.FixtureRequest) -> None:
    f: RestartFlight = flights.take(request.node.name)
    assert f.rc == 0, f.output[-3000:]
    ss, s = f.slave, f.master
    tr = _slave_transitions(ss)
    modes = [b for _, b, _ in tr]
    i_hold = modes.index("hold")
    assert "flying" in modes[i_hold:], tr  # followed again after the re-arm
    assert s["failsafe_events"] >= 1           # the new master saw the latched hold
    assert "arm" in s["commands_issued"]
    assert s["slave_modes_seen"].get("flying", 0) > 200
    # tracking again: the error at the end is small (the hover set-point is reached)
    from master.record.recorder import read_log

    err = [e for e in read_log(f.recording)["/error/position"] if e["counted"]]
    t_end = err[-1]["t_s"]
    last_2s = [e["norm"] for e in err if e["t_s"] >= t_end - 2.0]
    print(f"\nrestart: error over the last 2 s max {max(last_2s):.4f} m "
          f"({len(last_2s)} samples); flight max {s['max_position_error_m']} m, "
          f"rms {s['rms_position_error_m']} m")
    assert len(last_2s) > 100, len(last_2s)
    assert max(last_2s) <= RESTART_FINAL_ERROR_M, last_2s[-5:]


JOYSTICK_DRIVER = r'''
import ctypes, glob, os, sys, threading, time
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
import pygame

''' + ATTACH_VIRTUAL_PAD + r'''
AX_PITCH, AX_THRUST, B_ARM, B_TAKEOFF, B_LAND = 4, 1, 7, 0, 1
for a in range(6):  # a game controller's triggers rest at -32768: centre every axis
    sdl.SDL_JoystickSetVirtualAxis(ptr, a, 0)

def press(b):
    sdl.SDL_JoystickSetVirtualButton(ptr, b, 1); time.sleep(0.3)
    sdl.SDL_JoystickSetVirtualButton(ptr, b, 0)

import logging
link_up = threading.Event()

class _LinkUp(logging.Handler):
    def emit(self, record):
        if "link up after" in record.getMessage():
            link_up.set()

logging.getLogger("master").addHandler(_LinkUp())

def script():
    # a pilot arms once the page says Link: up (before it the master refuses, and says so)
    link_up.wait(30.0); time.sleep(0.5); press(B_ARM)
    time.sleep(0.5); press(B_TAKEOFF)            # assisted climb to the altitude
    time.sleep(5.0)
    sdl.SDL_JoystickSetVirtualAxis(ptr, AX_PITCH, -8000)   # stick forward: fly +x
    time.sleep(1.5)
    sdl.SDL_JoystickSetVirtualAxis(ptr, AX_PITCH, 8000)    # stick back: brake
    time.sleep(1.5)
    sdl.SDL_JoystickSetVirtualAxis(ptr, AX_PITCH, 0)
    time.sleep(1.5); press(B_LAND)                 # assisted landing

threading.Thread(target=script, daemon=True).start()
from master.__main__ import main
sys.exit(main(sys.argv[1:]))
'''


def _fly_the_virtual_joystick(tmp_path: Path) -> tuple[int, str, dict]:
    ports = Ports()
    msum = tmp_path / "master.json"
    driver = tmp_path / "driver.py"
    driver.write_text(JOYSTICK_DRIVER)
    args = master_cmd(tmp_path, ports, "--pilot", "joystick", "--spawn-slave",
                      "--duration", "20", "--summary", str(msum))
    args[1:3] = [str(driver)]  # python driver.py <master args>
    env = {"PYTHONPATH": str(ROOT)}
    with Proc([sys.executable, *args[1:]], env=env, log=tmp_path / "master.out") as m:
        rc = stop_after_disarm(m, 60)
        out = m.output()
    return rc, out, read_json(msum) if rc == 0 else {}


def test_virtual_joystick_drives_the_master(flights: Outcomes,
                                            request: pytest.FixtureRequest) -> None:
    """SDL's virtual joystick (SDL_JoystickAttachVirtual through pygame's bundled SDL2)
    inside a real headless master process with a spawned slave: arm and take-off
    buttons, a forward stick, the land button."""
    rc, out, s = flights.take(request.node.name)
    assert rc == 0, out[-3000:]
    assert re.search(r"master: joystick '[^']*Virtual[^']*'", out), out[-2000:]
    assert s["pilot"] == "joystick"
    assert s["commands_issued"][:2] == ["arm", "takeoff"]
    assert "land" in s["commands_issued"] and "disarm" in s["commands_issued"]
    assert s["virtual_path_length_m"] > 1.5 * 2 + 1.0   # up, forward, down
    assert 1.0 < s["final_virtual_position_m"][0] < 4.0  # it flew forward (+x_v)
    assert s["slave_modes_seen"].get("flying", 0) > 300
    assert s["failsafe_events"] == 0, s["failsafe_kinds"]  # none expected: a failure
    print(f"\njoystick: rms {s['rms_position_error_m']} m, max "
          f"{s['max_position_error_m']} m")
    assert s["rms_position_error_m"] <= 0.15, s


def test_ctrl_c_stops_both_processes_and_flushes_the_log(tmp_path: Path) -> None:
    ports = Ports()
    msum = tmp_path / "m.json"
    rec = tmp_path / "f.mcap"
    m = Proc(master_cmd(tmp_path, ports, "--pilot", "hover", "--spawn-slave", "--record",
                        str(rec), "--summary", str(msum)), log=tmp_path / "master.out")
    with m:
        assert wait_for(lambda: "command takeoff" in m.output(), 30), m.output()[-2000:]
        time.sleep(2.0)
        m.signal(signal.SIGINT)       # the master's group only: it must stop the slave
        rc = m.wait(30)
    out = m.output()
    assert rc == 0, out[-3000:]
    pid = int(out.split("slave started, pid ")[1].split(",")[0])
    assert not Path(f"/proc/{pid}").exists() or \
        "zombie" in Path(f"/proc/{pid}/status").read_text().lower()
    s = read_json(msum)
    assert s["stopped_by"] == "SIGINT"
    assert s["slave"]["stopped_by"] == "SIGINT"     # stopped cleanly, summary written
    from master.record.recorder import read_log

    log = read_log(rec)
    assert len(log["/virtual/state"]) > 100 and len(log["/real/state"]) > 100
