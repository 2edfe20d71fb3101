"""Betaflight's own firmware in the loop (slave/betaflight, docs/betaflight.md): real
processes and the real SITL, each in a network namespace the slave makes and removes.

Slow (real processes, a firmware start of ~6 s each): the scripted square through
Betaflight's arming, over UDP (~30 s); the master cut in flight (~27 s); a refused arm and
Betaflight's RX-loss failsafe on the backend itself (~20 s); MSP over a pseudo-terminal
(~3 s). Root, and `make betaflight-sitl` (called when missing).
"""

from __future__ import annotations

import contextlib
import gc
import json
import math
import os
import re
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from common.config import ConfigFile
from common.config.paths import DEFAULT_CONFIG
from common.realtime import request_realtime
from slave.betaflight import msp
from slave.betaflight.config import BetaflightConfig
from slave.betaflight.fc import START_ATTEMPTS, idle_rc
from slave.betaflight.start import start_betaflight
from slave.plant import Motors
from slave.reference import RefR
from slave.site import load_parts
from tests.support.betaflight import ensure_sitl, our_namespaces
from tests.support.collisions import assert_no_collision
from tests.support.pairs import Outcomes, fly_two_at_a_time
from tests.support.processes import (
    SHORT_SQUARE,
    Ports,
    Proc,
    master_cmd,
    read_json,
    slave_cmd,
    stop_after_disarm,
    wait_for,
)

pytestmark = pytest.mark.slow


def _fly_square(tmp_path: Path) -> tuple[int, str, dict]:
    """The scripted square through Betaflight (a job of :func:`flights`)."""
    ports, summary = Ports(), tmp_path / "m.json"
    with Proc(master_cmd(tmp_path, ports, "--pilot", "square", "--spawn-slave", "--realtime",
                         "--duration", "40", "--summary", str(summary),
                         sets=[*SHORT_SQUARE, 'slave.vehicle_backend="betaflight-sitl"',
                               "master.slave_startup_timeout_s=40"]),
              log=tmp_path / "master.out") as m:
        rc = stop_after_disarm(m, 70)
        out = m.output()
    slave_log = tmp_path / "slave.log"  # the spawned slave's, where a failed start says why
    if rc != 0 and slave_log.exists():
        lines = [ln for ln in slave_log.read_text(errors="replace").splitlines()
                 if " DEBUG " not in ln]
        out += "\n--- slave.log, last lines ---\n" + "\n".join(lines[-25:])
    return rc, out, read_json(summary) if summary.exists() else {}


def _fly_master_cut(tmp_path: Path) -> tuple[int, str, dict]:
    """A hover whose master is killed (a job of :func:`flights`)."""
    ports, ssum = Ports(), tmp_path / "slave.json"
    with Proc(slave_cmd(ports, ssum, "--backend", "betaflight-sitl", "--realtime"),
              log=tmp_path / "slave.out") as sl:
        # --realtime as the square's master: CI's, at normal priority beside the two
        # SCHED_FIFO slaves and their firmwares, let the slave's fresh reference lapse
        # 0.5 s after each of three arms (link_lost_disarm), and it never flew
        m = Proc(master_cmd(tmp_path, ports, "--pilot", "hover", "--realtime"),
                 log=tmp_path / "master.out").start()
        try:
            assert wait_for(lambda: "command takeoff" in m.output(), 40), m.output()[-2000:]
            # cut once the slave flies (in make test a hold during one take-off left it
            # short of flying 5 s after the command), then hovering for 3 s
            wait_for(lambda: "-> flying" in sl.output(), 20)
            time.sleep(3.0)
            m.signal(signal.SIGKILL)
            m.wait(10)
        finally:
            m.kill()
        time.sleep(9.0)  # 0.5 s -> hold, 5 s -> land at 0.4 m/s from 1.5 m
        rc = sl.stop()
        out = sl.output() + "\n--- master, last lines ---\n" + m.output()[-2500:]
    return rc if rc is not None else -1, out, read_json(ssum) if ssum.exists() else {}


def _transitions(ss: dict) -> str:
    """The slave's mode changes, one per line with their times and causes (a failure
    message that pytest's repr does not cut short)."""
    return "\n".join(f"{t['t_s']:8.3f} s  {t['from']} -> {t['to']}  ({t['cause']})"
                      for t in ss.get("transitions", []))


@pytest.fixture(scope="module")
def flights(request: pytest.FixtureRequest,
            tmp_path_factory: pytest.TempPathFactory) -> Iterator[Outcomes]:
    """The square and the master cut, flown at the same time (each slave with its own
    firmware in its own namespace); afterwards no namespace of theirs is left."""
    ensure_sitl()
    before = our_namespaces()
    out = fly_two_at_a_time(request, tmp_path_factory, {
        "test_square_over_udp_through_betaflight": _fly_square,
        "test_master_cut_slave_holds_then_lands_and_betaflight_disarms": _fly_master_cut})
    for f in out.done.values():
        f.exception()  # wait for both
    yield out
    assert our_namespaces() <= before, "a flight left its namespace behind"


