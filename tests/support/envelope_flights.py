"""The envelope flights' harness: one real-process beginner flight, its figures and checks.

:class:`Flight` is one ``python -m master --pilot joystick --spawn-slave --headless``
process driven by SDL's virtual joystick (``BEGINNER_DRIVER`` in
:mod:`tests.support.processes`): the seeded beginner of :mod:`common.sim.beginner` slams
all four sticks for ``QUADTELE_ENVELOPE_FLY_S`` (60 s) after arm and take-off, then Land.
:func:`record_figures` reads what the flight record and the summaries say about the real
drone and :func:`check_flight` asserts the envelope on them. Used by
``tests/system/test_envelope_flights.py`` and ``python -m tests.support.bilateral_flights``.
"""

from __future__ import annotations

import json
import math
import os
import socket
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from common.config import ConfigFile
from common.control.box_guard import distance_outside
from common.control.envelope import Envelope
from common.control.workspace import Workspace
from common.models.params import QuadParams
from lab.envelope import tilt_deg, workspace_box_r
from tests.support.collisions import assert_no_collision
from tests.support.processes import (
    BEGINNER_DRIVER,
    CONFIG,
    ROOT,
    Ports,
    Proc,
    TcpDelayProxy,
    free_port,
    master_cmd,
    read_json,
)

FLY_S = float(os.environ.get("QUADTELE_ENVELOPE_FLY_S", "60"))
DELAY = "delay 250ms 50ms"
#: Concurrent flights by default; QUADTELE_ENVELOPE_SERIAL=1 flies them one after the other
#: (to measure what the concurrency costs the slave's loop).
SERIAL = os.environ.get("QUADTELE_ENVELOPE_SERIAL", "") == "1"
OUTSIDE_MAX_M = 0.1
TILT_MARGIN_DEG = 10.0


def limits() -> tuple[Envelope, Workspace]:
    cf = ConfigFile.load(CONFIG)
    p = QuadParams.from_section(cf.section("vehicle"))
    env = Envelope.from_section(p, cf.section("envelope", required=False))
    return env, Workspace.from_section(cf.section("workspace"))


@dataclass
class Flight:
    """One real-process flight: its directory, processes and what it produced."""

    name: str
    transport: str
    delayed: bool
    seed: int
    root: Path
    ports: Ports = field(default_factory=Ports)
    proc: Proc | None = None
    proxy: TcpDelayProxy | None = None
    rc: int | None = None
    sets: tuple[str, ...] = ()  # extra --set overrides (e.g. bilateral.enabled=true)
    flags: tuple[str, ...] = ()  # extra master flags (e.g. --realtime)

    @property
    def dir(self) -> Path:
        return self.root / self.name

    def start(self) -> Flight:
        d = self.dir
        d.mkdir(parents=True, exist_ok=True)
        driver = d / "driver.py"
        driver.write_text(BEGINNER_DRIVER)
        extra: list[str] = []
        env = {"PYTHONPATH": str(ROOT), "QUADTELE_MASTER_LOG": str(d / "master.log"),
               "QUADTELE_SLAVE_LOG": str(d / "slave.log"),
               "QUADTELE_BEGINNER_SEED": str(self.seed), "QUADTELE_BEGINNER_FLY_S": str(FLY_S),
               "QUADTELE_DRIVER_OUT": str(d / "timeline.json")}
        if self.delayed and self.transport == "udp":
            extra = ["--impair", DELAY, "--seed", str(self.seed)]
        if self.delayed and self.transport == "zenoh":
            # the master connects to the proxy (ports.zenoh), the slave listens behind it
            behind = free_port(socket.SOCK_STREAM)
            self.proxy = TcpDelayProxy(self.ports.zenoh, behind, DELAY, seed=self.seed)
            self.proxy.__enter__()
            env["QUADTELE_SLAVE_EXTRA_SETS"] = f"link.zenoh_port={behind}"
        extra += [a for s in self.sets for a in ("--set", s)]
        args = master_cmd(d, self.ports, "--pilot", "joystick", "--spawn-slave",
                          "--transport", self.transport, "--duration", str(FLY_S + 60),
                          "--summary", str(d / "master.json"), "--record",
                          str(d / "flight.mcap"), *self.flags, *extra)
        args[1:3] = [str(driver)]  # python driver.py <master args>
        self.proc = Proc([sys.executable, *args[1:]], env=env, log=d / "master.out").start()
        return self

    def wait(self) -> None:
        assert self.proc is not None
        try:
            self.rc = self.proc.wait(FLY_S + 120)
        finally:
            self.proc.kill()
            if self.proxy is not None:
                self.proxy.__exit__(None, None, None)


