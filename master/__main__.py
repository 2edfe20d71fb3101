"""``python -m master``: the local site — virtual drone, pilot, link, page, recorder.

Usage::

    python -m master [--config FILE] [--pilot joystick|square|hover|auto]
                     [--transport udp|zenoh] [--headless] [--duration S]
                     [--summary FILE] [--spawn-slave] [--record FILE.mcap]
                     [--impair "delay 100ms 20ms loss 10%"] [--realtime [PRIO]]
                     [--impair-schedule "0s: delay 50ms; 20s: delay 250ms"]
                     [--relay-log FILE.csv]
                     [--control onboard|ground] [--predictor none|ftc] [--lead on|off]
                     [--master-host ADDR] [--slave-host ADDR] [--peer-host ADDR]
                     [--bind-host ADDR] [--router ADDR[:PORT]] [--vehicle ID]
                     [--key-file PATH | --key-env VAR]
                     [--ui-host ADDR] [--fleet] [--training] [--set KEY=VALUE ...]

``auto`` flies with the joystick if one is connected, else the scripted square.
``--spawn-slave`` starts ``python -m slave`` with the same config, transport and
``--set`` overrides, and stops it at the end (SIGINT, SIGTERM, kill; bounded).
``--fleet`` flies the vehicles of ``[fleet]`` at their formation offsets over Zenoh
(:mod:`master.fleet`; with ``--spawn-slave`` one slave per vehicle).
``--duration`` counts from the first state report of the slave (its start-up is not
flight time). ``--impair`` puts the user-space impairment relay between the two (UDP).
``--training`` flies the virtual drone alone (no slave, no link; :mod:`master.training`).
Ctrl-C (or SIGTERM) stops the master and the slave, flushes the log and writes the
summary. Exit status: 0 after a clean run, 1 if the link never came up or the slave
died, 2 for a configuration error (including an address beyond loopback without an
HMAC key, and a non-loopback ``[ui] host`` without ``--ui-host``).
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import time
from dataclasses import replace
from pathlib import Path
from types import FrameType
from typing import Any

from common.config import ConfigError, ConfigFile
from common.config.sections import check_keys
from common.link import LinkConfig, LinkEndpoint
from common.link.cli import add_link_arguments, describe, link_overrides
from common.realtime import request_realtime
from master.session import LoopTiming, MasterConfig, MasterSession
from master.training import TRAINING_SUMMARY_KEYS, TrainingSession

log = logging.getLogger("master")

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "configs" / "default.toml"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m master",
                                 description="Master site: the virtual drone and its pilot.")
    ap.add_argument("--config", default=str(DEFAULT_CONFIG), help="TOML config file")
    ap.add_argument("--pilot", choices=["joystick", "square", "hover", "auto"],
                    help="input source (default: [master] pilot, i.e. auto)")
    ap.add_argument("--transport", choices=["udp", "zenoh"], help="override [link] transport")
    ap.add_argument("--headless", action="store_true", help="no web page")
    ap.add_argument("--duration", type=float, metavar="S",
                    help="stop after S seconds of link time (default: until Ctrl-C)")
    ap.add_argument("--summary", metavar="FILE", help="write the run summary JSON here")
    ap.add_argument("--spawn-slave", action="store_true", help="start python -m slave too")
    ap.add_argument("--record", metavar="FILE.mcap", help="flight recorder (MCAP, JSON)")
    ap.add_argument("--impair", metavar="NETEM", help='relay impairment, e.g. "delay 50ms"')
    ap.add_argument("--impair-up", metavar="NETEM", help="master→slave only (overrides)")
    ap.add_argument("--impair-down", metavar="NETEM", help="slave→master only (overrides)")
    ap.add_argument("--impair-schedule", metavar="SCHEDULE",
                    help='time-varying relay impairment, e.g. "0s: delay 50ms; 20s: delay '
                         '250ms 30ms; 40s: delay 100ms" (both ways, times from the start)')
    ap.add_argument("--relay-log", metavar="FILE.csv",
                    help="with a relay: write the delay it applied to each datagram")
    ap.add_argument("--seed", type=int, default=None, help="impairment seed ([impair] seed)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config value (TOML syntax), also passed to the slave")
    ap.add_argument("--realtime", nargs="?", type=int, const=10, default=None, metavar="PRIO",
                    help="run the loop thread with SCHED_FIFO (default priority 10; the "
                         "page does not inherit it; a spawned slave asks for its own)")
    ap.add_argument("--training", action="store_true",
                    help="training mode: the virtual drone alone, same page and pilots, "
                         "no slave and no link")
    ap.add_argument("--control", choices=["onboard", "ground"],
                    help="where the position loop runs ([control] mode, SPEC 8.2)")
    ap.add_argument("--predictor", choices=["none", "ftc"],
                    help="ground control: FTC predictor (4.91)-(4.92) or none")
    ap.add_argument("--lead", choices=["on", "off"],
                    help="reference lead: the virtual drone rolled forward over the up-link")
    ap.add_argument("--log-level", default="INFO",
                    choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    ap.add_argument("--ui-host", metavar="ADDR",
                    help="serve the operator page on ADDR instead of 127.0.0.1 (it has no "
                         "authentication: anyone reaching it can Disarm or Land; prefer an "
                         "SSH tunnel)")
    ap.add_argument("--fleet", action="store_true",
                    help="fly the [fleet] vehicles at their formation offsets (Zenoh)")
    add_link_arguments(ap, "master")
    return ap.parse_args(argv)


class StopFlag:
    def __init__(self) -> None:
        self.signal: str | None = None

    def handle(self, signum: int, _frame: FrameType | None) -> None:
        if self.signal is not None:  # second Ctrl-C: stop now
            raise KeyboardInterrupt
        self.signal = signal.Signals(signum).name


def choose_pilot(name: str) -> str:
    if name != "auto":
        return name
    from master.joystick import joystick_count

    return "joystick" if joystick_count() > 0 else "square"


def setup_logging(level: str, log_path: Path) -> None:
    log_path.parent.mkdir(parents=True, exist_ok=True)
    fmt = logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s")
    root = logging.getLogger()
    root.setLevel(level)
    sh = logging.StreamHandler(sys.stderr)
    sh.setFormatter(fmt)
    sh.setLevel(level)
    fh = logging.FileHandler(log_path, mode="w")
    fh.setFormatter(fmt)
    fh.setLevel("DEBUG" if level == "DEBUG" else "INFO")
    root.handlers[:] = [sh, fh]


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        base = ConfigFile.load(args.config)
        overrides = list(args.set)
        if args.transport:
            overrides.append(f'link.transport="{args.transport}"')
        overrides += [f'control.{k}="{v}"' for k, v in (("mode", args.control), (
            "predictor", args.predictor), ("lead", args.lead)) if v]
        overrides += link_overrides(args, "master")
        cf = base.with_overrides(overrides)
        from master.ui_exposure import ui_host_overrides

        ui_sets = ui_host_overrides(cf.section("ui", required=False).str("host", "127.0.0.1"),
                                    args.ui_host)
        cf = cf.with_overrides(ui_sets)
        mcfg = MasterConfig.from_section(cf.section("master", required=False))
        lcfg = LinkConfig.from_section(cf.section("link", required=False))
        fcfg = None
        if args.fleet:
            from master.fleet import FleetConfig

            fcfg = FleetConfig.from_section(cf.section("fleet"))
        _validate(cf)
        check_keys(cf, sides=("common", "master"))  # a typo'd key fails, not flies
    except (ConfigError, ValueError) as exc:
        print(f"master: {exc}", file=sys.stderr)
        return 2
    log_dir = Path(mcfg.log_dir)
    log_path = log_dir / "master.log"
    setup_logging(args.log_level, log_path)
    pilot_name = choose_pilot(args.pilot or mcfg.pilot)

    stop = StopFlag()
    signal.signal(signal.SIGINT, stop.handle)
    signal.signal(signal.SIGTERM, stop.handle)

    relay = None
    slave = None
    display = None
    truth_path: Path | None = None
    ui = None
    recorder = None
    link = None
    session: MasterSession | None = None
    exit_code = 0
    t_link_up: float | None = None
    timing: LoopTiming | None = None
    ui_stats: dict[str, Any] | None = None
    try:
        impair = args.impair or args.impair_up or args.impair_down
        if args.training and (args.spawn_slave or impair or args.fleet):
            raise ConfigError("--training flies without a slave and a link: drop "
                              "--spawn-slave, --fleet and --impair*")
        slave_overrides = list(overrides)
        peer_port = None
        if impair and args.impair_schedule:
            raise ConfigError("give --impair* or --impair-schedule, not both")
        if impair or args.impair_schedule:
            # the one lab import of the runtime, lazily (master/impair.py; tests/test_layering.py)
            from master.impair import start_relay

            seed = args.seed if args.seed is not None else \
                cf.section("impair", required=False).int("seed", 0)
            relay = start_relay(lcfg, impair=args.impair, impair_up=args.impair_up,
                                impair_down=args.impair_down, schedule=args.impair_schedule,
                                seed=seed, record_applied=bool(args.relay_log))
            peer_port = relay.ports.master_sends_to
            slave_overrides.append(f"link.master_port={relay.ports.slave_sends_to}")
        try:
            if args.training:
                link = None
            elif fcfg is not None:
                from master.fleet import FleetLink

                link = FleetLink.open(lcfg, fcfg, command_repeats=mcfg.command_repeats,
                                      link_timeout_s=mcfg.link_timeout_s)
            else:
                link = LinkEndpoint.from_config(lcfg, "master", peer_port=peer_port,
                                                accept_from="slave")
        except (OSError, ValueError) as exc:
            print(f"master: cannot open the link: {exc}", file=sys.stderr)
            return 2
        if args.record:
            from master.recorder import FlightRecorder

            rate = cf.section("recorder", required=False).float("rate_hz", 100.0, gt=0)
            recorder = FlightRecorder(args.record, rate_hz=rate, metadata={
                "pilot": pilot_name, "transport": lcfg.transport, "config": args.config,
                "overrides": json.dumps(overrides), "training": str(args.training)})
        try:
            from master.prediction import PredictiveDisplay, RecordingLink

            display = (None if link is None or fcfg is not None
                       else PredictiveDisplay.from_config(cf))
            session = (TrainingSession if args.training else MasterSession)(
                cf, pilot=pilot_name, recorder=recorder,
                link=link if display is None else RecordingLink(link, display.history))  # type: ignore[arg-type]
        except (ConfigError, RuntimeError, ValueError) as exc:
            print(f"master: {exc}", file=sys.stderr)
            return 2
        if link is not None:
            session.transport_name = lcfg.transport
        if fcfg is not None and link is not None:
            link.attach(session)
        if pilot_name == "joystick":
            try:
                _attach_joystick(session, cf)
            except Exception as exc:  # no device / no SDL joystick support
                print(f"master: no joystick: {exc} (use --pilot square)", file=sys.stderr)
                return 2
        if args.spawn_slave:
            from master.spawn import SlaveProcess

            slave_summary = (Path(args.summary).with_suffix(".slave.json") if args.summary
                             else log_dir / "slave-summary.json")
            truth_path = slave_summary.with_suffix(".truth.npz")
            if fcfg is not None:
                from master.fleet import FleetSlaves

                slave = FleetSlaves(args.config, fcfg, overrides=slave_overrides,
                                    log_dir=log_dir, summary_stem=slave_summary)
            else:
                slave = SlaveProcess(args.config, lcfg.transport, summary=slave_summary,
                                     overrides=slave_overrides, log_file=log_dir / "slave.log",
                                     realtime=args.realtime is not None,
                                     truth=truth_path)
            slave.start()
        if not args.headless:
            ui = _start_ui(cf, session, display)
        where = describe(lcfg if fcfg is None else replace(lcfg, zenoh_listener="master"),
                         "master", peer_port=peer_port)
        print(f"master: pilot {pilot_name}, " + (
            "training mode: the virtual drone alone (no slave, no link)" if link is None
            else f"transport {where}, HMAC {'on' if lcfg.authenticated else 'off'}"),
            flush=True)
        if fcfg is not None and link is not None:
            print(f"master: fleet of {len(fcfg.vehicles)}: " + ", ".join(
                f"{v} at {list(o)} m" for v, o in zip(fcfg.vehicles, fcfg.offsets_r_m,
                                                      strict=True)), flush=True)
        if relay is not None:
            what = (f"{relay.impairment.up} / {relay.impairment.down}"
                    if relay.schedule is None else f"schedule {relay.schedule}")
            print(f"master: impairment relay up: {what} (master -> "
                  f":{relay.ports.master_sends_to}, slave -> :{relay.ports.slave_sends_to})",
                  flush=True)
        print(f"master: {session.compensation.describe()}", flush=True)
        if session.compensation.cfg.mode == "ground" and not (
                lcfg.playout.mode == "on" and lcfg.playout.fixed_ms > 0):
            log.warning("ground control without a fixed playout: the loop delay varies; "
                        "use --set link.playout='\"on\"' --set link.playout_ms=<H>")
        elif session.compensation.cfg.mode == "ground":
            print(f"master: loop delay h = H_up + H_down ≈ {2 * lcfg.playout.fixed_ms:.0f} ms "
                  f"(fixed playout {lcfg.playout.fixed_ms:g} ms each way) + sampling",
                  flush=True)
        if slave is not None:
            print(f"master: slave started, pid {slave.pid}, log {slave.log_path}", flush=True)
            print(f"master: slave {_slave_realtime(slave.realtime)}", flush=True)
        if ui is not None:
            from master.ui_exposure import page_warning

            ucfg = cf.section("ui", required=False)
            warning = page_warning(ucfg.str("host", "127.0.0.1"), ucfg.int("port", 8080))
            if warning:
                print(warning, flush=True)
                log.warning("%s", warning)
            print(f"UI: {ui.url}", flush=True)
        print(f"master: log {log_path}" + (f", flight record {args.record}" if args.record
                                          else ""), flush=True)

        period = 1.0 / lcfg.rate_hz
        # The page's render thread shares the GIL with this loop: hand the GIL over
        # every 1 ms (default 5 ms) so the 100 Hz ticks are not delayed behind it.
        sys.setswitchinterval(0.001)
        if args.realtime is not None:
            _, msg = request_realtime(args.realtime, reset_on_fork=True)
            log.info("realtime (loop thread; children do not inherit it): %s", msg)
        session.restart_clock()
        t_start = time.monotonic()
        next_t = t_start
        ui_every = max(1, round(lcfg.rate_hz / mcfg.ui_rate_hz))
        timing = LoopTiming(period)
        while stop.signal is None:
            timing.started(time.monotonic(), next_t)
            session.tick()
            if display is not None:
                display.update(session, link)
            if (recorder is not None and session.counters.ticks % 10 == 0
                    and hasattr(link, "delay_brief")):  # one link (a fleet: per vehicle)
                _record_delay(recorder, session, link, display)
            now = time.monotonic()
            if t_link_up is None and (session.phantom is not None or link is None):
                t_link_up = now  # training: the flight time counts from the start
                if link is not None:
                    log.info("link up after %.2f s (slave mode %s)", now - t_start,
                             session.slave_mode)
            if ui is not None:
                _ui_step(ui, session, ui_every)
            if args.duration is not None and t_link_up is not None \
                    and now - t_link_up >= args.duration:
                break
            if t_link_up is None and now - t_start > mcfg.slave_startup_timeout_s \
                    and (args.spawn_slave or args.duration is not None):
                log.error("no state report from the slave within %.0f s",
                          mcfg.slave_startup_timeout_s)
                exit_code = 1
                break
            if slave is not None and not slave.alive():
                log.error("the slave exited (code %s)", slave.proc.returncode if slave.proc
                          else None)
                exit_code = 1
                break
            next_t += period
            if next_t - time.monotonic() < -10 * period:
                next_t = time.monotonic()
            _wait_until(session, next_t)
        if stop.signal is not None:
            log.info("stopping (%s)", stop.signal)
    except KeyboardInterrupt:
        log.info("stopping (second interrupt)")
    except ConfigError as exc:
        print(f"master: {exc}", file=sys.stderr)
        exit_code = 2
    finally:
        t_end = time.monotonic()
        page_fleet = None
        if ui is not None:
            ui_stats = ui.stats()
            last = getattr(ui, "last", None)
            if last is not None and last.fleet:  # what the page showed last, per vehicle
                page_fleet = {v.id: {"state": v.state, "mode": v.mode,
                                     "failsafe": v.failsafe} for v in last.fleet}
            ui.stop()
        slave_summary_data = None
        if slave is not None:
            slave.stop(mcfg.slave_stop_timeout_s)
            slave_summary_data = slave.summary()
        relay_stats = None
        if relay is not None:
            relay.stop()
            relay_stats = relay.stats().to_dict()
            if args.relay_log:
                relay.write_applied_log(args.relay_log)
        if session is not None:
            if recorder is not None:
                for t, e in session.events:
                    recorder.event(t, e)
                recorder.close()
            dur = (t_end - t_link_up) if t_link_up is not None else session.now()
            summary = session.summary(dur)
            summary["stopped_by"] = stop.signal or ("duration" if exit_code == 0 else "error")
            if timing is not None:
                summary.update(timing.summary())
            if ui_stats is not None:
                summary["ui"] = ui_stats
            if fcfg is not None:
                summary["fleet"] = link.summary()
                summary["fleet"]["page"] = page_fleet
                for vid, ss in (slave_summary_data or {}).items():
                    summary["fleet"]["vehicles"][vid]["slave"] = ss
                slave_summary_data = None
            if slave_summary_data is not None:
                summary["slave"] = slave_summary_data
                summary["slave_loop_hz_final"] = slave_summary_data.get("loop_hz")
                summary["slave_period_error_p99_ms_final"] = \
                    slave_summary_data.get("period_error_p99_ms")
            if link is not None and fcfg is not None:
                summary["link_delay"] = link.delay_snapshot(fresh=True)  # per vehicle
            elif link is not None:
                from master.delay_report import delay_summary

                summary["link_delay"] = link.delay_snapshot(fresh=True)
                summary.update(delay_summary(summary["link_delay"], slave_summary_data))
                if display is not None:
                    from master.prediction import predictive_summary

                    summary.update(predictive_summary(display, truth_path,
                                                      link.timesync.estimate()))
                    if args.summary:  # for python -m master.delay_plot
                        display.save(Path(args.summary).with_suffix(".phantoms.npz"))
            if session.coupling is not None:  # [bilateral] enabled
                summary["bilateral"] = session.coupling.stats()
            if relay_stats is not None:
                summary["relay"] = relay_stats
            if args.record:
                summary["record"] = args.record
            line = json.dumps(summary, indent=2, allow_nan=False, default=str)
            if args.summary:
                Path(args.summary).parent.mkdir(parents=True, exist_ok=True)
                Path(args.summary).write_text(line + "\n")
                print(f"master: summary {args.summary}", flush=True)
            if session.phantom is None and exit_code == 0 and link is not None and (
                    args.spawn_slave or args.duration):
                exit_code = 1
            print("master: " + _one_line(summary), flush=True)
        if link is not None:
            link.close()
    return exit_code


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


def _validate(cf: ConfigFile) -> None:
    """Build the pure objects once so a bad key fails before any socket is opened."""
    from master.build import build_drone
    from master.joystick import JoystickConfig
    from master.pilots import PilotConfig

    build_drone(cf)
    PilotConfig.from_section(cf.section("pilot", required=False))
    JoystickConfig.from_section(cf.section("joystick", required=False))
    from master.rumble import RumbleConfig

    RumbleConfig.from_section(cf.section("joystick", required=False))
    from common.control.bilateral import BilateralConfig

    BilateralConfig.from_section(cf.section("bilateral", required=False))


def _one_line(s: dict[str, Any]) -> str:
    keys = TRAINING_SUMMARY_KEYS if s.get("mode") == "training" else (
        "duration_s", "refs_sent", "states_received", "datagrams_rejected",
        "rms_position_error_m", "max_position_error_m", "virtual_path_length_m",
        "link_rtt_ms_p50", "failsafe_events", "rms_m", "rms_shifted_m", "max_m",
        "ground_fallback")
    return " ".join(f"{k}={s.get(k)}" for k in keys)


def _attach_joystick(session: MasterSession, cf: ConfigFile) -> None:
    from master.joystick import JoystickPilot, PygameJoystick

    p = session.pilot
    assert isinstance(p, JoystickPilot)
    dev = PygameJoystick(p.jcfg.index)
    p.reader = dev.read
    print(f"master: joystick {dev.name!r}", flush=True)
    from master.rumble import attach_tactile_cue

    attach_tactile_cue(session, cf, dev.js, repr(dev.name))  # [joystick] rumble*


def _record_delay(recorder: Any, session: MasterSession, link: LinkEndpoint,
                  display: Any) -> None:
    """``/link/delay`` at 10 Hz: what the master knows of the clock and the delays."""
    b = link.delay_brief()
    ph = session.phantom
    t = session.now()
    recorder.write("/link/delay", t, {
        "t_s": t, "offset_ms": b["offset_ms"], "skew_ppm": b["skew_ppm"],
        "one_way_down_ms": b["one_way_in_ms"], "one_way_up_ms": b["one_way_out_ms"],
        "playout_down_ms": b["playout_ms"], "late_fraction_down": b["late_fraction"],
        "up_delay_ms": None if ph is None else ph.report.ref_age_ms,
        "horizon_ms": None if display is None or display.latest is None
        else display.latest.horizon_s * 1e3, "link_ns": b["now_ns"]})


def _start_ui(cf: ConfigFile, session: MasterSession, display: Any = None) -> Any:
    from master.ui_bridge import UiBridge

    bridge = UiBridge(cf, session, display)
    bridge.start()
    return bridge


def _ui_step(ui: Any, session: MasterSession, every: int) -> None:
    ui.drain()
    if session.counters.ticks % every == 0:
        ui.publish()


if __name__ == "__main__":
    sys.exit(main())