def test_square_over_udp_through_betaflight(flights: Outcomes,
                                            request: pytest.FixtureRequest) -> None:
    """The scripted square flown by Betaflight: armed, taken off, landed and disarmed
    through its own arming; tracking as the emulated backend's test asks; no failsafe;
    both processes exit 0; the slave's namespace is gone afterwards."""
    rc, out, s = flights.take(request.node.name)
    assert rc == 0, out[-3000:]
    assert "slave stopped (exit 0)" in out, out[-2000:]
    print(f"\nbetaflight square: RMS {s['rms_position_error_m']} m, "
          f"max {s['max_position_error_m']} m")
    assert s["rms_position_error_m"] is not None and s["rms_position_error_m"] <= 0.15, s
    assert s["max_position_error_m"] <= 0.40, s
    assert s["failsafe_events"] == 0
    assert s["mission_done"] is True
    assert s["commands_issued"] == ["arm", "takeoff", "land", "disarm"]
    sl = s["slave"]
    assert sl["vehicle_backend"] == "betaflight-sitl"
    assert_no_collision(sl)  # None: the firmware's physics has no world
    fc = sl["flight_controller"]
    assert fc["firmware"] == "Betaflight 4.6.0 (SITL)" and fc["msp_api"]
    assert fc["armed_seen"] is True and fc["armed"] is False  # armed, then disarmed
    assert fc["arm_refusals"] == [] and fc["rx_failsafe_in_flight"] is False
    assert fc["cycle_time_us_p50"] > 0 and fc["motor_packets"] > 1000
    # the namespace the slave made is gone
    m_pid = re.search(r"slave started \(pid (\d+)\)", out)
    assert m_pid is not None
    assert f"qtbf{m_pid.group(1)}" == fc["namespace"]
    assert fc["namespace"] not in our_namespaces()


def test_master_cut_slave_holds_then_lands_and_betaflight_disarms(
        flights: Outcomes, request: pytest.FixtureRequest) -> None:
    """The master is killed (SIGKILL) while hovering: the slave's own link-loss failsafe
    holds after 0.5 s and lands after 5 s, as with the emulated backend
    (test_teleoperation), and Betaflight ends disarmed."""
    rc, out, ss = flights.take(request.node.name)
    assert rc == 0, out[-2000:]
    modes = [t["to"] for t in ss["transitions"]]
    assert "flying" in modes and "hold" in modes and "landing" in modes, \
        f"{_transitions(ss)}\n{out[-4000:]}"
    assert modes.index("hold") < modes.index("landing")
    assert ss["failsafe_events"].get("link_lost_hold", 0) >= 1
    assert ss["failsafe_events"].get("link_lost_land", 0) >= 1
    assert ss["final_mode"] == "landed" and not ss["armed"]
    fc = ss["flight_controller"]
    assert fc["armed_seen"] and fc["armed"] is False and not fc["rx_failsafe_in_flight"]
    assert fc["namespace"] not in our_namespaces()


def _stream(fc: object, vehicle: object, seconds: float, rc: list[int] | None = None,
            ref: RefR | None = None) -> float:
    """Run the backend's loop at 500 Hz for ``seconds`` (a fixed RC at 100 Hz if given);
    returns the longest gap between two iterations, in s (Betaflight calls 150 ms without
    RC a loss: a longer gap here is the test process's, not the firmware's)."""
    from slave.betaflight.fc import FlightController
    from slave.betaflight.vehicle import BetaflightVehicle

    assert isinstance(fc, FlightController) and isinstance(vehicle, BetaflightVehicle)
    end = time.monotonic() + seconds
    nxt = time.monotonic()
    tick, last, gap = 0, time.monotonic(), 0.0
    while time.monotonic() < end:
        now = time.monotonic()
        gap, last = max(gap, now - last), now
        tick += 1
        if rc is None:
            vehicle.step(ref, 0.002)
        else:
            if tick % 5 == 0:  # 100 Hz, as the backend sends it
                fc.send_rc(rc)
            fc.poll(time.monotonic())
            vehicle._substep()
            vehicle._substep()
        nxt += 0.002
        time.sleep(max(0.0, nxt - time.monotonic()))
    return gap


@contextlib.contextmanager
def _no_collector_pauses() -> Iterator[None]:
    """The garbage collector off while the loop runs in this (long-lived pytest) process
    (tests/conftest.py has collected and frozen what was alive before this test): a
    collection late in the flights lane can pause the RC stream past Betaflight's 150 ms."""
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


