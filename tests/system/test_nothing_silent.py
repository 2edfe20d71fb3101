"""Nothing silent, on the real processes: the pad that dies in flight, and the slave
process that is killed in flight and started again. The two flights are independent and
fly at the same time (:mod:`tests.support.pairs`).

The pad that dies in flight and the spare that replaces it, on the real processes.

SDL's virtual joystick inside a real ``python -m master --pilot joystick --spawn-slave``
(the driver below runs the master in its own process): arm, take off, full pitch forward
and full roll for 2 s, then the pad is unplugged while still deflected. 4 s later a
second pad is plugged in with its stick pushed forward, held so for 2 s, centred, and
Land is pressed on it. Checked:

* the master's log says the pad is lost within 0.2 s of the unplugging;
* the virtual drone's horizontal speed is below 0.1 m/s 3 s after the loss;
* while the new pad is held deflected, its sticks do nothing (all centred in the
  record, the virtual drone within 5 cm);
* Land on the new pad lands and disarms the slave, no failsafe on either side, and the
  summary counts one loss and one return.

The slave process killed in flight and started again, on the real processes.

A standalone ``python -m slave`` and a headless ``python -m master --pilot square``
(the shortened square) over UDP on loopback. 3 s after the slave reports flying it gets
SIGKILL; 3 s later a new ``python -m slave`` starts on the same ports, on the ground.
Checked: the master's log says the slave is silent within its 0.5 s hold time and then
that it restarted; the square pauses while the scripted pilot arms and takes off the new
slave, and goes on to its end (mission done, land and disarm on the new slave); the
summary counts one restart, and its errors leave out the time the real drone was down.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import re
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from master.record.recorder import read_log
from tests.support.collisions import assert_no_collision
from tests.support.pairs import Outcomes, fly_two_at_a_time
from tests.support.processes import (
    CONFIG,
    ROOT,
    SHORT_SQUARE,
    Ports,
    Proc,
    master_cmd,
    slave_cmd,
    wait_for,
)
from tests.support.virtual_pad import ATTACH_VIRTUAL_PAD

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

DRIVER = r'''
import ctypes, glob, json, os, signal, sys, threading, time
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
import pygame
from common.config import ConfigFile
from master.pilots.joystick import JoystickConfig
from tests.support.processes import joystick_axis_values, wait_log

cfg_path = sys.argv[sys.argv.index("--config") + 1]
jcfg = JoystickConfig.from_section(ConfigFile.load(cfg_path).section("joystick",
                                                                     required=False))
''' + ATTACH_VIRTUAL_PAD + r'''
sdl.SDL_JoystickDetachVirtual.argtypes = [ctypes.c_int]
B, timeline = jcfg.buttons, {}
MASTER_LOG, SLAVE_LOG = os.environ["QUADTELE_MASTER_LOG"], os.environ["QUADTELE_SLAVE_LOG"]

def mark(name):
    timeline[name] = time.monotonic()
    with open(os.environ["QUADTELE_DRIVER_OUT"], "w") as fh:
        json.dump(timeline, fh)

def sticks(p, values):
    for a in range(6):  # a game controller's triggers rest at -32768: centre every axis
        sdl.SDL_JoystickSetVirtualAxis(p, a, 0)
    for a, v in joystick_axis_values(values, jcfg.axes, jcfg.invert, jcfg.dead_zone).items():
        sdl.SDL_JoystickSetVirtualAxis(p, a, v)

def press(p, b):
    sdl.SDL_JoystickSetVirtualButton(p, b, 1); time.sleep(0.3)
    sdl.SDL_JoystickSetVirtualButton(p, b, 0)

sticks(ptr, (0, 0, 0, 0))

def script():
    try:
        if not wait_log(MASTER_LOG, "link up after", 60):
            mark("no_link"); return
        time.sleep(1.0)
        press(ptr, B["arm"]); time.sleep(0.5)
        press(ptr, B["takeoff"])
        if not wait_log(SLAVE_LOG, "-> flying", 30):
            mark("no_flying"); return
        time.sleep(1.5)
        sticks(ptr, (1.0, 1.0, 0.0, 0.0)); mark("deflected")  # full roll, full forward
        time.sleep(2.0)
        mark("unplug"); sdl.SDL_JoystickDetachVirtual(idx)
        if wait_log(MASTER_LOG, "lost: its sticks count as centred", 2.0, 0.002):
            mark("loss_logged")
        time.sleep(4.0)
        spare = sdl.SDL_JoystickAttachVirtual(1, 6, 12, 0)
        p2 = ctypes.c_void_p(sdl.SDL_JoystickOpen(spare))
        sticks(p2, (0.0, 1.0, 0.0, 0.0)); mark("spare_deflected")  # wakes pushed forward
        time.sleep(2.0)
        sticks(p2, (0, 0, 0, 0)); mark("spare_centred")
        time.sleep(0.5)
        press(p2, B["land"]); mark("land")
        if wait_log(SLAVE_LOG, "-> landed", 40):
            mark("landed"); time.sleep(2.0)
    finally:
        mark("stop")
        os.kill(os.getpid(), signal.SIGINT)

threading.Thread(target=script, daemon=True).start()
from master.__main__ import main
sys.exit(main(sys.argv[1:]))
'''



STAMP = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3}) WARNING master\.session: (.*)$",
                   re.MULTILINE)


def _warnings(log: Path) -> list[tuple[float, str]]:
    """(wall time, message) of the session's warnings in the master's log."""
    out = []
    for stamp, msg in STAMP.findall(log.read_text(errors="replace")):
        t = dt.datetime.strptime(stamp, "%Y-%m-%d %H:%M:%S,%f").timestamp()
        out.append((t, msg))
    return out



def _pad_loss(tmp_path: Path) -> dict:
    """The pad flight (a job of :func:`flights`); its checks, then the master's summary."""
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    env = {**os.environ, "PYTHONPATH": str(ROOT),
           "QUADTELE_MASTER_LOG": str(tmp_path / "master.log"),
           "QUADTELE_SLAVE_LOG": str(tmp_path / "slave.log"),
           "QUADTELE_DRIVER_OUT": str(tmp_path / "timeline.json"),
           "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}
    args = master_cmd(tmp_path, Ports(), "--pilot", "joystick", "--spawn-slave",
                      "--duration", "90", "--summary", str(tmp_path / "master.json"),
                      "--record", str(tmp_path / "flight.mcap"))
    assert args[1:3] == ["-m", "master"] and "--config" in args and CONFIG in args
    with Proc([sys.executable, str(driver), *args[3:]], env=env,
              log=tmp_path / "master.out") as m:
        rc = m.wait(150)
    out = (tmp_path / "master.out").read_text(errors="replace")
    tl = json.loads((tmp_path / "timeline.json").read_text())
    assert rc == 0, out[-3000:]
    assert {"unplug", "loss_logged", "spare_centred", "landed"} <= tl.keys(), (tl, out[-3000:])
    assert tl["loss_logged"] - tl["unplug"] <= 0.2, "the loss is not in the log within 0.2 s"

    log = read_log(tmp_path / "flight.mcap")
    st = log["/pilot/sticks"]
    t = np.array([m["t_s"] for m in st])
    s = np.array([[m["roll"], m["pitch"], m["yaw"], m["thrust"]] for m in st])
    # the loss, in session time: the first sticks after the full roll + forward stretch
    # that are no longer deflected (the record has the sticks the virtual drone flew)
    slammed = (s[:, 0] > 0.9) & (s[:, 1] > 0.9)  # roll right, pitch forward
    assert slammed.any(), "the deflection is not in the record"
    k_def = int(np.argmax(slammed))
    k_loss = k_def + int(np.argmax(np.abs(s[k_def:, :2]).max(axis=1) < 0.05))
    t_loss = t[k_loss]
    offset = tl["unplug"] - t_loss  # driver clock − session clock (within a tick or two)
    vs = log["/virtual/state"]
    tv = np.array([m["t_s"] for m in vs])
    pos = np.array([m["position"] for m in vs])
    vel = np.array([m["velocity"] for m in vs])
    k3 = int(np.searchsorted(tv, t_loss + 3.0))
    assert np.hypot(vel[k3, 0], vel[k3, 2]) < 0.1, "not braked to a hover 3 s after the loss"

    a, b = tl["spare_deflected"] - offset + 0.1, tl["spare_centred"] - offset - 0.1
    held = (t >= a) & (t <= b)
    assert held.sum() > 20 and np.abs(s[held]).max() < 0.05, "the deflected spare pad acted"
    w = (tv >= a) & (tv <= b)
    assert np.linalg.norm(pos[w].max(axis=0) - pos[w].min(axis=0)) < 0.05

    summary = json.loads((tmp_path / "master.json").read_text())
    assert summary["joystick"] == {"pad": "connected", "losses": 1, "returns": 1}
    assert {"land", "disarm"} <= set(summary["commands_issued"]), summary["commands_issued"]
    slave = summary["slave"]
    assert slave["final_mode"] == "idle" and slave["armed"] is False, slave["final_mode"]
    assert summary["failsafe_events"] == 0 and not slave["failsafe_events"], slave["failsafe_log"]
    assert_no_collision(slave)
    return summary


def _slave_restart(tmp_path: Path) -> dict:
    """The restart flight (a job of :func:`flights`); its checks, then the summary."""
    ports = Ports()
    slave_log = tmp_path / "slave1.out"
    first = Proc(slave_cmd(ports, tmp_path / "slave1.json"), log=slave_log).start()
    second: Proc | None = None
    m = Proc(master_cmd(tmp_path, ports, "--pilot", "square", "--duration", "90",
                        "--summary", str(tmp_path / "master.json"), sets=SHORT_SQUARE),
             log=tmp_path / "master.out").start()
    try:
        assert wait_for(lambda: "-> flying" in first.output(), 40), first.output()[-2000:]
        time.sleep(3.0)
        first.signal(signal.SIGKILL)
        t_kill = time.time()
        first.wait(10)
        time.sleep(3.0)
        second = Proc(slave_cmd(ports, tmp_path / "slave2.json"),
                      log=tmp_path / "slave2.out").start()
        assert wait_for(lambda: "command disarm" in m.output() or not m.alive(), 90), \
            m.output()[-3000:]
        time.sleep(1.5)  # the new slave's last reports: landed, disarmed
        m.stop()
        assert m.proc is not None and m.proc.returncode == 0, m.output()[-3000:]
        second.stop()
    finally:
        m.kill()
        first.kill()
        if second is not None:
            second.kill()
    said = _warnings(tmp_path / "master.log")
    silent = [t for t, msg in said if msg.startswith("no state from the slave")]
    restarted = [t for t, msg in said if "restarted" in msg]
    assert silent and silent[0] - t_kill <= 0.5, (said, t_kill)
    assert restarted and restarted[0] > silent[0], said
    assert any(msg.startswith("the restarted real drone flies again") for _, msg in said)

    s = json.loads((tmp_path / "master.json").read_text())
    assert s["mission_done"] and s["slave_restarts"] == 1 and s["slave_silences"] == 1, s
    assert s["commands_issued"][-2:] == ["land", "disarm"], s["commands_issued"]
    for rms, mx in (("rms_m", "max_m"), ("rms_position_error_m", "max_position_error_m")):
        assert s[rms] < 0.15 and s[mx] < 0.4, (rms, s[rms], s[mx])
    s2 = json.loads((tmp_path / "slave2.json").read_text())
    assert [t["cause"] for t in s2["transitions"]][:3] == ["arm", "takeoff", "at_target"]
    assert s2["final_mode"] == "idle" and not s2["armed"], s2["final_mode"]
    return s


PAD = "test_a_pad_lost_in_flight_brakes_the_drone_and_a_spare_one_lands_it"
RESTART = "test_a_slave_killed_in_flight_and_started_again_is_said_and_flown_again"


@pytest.fixture(scope="module")
def flights(request: pytest.FixtureRequest,
            tmp_path_factory: pytest.TempPathFactory) -> Outcomes:
    return fly_two_at_a_time(request, tmp_path_factory,
                             {PAD: _pad_loss, RESTART: _slave_restart})


def test_a_pad_lost_in_flight_brakes_the_drone_and_a_spare_one_lands_it(
        flights: Outcomes, request: pytest.FixtureRequest) -> None:
    s = flights.take(request.node.name)  # the job's checks, re-raised here
    assert s["joystick"] == {"pad": "connected", "losses": 1, "returns": 1}


def test_a_slave_killed_in_flight_and_started_again_is_said_and_flown_again(
        flights: Outcomes, request: pytest.FixtureRequest) -> None:
    s = flights.take(request.node.name)  # the job's checks, re-raised here
    assert s["slave_restarts"] == 1 and s["mission_done"]
