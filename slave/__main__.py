"""``python -m slave``: the remote site — emulated real drone, slave controller, failsafe.

Usage::

    python -m slave [--config FILE] [--transport udp|zenoh] [--realtime]
                    [--summary FILE] [--truth FILE.npz] [--duration S] [--master-host ADDR]
                    [--slave-host ADDR] [--peer-host ADDR] [--bind-host ADDR]
                    [--router ADDR[:PORT]] [--vehicle ID] [--backend emulated|betaflight-sitl]
                    [--world FILE]
                    [--key-file PATH | --key-env VAR] [--set KEY=VALUE ...]

``--backend betaflight-sitl`` (``[slave] vehicle_backend``) flies Betaflight 4.6's SITL
firmware instead of the emulated drone's own attitude loop, inside a network namespace
the slave makes and removes (root; :mod:`slave.betaflight`, docs/betaflight.md); its
summary then carries ``flight_controller``. ``--world FILE`` (``[world] file``) flies
the emulated drone among the obstacles of a world file that only the slave knows
(docs/world.md): touching one is a collision, counted in the summary.
Runs the control loop at ``[slave] rate_hz`` (500 Hz) on absolute deadlines, receives
the master's references on the ``[link]`` port and sends its state at
``[slave] state_rate_hz`` (100 Hz). Ctrl-C or SIGTERM stop it cleanly; it then prints one
JSON line (the run summary) on stdout, or writes it to ``--summary FILE``. Logs go to
stderr. Every flag and config value is checked before the socket opens: a bad one
prints one line naming the flag or key and exits 2 (:mod:`common.cli`).
``--truth FILE.npz`` records the state of every report sent, stamped in the
link clock (:mod:`slave.truth`), to judge the master's phantoms against. Exit status: 0
after a clean stop, 2 for a configuration error (including an address beyond loopback
without an HMAC key).
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import logging
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import Any

from common.cli import OneLineParser, existing_file, number, writable_file
from common.config import ConfigError, ConfigFile
from common.config.check import check_config
from common.config.paths import DEFAULT_CONFIG
from common.control.quaternion_feedback import QuaternionGains
from common.link import LinkConfig, LinkEndpoint
from common.link.cli import add_link_arguments, describe, link_overrides
from common.link.recording_link import RecordingLink
from common.link.timeline import ReferenceTimeline
from common.models.params import QuadParams
from common.realtime import request_realtime
from common.timing import FixedRateLoop
from slave.betaflight.config import BetaflightConfig
from slave.betaflight.fc import FlightController
from slave.betaflight.netns import why_not
from slave.betaflight.start import start_betaflight
from slave.betaflight.vehicle import BetaflightVehicle
from slave.force_mode import GroundForce, build_ground_force
from slave.sections import SECTIONS
from slave.site import SlaveConfig, SlaveSite, load_parts, run
from slave.truth import TruthLog

log = logging.getLogger("slave")



def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = OneLineParser(
        name="slave",
        prog="python -m slave",
        description="Slave site: emulated real drone tracking the master's virtual drone.",
    )
    ap.add_argument("--config", default=str(DEFAULT_CONFIG), type=existing_file,
                    help="TOML config file (default: configs/default.toml)")
    ap.add_argument("--transport", choices=["udp", "zenoh"],
                    help="override [link] transport")
    ap.add_argument("--realtime", action="store_true",
                    help="ask for SCHED_FIFO (needs root or CAP_SYS_NICE); says if it worked")
    ap.add_argument("--summary", metavar="FILE", type=writable_file,
                    help="write the final JSON summary here instead of stdout")
    ap.add_argument("--truth", metavar="FILE.npz", type=writable_file,
                    help="record (link-clock stamp, position) of every state report sent")
    ap.add_argument("--duration", type=number(gt=0, unit="s"), metavar="S",
                    help="stop by itself after S > 0 seconds (default: run until signalled)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config value, e.g. --set slave.rate_hz=250 "
                         "--set link.slave_port=47102 (VALUE in TOML syntax; repeatable)")
    ap.add_argument("--backend", choices=["emulated", "betaflight-sitl"],
                    help="override [slave] vehicle_backend: the emulated drone (default) or "
                         "Betaflight's SITL firmware in the loop (root; docs/betaflight.md)")
    ap.add_argument("--world", metavar="FILE",
                    help="override [world] file: the obstacles the drone flies among (TOML, "
                         "R frame; e.g. configs/worlds/pillars.toml; docs/world.md)")
    ap.add_argument("--log-level", default="INFO",
                    choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    add_link_arguments(ap, "slave")
    return ap.parse_args(argv)


class StopFlag:
    """Set by SIGINT/SIGTERM (or a deadline); the loop checks it every tick."""

    def __init__(self, deadline: float | None = None) -> None:
        self.signal: str | None = None
        self._deadline = deadline

    def __call__(self) -> bool:
        if self.signal is not None:
            return True
        return self._deadline is not None and time.monotonic() >= self._deadline

    def handle(self, signum: int, _frame: FrameType | None) -> None:
        self.signal = signal.Signals(signum).name


def configure(args: argparse.Namespace
              ) -> tuple[QuadParams, QuaternionGains, SlaveConfig, LinkConfig, GroundForce,
                         BetaflightConfig | None]:
    """(params, gains, [slave], [link], ground force, [betaflight] or None) from the
    config with the flags' overrides, every value the slave reads checked before the
    socket opens; raises :class:`ConfigError` naming the file and the key."""
    overrides = list(args.set)
    if args.backend:
        overrides.append(f'slave.vehicle_backend="{args.backend}"')
    if args.transport:
        overrides.append(f'link.transport="{args.transport}"')
    if args.world is not None:
        overrides.append(f"world.file={json.dumps(args.world)}")
    overrides += link_overrides(args, "slave")
    cf = ConfigFile.load(args.config).with_overrides(overrides)
    check_config(cf, SECTIONS)  # a typo'd key fails, not flies
    params, gains, scfg = load_parts(cf)
    if scfg.vehicle_backend != "emulated" and scfg.world and scfg.world.world.obstacles:
        raise ConfigError(f"config key world.file needs the emulated drone ([slave] "
                          f"vehicle_backend = \"emulated\"): the {scfg.vehicle_backend} "
                          f"backend has no collisions ({cf.origin('world.file')})")
    ground = build_ground_force(cf, params, gains.K_pt)  # [control] against the vehicle
    lcfg = LinkConfig.from_section(cf.section("link", required=False))
    bcfg = (BetaflightConfig.from_section(cf.section("betaflight", required=False))
            if scfg.vehicle_backend == "betaflight-sitl" else None)
    return params, gains, scfg, lcfg, ground, bcfg


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        params, gains, scfg, lcfg, ground, bcfg = configure(args)
    except (ConfigError, ValueError) as exc:
        print(f"slave: {exc}", file=sys.stderr)
        return 2
    if bcfg is not None and (problem := why_not()):
        print(f"slave: {problem}", file=sys.stderr)
        return 2
    logging.basicConfig(level=args.log_level, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    stop = StopFlag(None if args.duration is None else time.monotonic() + args.duration)
    signal.signal(signal.SIGINT, stop.handle)
    signal.signal(signal.SIGTERM, stop.handle)

    realtime: dict[str, Any] = {"requested": args.realtime, "granted": False}
    if args.realtime:
        ok, msg = request_realtime(scfg.realtime_priority)
        realtime.update(granted=ok, message=msg)
        (log.info if ok else log.warning)("slave: %s", msg)

    from common.sim import kernels

    kernels.warm_up()  # before the socket opens: no backlog of references at the start
    fc: FlightController | None = None
    vehicle: BetaflightVehicle | None = None
    if bcfg is not None:
        try:
            fc, vehicle = start_betaflight(bcfg, params, gains, scfg)
        except (OSError, RuntimeError) as exc:
            print(f"slave: the Betaflight SITL backend did not start: {exc}", file=sys.stderr)
            return 2
        if args.duration is not None:  # --duration counts from the end of the start
            stop = StopFlag(time.monotonic() + args.duration)
            signal.signal(signal.SIGINT, stop.handle)
            signal.signal(signal.SIGTERM, stop.handle)
    try:
        link = LinkEndpoint.from_config(lcfg, role="slave",
                                        accept_from=scfg.accept_from or None)
    except (OSError, ValueError) as exc:
        print(f"slave: cannot open the link: {exc}", file=sys.stderr)
        if fc is not None:
            fc.close()
        return 2

    with link, _closing(fc):
        loop = FixedRateLoop(scfg.rate_hz, spin_s=scfg.spin_s,
                             resync_after_periods=scfg.resync_after_periods)
        truth = TruthLog() if args.truth else None
        site = SlaveSite(scfg, params, gains,
                         link if truth is None else RecordingLink(link, truth),
                         loop_stats=loop.stats.recent, final_stats=loop.stats.snapshot,
                         ground=ground, vehicle=vehicle,
                         timeline=(ReferenceTimeline(lcfg.timeline, lcfg.playout)
                                   if link.arrivals is not None else None),
                         arrivals=link.arrivals, buffer=link.playout)
        loop.sleep = site.idle  # wait on the link between ticks: datagrams stamped on arrival
        _warm_up(site)
        where = describe(lcfg, "slave")
        log.info("slave ready: %g Hz loop, state at %g Hz, %s, %s backend, HMAC %s",
                 scfg.rate_hz, scfg.state_rate_hz, where, site.vehicle.backend,
                 "on" if lcfg.authenticated else "off")
        _announce_world(site)
        summary = run(site, loop, stop, clock_ns=link.now_ns)  # the clock of the stamps
        if truth is not None:
            clk = summary.get("delay") or {}
            truth.save(args.truth, {"clock": clk.get("clock"),
                                    "test_clock": clk.get("test_clock")})
            summary["truth"] = {"file": args.truth, "samples": len(truth)}
        if fc is not None:
            summary["flight_controller"] = fc.summary()
    summary = {"event": "slave_summary", "stopped_by": stop.signal or "duration",
               "transport": lcfg.transport, "realtime": realtime, **summary}
    line = json.dumps(summary, separators=(",", ":"), allow_nan=False)
    if args.summary:
        Path(args.summary).write_text(line + "\n")
        log.info("slave: summary written to %s", args.summary)
    else:
        try:
            print(line, flush=True)
        except BrokenPipeError:  # the parent (e.g. a master that spawned us) went away
            log.warning("slave: stdout closed; summary: %s", line)
    log.info("slave stopped (%s): %.1f Hz, period error p50 %.3f ms p99 %.3f ms, %s overruns",
             summary["stopped_by"], summary["loop_hz"] or 0.0,
             summary["period_error_p50_ms"] or 0.0, summary["period_error_p99_ms"] or 0.0,
             summary["overruns"])
    return 0


def _announce_world(site: SlaveSite) -> None:
    """The log lines of the world flown in, the sensor, and what the "auto" defaults of
    ``[sensor]`` and ``[avoidance]`` resolved to (slave/world.py)."""
    c, s = site.contacts, site.sensor
    if site.cfg.world is not None and site.cfg.world.auto_resolved:
        log.info("slave: %s", site.cfg.world.auto_resolved)
    if c is not None:
        w = c.world
        log.info("slave world: %s (%d obstacles%s), drone radius %g m, on collision: %s",
                 w.path or w.name, len(w.obstacles),
                 "" if w.seed is None else f", seed {w.seed}", c.radius_m,
                 "cut the motors" if c.cut_motors else "continue")
    if s is not None:
        log.info("slave sensor: %s, %d rays per scan at %g Hz", s.spec.name,
                 s.rays_per_scan, s.spec.rate_hz)


@contextlib.contextmanager
def _closing(fc: FlightController | None) -> Iterator[None]:
    """Stop the SITL (by PID) and remove its namespace however the run ends."""
    try:
        yield
    finally:
        if fc is not None:
            fc.close()


def _warm_up(site: SlaveSite) -> None:
    """Compile/load the numba kernels before the loop starts, not in its first tick."""
    from common.sim import kernels
    from common.world import geometry

    t0 = time.perf_counter()
    kernels.warm_up()
    geometry.warm_up()
    d = site.vehicle.drone
    d.reset(d.state, motors="off")
    d.step(2)
    d.reset_monitor()  # the summary's limit counters start with the flight
    gc.collect()
    gc.freeze()  # start-up objects never scanned again: shorter GC pauses in the loop
    log.debug("slave: kernels ready in %.2f s", time.perf_counter() - t0)


if __name__ == "__main__":
    sys.exit(main())