#: the range sensor of the flights in a world: a 360° scanner with rangers up and down
WORLD_SENSOR = "scan2d"


def world_sets(world: str, avoidance: bool = True) -> tuple[str, ...]:
    """The overrides that put the spawned slave in ``configs/worlds/<world>.toml`` with
    its sensor, and the avoidance on both sides (the slave's, and the master's from the
    map its scans build), unless ``avoidance`` is False; the master passes the slave's
    on and never reads the world."""
    return (f'world.file="worlds/{world}.toml"', f'sensor.preset="{WORLD_SENSOR}"',
            f'avoidance.enabled="{"on" if avoidance else "off"}"',
            f'master_avoidance.enabled="{"auto" if avoidance else "off"}"')


def check_obstacles(fig: dict[str, Any], where: str) -> None:
    """Nothing touched, and never nearer than half ``[world] safety_distance_m``."""
    safety_m = ConfigFile.load(CONFIG).section("world").float("safety_distance_m")
    assert fig["slave_collisions"] == 0, where
    d = fig["slave_min_obstacle_distance_m"]
    assert d is not None and d >= 0.5 * safety_m, where


def record_figures(f: Flight, env: Envelope, ws: Workspace) -> dict[str, Any]:
    """What the flight record and the summaries say about the real drone."""
    from master.record.recorder import read_log

    log = read_log(f.dir / "flight.mcap")
    real = log.get("/real/state", [])
    lo_r, hi_r = workspace_box_r(ws)
    p = np.array([m["position_r"] for m in real])
    q = np.array([m["attitude_r"] for m in real])
    mode = np.array([m["mode"] for m in real])
    flying = mode == "flying"
    airborne = np.isin(mode, ["takeoff", "flying", "hold", "landing"])
    sticks = log.get("/pilot/sticks", [])
    manual = [s for s in sticks if s.get("phase") == "manual"]
    full = {k: sum(1 for s in manual if abs(s[k]) >= 0.99) for k in
            ("roll", "pitch", "yaw", "thrust")}
    s = read_json(f.dir / "master.json")
    sl = s.get("slave") or {}
    return {
        "flight": f.name, "seed": f.seed, "rc": f.rc,
        "record_samples": len(real), "flying_samples": int(flying.sum()),
        "rec_max_outside_box_m": float(distance_outside(p, lo_r, hi_r).max()) if len(p) else None,
        "rec_max_tilt_deg": float(tilt_deg(q[airborne]).max()) if airborne.any() else None,
        "rec_min_flying_altitude_m": float(p[flying, 2].min()) if flying.any() else None,
        "manual_stick_samples": len(manual), "full_deflection_samples": full,
        "manual_span_s": (manual[-1]["t_s"] - manual[0]["t_s"]) if manual else 0.0,
        "rms_error_m": s.get("rms_position_error_m"),
        "max_error_m": s.get("max_position_error_m"),
        "failsafe_events": s.get("failsafe_events"),
        "slave_failsafe_events": sl.get("failsafe_events"),
        "slave_collisions": sl.get("collisions"),
        "slave_min_obstacle_distance_m": sl.get("min_obstacle_distance_m"),
        "slave_min_wall_distance_m": sl.get("min_wall_distance_m"),
        "commands_issued": s.get("commands_issued"),
        "virtual_time_at_limits_s": s.get("virtual_time_at_limits_s"),
        "slave_time_at_limits_s": sl.get("time_at_limits_s"),
        "slave_max_outside_box_m": sl.get("max_outside_box_m"),
        "slave_max_tilt_deg": sl.get("max_tilt_deg"),
        "slave_min_flying_altitude_m": sl.get("min_flying_altitude_m"),
        "slave_period_error_p99_ms": sl.get("period_error_p99_ms"),
        "slave_loop_hz": sl.get("loop_hz"),
        "slave_stopped_by": sl.get("stopped_by"),
        "slave_ground_contacts": sl.get("ground_contacts"),
        "slave_ground_contacts_flying": sl.get("ground_contacts_flying"),
        "link_rtt_ms_p50": s.get("link_rtt_ms_p50"),
        "relay": s.get("relay"),
        "proxy": f.proxy.stats() if f.proxy is not None else None,
        "stopped_by": s.get("stopped_by"),
    }


