"""Build: every part of one run, in order — relay, link, recorder, session, slave, page.

:func:`build` starts the parts one after the other; each lands in :class:`Parts` as soon
as it runs, so that :func:`master.report.stop_parts` stops exactly what started.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from common.config import ConfigFile
from common.link import LinkEndpoint
from master.cli import Setup, wants_relay
from master.link import EndpointLink, MasterLink
from master.session import MasterSession
from master.training import TrainingSession

if TYPE_CHECKING:
    from master.fleet import FleetLink
    from master.prediction import PredictiveDisplay
    from master.record.recorder import FlightRecorder
    from master.spawn import SlaveLauncher
    from master.ui.bridge import UiBridge


class StartError(Exception):
    """A part that could not start (a port in use, no joystick): one line, exit 2."""


class RelayPorts(Protocol):
    @property
    def master_sends_to(self) -> int: ...

    @property
    def slave_sends_to(self) -> int: ...


class Relay(Protocol):
    """What the run needs of the impairment relay (``lab.netlab.relay.Relay``; the
    lab is imported only by :mod:`master.impair`)."""

    @property
    def impairment(self) -> Any: ...

    @property
    def schedule(self) -> Any: ...

    @property
    def ports(self) -> RelayPorts: ...

    def stop(self) -> Any: ...

    def stats(self) -> Any: ...

    def write_applied_log(self, path: str) -> int: ...


@dataclass
class Parts:
    """What runs, so that :func:`master.report.stop_parts` stops exactly that."""

    relay: Relay | None = None
    link: MasterLink | None = None
    fleet: FleetLink | None = None   # the link, when it is a fleet's
    recorder: FlightRecorder | None = None
    display: PredictiveDisplay | None = None
    session: MasterSession | None = None
    slave: SlaveLauncher | None = None
    ui: UiBridge | None = None
    truth_path: Path | None = None
    peer_port: int | None = None


def build(setup: Setup, parts: Parts) -> None:
    """Start every part in order; each one lands in ``parts`` as soon as it runs."""
    args, cf, lcfg, fcfg = setup.args, setup.cf, setup.lcfg, setup.fcfg
    slave_overrides = list(setup.overrides)
    if wants_relay(args):
        # the one lab import of the runtime, lazily (master/impair.py; tests/test_layering.py)
        from master.impair import start_relay

        relay = parts.relay = start_relay(
            lcfg, impair=args.impair, impair_up=args.impair_up, impair_down=args.impair_down,
            schedule=args.impair_schedule, seed=setup.seed,
            record_applied=bool(args.relay_log))
        parts.peer_port = relay.ports.master_sends_to
        slave_overrides.append(f"link.master_port={relay.ports.slave_sends_to}")
    if fcfg is not None and not args.training:
        parts.link = parts.fleet = _open_fleet(setup)
    else:
        parts.link = _open_link(setup, parts.peer_port)
    link = parts.link
    if args.record:
        from master.record.recorder import FlightRecorder

        parts.recorder = FlightRecorder(args.record, rate_hz=setup.recorder_rate_hz, metadata={
            "pilot": setup.pilot_name, "transport": lcfg.transport, "config": args.config,
            "overrides": json.dumps(list(setup.overrides)), "training": str(args.training)})
    from master.prediction import PredictiveDisplay

    try:
        parts.display = (None if link is None or fcfg is not None
                         else PredictiveDisplay.from_config(
                             cf, enabled=setup.mcfg.predictive_display))
        session = parts.session = (TrainingSession if args.training else MasterSession)(
            cf, pilot=setup.pilot_name, recorder=parts.recorder, link=link,
            display=parts.display)
    except (RuntimeError, ValueError) as exc:  # ConfigError is a ValueError
        raise StartError(str(exc)) from None
    if link is not None:
        session.transport_name = lcfg.transport
        from master.map import build_map_owner

        try:  # the occupancy map, from the scans the link brings (wire v4)
            session.map = build_map_owner(cf, link)
        except (RuntimeError, ValueError) as exc:  # a bad [map], a room too big for it
            raise StartError(str(exc)) from None
        if session.drone.avoidance is not None:  # the virtual drone brakes for the map
            session.drone.avoidance.set_source(session.map.map.occupied_centers)
    if setup.pilot_name == "joystick":
        try:
            _attach_joystick(session, cf)
        except Exception as exc:  # no device / no SDL joystick support
            raise StartError(f"no joystick: {exc} (use --pilot square)") from None
    if args.spawn_slave:
        parts.slave = _spawn_slave(setup, parts, slave_overrides)
    if not args.headless:
        parts.ui = _start_ui(cf, session)


def _open_fleet(setup: Setup) -> FleetLink:
    """One endpoint per vehicle of ``[fleet]``, behind one link."""
    from master.fleet import FleetLink

    assert setup.fcfg is not None
    try:
        return FleetLink.open(setup.lcfg, setup.fcfg, command_repeats=setup.mcfg.command_repeats,
                              link_timeout_s=setup.mcfg.link_timeout_s)
    except (OSError, ValueError) as exc:
        raise StartError(f"cannot open the link: {exc}") from None


def _open_link(setup: Setup, peer_port: int | None) -> MasterLink | None:
    """The link to the one slave; None in training."""
    lcfg = setup.lcfg
    try:
        if setup.args.training:
            return None
        return EndpointLink(LinkEndpoint.from_config(lcfg, "master", peer_port=peer_port,
                                                     accept_from="slave"))
    except (OSError, ValueError) as exc:
        raise StartError(f"cannot open the link: {exc}") from None


def _spawn_slave(setup: Setup, parts: Parts, overrides: list[str]) -> SlaveLauncher:
    args = setup.args
    log_dir = Path(setup.mcfg.log_dir)
    slave_summary = (Path(args.summary).with_suffix(".slave.json") if args.summary
                     else log_dir / "slave-summary.json")
    parts.truth_path = slave_summary.with_suffix(".truth.npz")
    slave: SlaveLauncher
    if setup.fcfg is not None:
        from master.fleet import FleetSlaves

        slave = FleetSlaves(args.config, setup.fcfg, overrides=overrides, log_dir=log_dir,
                            summary_stem=slave_summary)
    else:
        from master.spawn import SlaveProcess

        slave = SlaveProcess(args.config, setup.lcfg.transport, summary=slave_summary,
                             overrides=overrides, log_file=log_dir / "slave.log",
                             realtime=args.realtime is not None, truth=parts.truth_path)
    slave.start()
    return slave


def _attach_joystick(session: MasterSession, cf: ConfigFile) -> None:
    from master.pilots.gamepad import HotplugJoystick
    from master.pilots.joystick import JoystickPilot

    p = session.pilot
    assert isinstance(p, JoystickPilot)
    dev = HotplugJoystick(p.jcfg.index)
    p.reader = dev.read
    print(f"master: joystick {dev.name!r}" if dev.connected else
          "master: no joystick yet: plug one in (its sticks act once centred)", flush=True)
    from master.pilots.rumble import build_tactile_cue

    session.cue = build_tactile_cue(cf, dev, repr(dev.name or "the joystick"))


def _start_ui(cf: ConfigFile, session: MasterSession) -> UiBridge:
    from master.ui.bridge import UiBridge

    bridge = UiBridge(cf, session)
    bridge.start()
    return bridge