def test_refused_arm_has_its_reason_and_rc_loss_is_betaflights_failsafe() -> None:
    """Throttle up with the arm switch on: Betaflight refuses, and MSP_STATUS_EX says
    THROTTLE. Then armed properly and hovering at 1 m, the RC stream stops: Betaflight's
    RX-loss failsafe engages, and the backend's summary says so."""
    ensure_sitl()
    before = our_namespaces()
    cf = ConfigFile.load(DEFAULT_CONFIG)
    params, gains, scfg = load_parts(cf)
    # the loop runs here, in the test process: SCHED_FIFO as the slave's --realtime, so
    # that a loaded machine does not pause the RC stream before the test stops it
    ok, _msg = request_realtime(scfg.realtime_priority)
    fc, v = start_betaflight(BetaflightConfig(), params, gains, scfg)
    with _no_collector_pauses():
        try:
            _stream(fc, v, 1.2, rc=idle_rc(armed=True, throttle_us=1500))
            assert fc.status is not None and not fc.status.armed
            assert "THROTTLE" in fc.status.arming_disable_names, fc.status
            _stream(fc, v, 0.6, rc=idle_rc(armed=False))  # switch and throttle back down
            v.set_motors(Motors.FLY)
            hover = RefR(np.array([0.0, 0.0, 1.0]), np.zeros(3), np.array([1.0, 0, 0, 0]))
            gap_s = _stream(fc, v, 4.0, ref=hover)
            assert fc.status is not None and fc.status.armed, fc.status
            assert abs(v.x[2] - 1.0) < 0.2, v.x[:3]
            assert not fc.summary()["rx_failsafe_in_flight"], \
                f"RX loss with RC still sent (longest loop gap {gap_s * 1e3:.0f} ms)"
            fc.rc_stopped = True  # the companion computer stops sending RC
            _stream(fc, v, 1.5, ref=hover)
            sm = fc.summary()
            print("\nRC stopped:", sm["rx_failsafe"], "flags", sm["arming_disable_flags"])
            assert sm["rx_failsafe_in_flight"] is True
            assert "RXLOSS" in sm["rx_failsafe"]
        finally:
            fc.close()
            if ok:
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    assert our_namespaces() <= before
    assert msp.ARMING_DISABLE_FLAG_NAMES[7] == "THROTTLE"
    assert math.isfinite(float(v.x[2]))
    json.dumps(sm)  # the summary is JSON-ready


#: SITL starts the serial-line test makes before it fails: a fresh SITL in make test once
#: served MSP for 5 s and never took the RC (its failsafe values read back, BOOTGRACE
#: left), the firmware quirk :data:`slave.betaflight.fc.START_ATTEMPTS` covers in flight;
#: as many as a flight makes (a fresh-clone make test once had three such starts in a
#: row, each "cycle time 0 us", beside the idle lane)
SERIAL_ATTEMPTS = START_ATTEMPTS