def check_flight(f: Flight, fig: dict[str, Any], env: Envelope) -> None:
    out = f.proc.output() if f.proc else ""
    master_log = (f.dir / "master.log").read_text(errors="replace")
    where = f"{f.name}: {json.dumps(fig, default=str)}\n{out[-2000:]}"
    assert f.rc == 0, where
    assert "slave stopped (exit 0)" in master_log, where
    assert fig["slave_stopped_by"] == "SIGINT", where
    timeline = read_json(f.dir / "timeline.json")
    assert "landed" in timeline, (timeline, where)
    assert timeline["beginner_end"] - timeline["beginner_start"] >= FLY_S - 0.1
    # the beginner really flew, on all four sticks, at full deflection (the pilot phase
    # turns manual at the first burst, after the first pause of up to 1 s)
    assert fig["manual_span_s"] >= FLY_S - 1.0, where
    assert all(n >= 5 * FLY_S for n in fig["full_deflection_samples"].values()), where
    assert fig["commands_issued"][:2] == ["arm", "takeoff"], where
    assert "land" in fig["commands_issued"] and "disarm" in fig["commands_issued"], where
    # an unexpected failsafe fails the flight
    assert fig["failsafe_events"] == 0, where
    assert not fig["slave_failsafe_events"], where
    assert_no_collision(read_json(f.dir / "master.json").get("slave"), where)
    # the envelope, from the flight record (the slave's reports at 100 Hz) ...
    tilt_bound = math.degrees(env.tilt_max_rad) + TILT_MARGIN_DEG
    # (the recorder keeps at most one report per 10 ms of master time: over a jittery
    # link reports arrive bunched and the record holds ~30 of the 100 per second)
    assert fig["record_samples"] > 20 * FLY_S and fig["flying_samples"] > 15 * FLY_S, where
    assert fig["rec_max_outside_box_m"] <= OUTSIDE_MAX_M, where
    assert fig["rec_max_tilt_deg"] <= tilt_bound, where
    assert fig["rec_min_flying_altitude_m"] > 0.0, where
    # ... and from the slave's own summary (every control period)
    assert fig["slave_max_outside_box_m"] <= OUTSIDE_MAX_M, where
    assert fig["slave_max_tilt_deg"] <= tilt_bound, where
    assert fig["slave_min_flying_altitude_m"] > 0.0, where
    assert fig["slave_ground_contacts_flying"] == 0, where
    # the summary carries the tracking error and the time at each limit
    assert fig["rms_error_m"] is not None and fig["max_error_m"] is not None, where
    assert isinstance(fig["slave_time_at_limits_s"], dict) and fig["slave_time_at_limits_s"]
    assert isinstance(fig["virtual_time_at_limits_s"], dict), where
    assert fig["virtual_time_at_limits_s"], where


def fly(tmp_path: Path, flights: list[Flight]) -> None:
    env, ws = limits()
    if SERIAL:
        for f in flights:
            f.start().wait()
    else:
        for f in flights:
            f.start()
        for f in flights:
            f.wait()
    figs = []
    for f in flights:
        fig = record_figures(f, env, ws)
        fig["concurrent"] = not SERIAL
        (f.dir / "figures.json").write_text(json.dumps(fig, indent=2, default=str))
        print(json.dumps(fig, default=str))
        figs.append(fig)
    for f, fig in zip(flights, figs, strict=True):
        check_flight(f, fig, env)