def _rc_over_a_serial_line(run_dir: Path, ns_name: str) -> tuple[str | None, str]:
    """One SITL start: version, status and RC in and back over the pseudo-terminal bridge.
    (None, what was read) when the RC came back, else (why not, "")."""
    import pty
    import select
    import struct
    import threading

    from slave.betaflight.netns import Namespace
    from slave.betaflight.sitl import Sitl
    from slave.betaflight.transport import MspPort, raw_8n1

    with Namespace(ns_name) as ns:
        sitl = Sitl(ensure_sitl(), run_dir, ns)
        sitl.start()
        t: threading.Thread | None = None
        line_fd = -1
        running = True
        try:
            tcp = sitl.connect_msp()  # the board's side of the wire
            board_fd = tcp.fd
            line_fd, term_fd = pty.openpty()
            raw_8n1(term_fd, 115200)

            def bridge() -> None:  # bytes both ways, as a USB-UART adapter moves them
                while running:
                    r, _, _ = select.select([line_fd, board_fd], [], [], 0.05)
                    for fd in r:
                        try:
                            data = os.read(fd, 4096)
                        except (BlockingIOError, OSError):
                            continue
                        os.write(board_fd if fd == line_fd else line_fd, data)

            t = threading.Thread(target=bridge, daemon=True)
            t.start()
            port = MspPort.over_fd(term_fd)
            assert msp.parse_fc_version(port.ask(msp.MSP_FC_VERSION).payload) == "4.6.0"
            assert msp.parse_api_version(port.ask(msp.MSP_API_VERSION).payload)
            st = msp.parse_status_ex(port.ask(msp.MSP_STATUS_EX).payload)
            assert not st.armed
            channels = [1400, 1600, 1000, 1500, 1000, 1000, 1000, 1000]
            # sent AETR (roll, pitch, throttle, yaw, AUX...), read back in Betaflight's
            # own order (roll, pitch, yaw, throttle, AUX...): the channel map applied.
            # RC at 50 Hz until Betaflight's receiver link is up: it shows its failsafe
            # values (sticks centred) until valid frames have come for its recovery
            # period (>= 100 ms), as a board does after its receiver binds
            # (RC every 20 ms as a transmitter sends it, read back every fifth frame:
            # Betaflight calls a gap of more than 100 ms a loss and starts its recovery
            # period again, so the loop's longest gap is in the failure message)
            roll, pitch, thr, yaw, *aux = channels
            want, got = [roll, pitch, yaw, thr, *aux], None
            t0 = last = time.monotonic()
            frames, longest = 0, 0.0
            while got != want and time.monotonic() < t0 + 5.0:
                now = time.monotonic()
                longest, last = max(longest, now - last), now
                port.write(msp.set_raw_rc(channels))
                frames += 1
                if frames % 5 == 0:
                    got = list(struct.unpack("<8H", port.ask(msp.MSP_RC).payload[:16]))
                else:
                    port.pump()
                time.sleep(max(0.0, last + 0.02 - time.monotonic()))
            if got != want:
                st = msp.parse_status_ex(port.ask(msp.MSP_STATUS_EX).payload)
                return (f"RC read back {got}, not {want}, after {frames} frames in "
                        f"{time.monotonic() - t0:.1f} s (longest gap {longest * 1e3:.0f} "
                        f"ms, {port.write_errors} not written); arming disabled by "
                        f"{st.arming_disable_names}, cycle time {st.cycle_time_us} us"), ""
            assert port.parser.bad_checksums == 0
            port.close()
            return None, (f"RC read back after {frames} frames, {time.monotonic() - t0:.2f} s"
                          f" (longest gap {longest * 1e3:.0f} ms)")
        finally:
            running = False  # the bridge stops before the descriptors close
            if t is not None:
                t.join(1)
            if line_fd >= 0:
                os.close(line_fd)
            sitl.close()


def test_msp_over_a_serial_line_reaches_the_firmware(tmp_path: Path) -> None:
    """The path to a real board: the same MSP code over a terminal (a pseudo-terminal
    pair, raw 8N1 at 115200 as a board's UART) bridged to the SITL's TCP MSP port, as a
    USB-serial adapter bridges a UART: version, status and RC in and back. A start whose
    firmware never takes the RC is started again, at most :data:`SERIAL_ATTEMPTS` in
    all, and each failed start is printed."""
    ensure_sitl()
    before = our_namespaces()
    failed: list[str] = []
    for attempt in range(1, SERIAL_ATTEMPTS + 1):
        why, done = _rc_over_a_serial_line(tmp_path / f"run{attempt}",
                                           f"qtbf{os.getpid()}-2")
        if why is None:
            print(f"\n{done}, start {attempt} of {SERIAL_ATTEMPTS}; failed starts: {failed}")
            break
        failed.append(why)
    else:
        pytest.fail(f"no start of {SERIAL_ATTEMPTS} took the RC over the serial line: "
                    f"{failed}")
    assert our_namespaces() <= before


def test_a_killed_slave_takes_its_firmware_along_and_the_next_start_clears_its_namespace(
        tmp_path: Path) -> None:
    """SIGKILL leaves the slave no time to clean up: the SITL dies with it (parent-death
    signal) and the namespace left behind is removed by the next start's sweep."""
    from slave.betaflight import netns

    ensure_sitl()
    ports, ssum = Ports(), tmp_path / "slave.json"
    with Proc(slave_cmd(ports, ssum, "--backend", "betaflight-sitl"),
              log=tmp_path / "slave.out") as sl:
        # killed once the configured firmware runs (its second start; a SITL left in its
        # CLI resets itself when the connection drops, which would prove nothing)
        assert wait_for(lambda: sl.output().count("SITL pid") >= 2, 30), sl.output()[-2000:]
        time.sleep(1.0)
        assert sl.proc is not None
        os.kill(sl.proc.pid, signal.SIGKILL)  # the slave alone (Proc.signal kills its group)
        sl.wait(10)
        started = re.findall(r"SITL pid (\d+) in (qtbf\d+)", sl.output())
    assert len(started) >= 2
    name = started[0][1]

    def gone(pid: int) -> bool:  # no such process, or a zombie waiting to be reaped
        stat = Path(f"/proc/{pid}/stat")
        return not stat.exists() or stat.read_text().rsplit(")", 1)[1].split()[0] == "Z"

    assert wait_for(lambda: all(gone(int(p)) for p, _ in started), 3.0), started
    assert name in our_namespaces()  # left behind: nobody ran the clean-up
    assert name in netns.remove_stale()
    assert name not in our_namespaces()
