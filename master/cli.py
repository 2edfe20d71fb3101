"""Parse and check: the flags of ``python -m master`` and the configuration they select.

:func:`parse_args` checks every flag (:mod:`common.cli`: one line naming the flag, exit
2), :func:`configure` loads the config with the flags' overrides and checks every value
the master reads, before any socket or process starts (a bad one: one line naming the
file and the key, exit 2; including an address beyond loopback without an HMAC key, and
a non-loopback ``[ui] host`` without ``--ui-host``).
"""

from __future__ import annotations

import argparse
import ipaddress
import logging
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from common.cli import (
    SCHED_FIFO_PRIORITIES,
    OneLineParser,
    existing_file,
    integer,
    number,
    writable_file,
)
from common.config import ConfigError, ConfigFile, read_fields
from common.config.check import check_config
from common.config.impair import ImpairConfig
from common.config.paths import DEFAULT_CONFIG
from common.link import LinkConfig
from common.link.cli import add_link_arguments, link_overrides
from master.config import MasterConfig
from master.sections import SECTIONS as MASTER_SECTIONS
from master.sections import RecorderConfig
from master.ui.config import UiConfig

if TYPE_CHECKING:
    from master.fleet import FleetConfig



# -- the flags: every one checked by argparse ---------------------------------------------
def _impairment(text: str) -> str:
    from master.impair import impairment_arg  # the lab, only for --impair*

    return impairment_arg(text)


def _schedule(text: str) -> str:
    from master.impair import schedule_arg  # the lab, only for --impair-schedule

    return schedule_arg(text)


def _ui_host(text: str) -> str:
    if text != "localhost":
        try:
            ipaddress.ip_address(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected an IP address (e.g. 192.168.1.20, this host's own address) or "
                f"localhost, got {text!r}") from None
    return text


def build_parser() -> OneLineParser:
    ap = OneLineParser(name="master", prog="python -m master",
                       description="Master site: the virtual drone and its pilot.")
    ap.add_argument("--config", default=str(DEFAULT_CONFIG), type=existing_file,
                    help="TOML config file")
    ap.add_argument("--pilot", choices=["joystick", "square", "hover", "auto"],
                    help="input source (default: [master] pilot, i.e. auto)")
    ap.add_argument("--transport", choices=["udp", "zenoh"], help="override [link] transport")
    ap.add_argument("--headless", action="store_true", help="no web page")
    ap.add_argument("--duration", type=number(gt=0, unit="s"), metavar="S",
                    help="stop after S > 0 seconds of link time (default: until Ctrl-C)")
    ap.add_argument("--summary", metavar="FILE", type=writable_file,
                    help="write the run summary JSON here")
    ap.add_argument("--status", metavar="FILE", type=writable_file,
                    help="append a JSON line of the live numbers (loop timing, error, slave "
                         "timing, link) every --status-every s (master/status.py)")
    ap.add_argument("--status-every", type=number(gt=0, unit="s"), default=10.0,
                    metavar="S", help="seconds between --status lines (default 10)")
    ap.add_argument("--spawn-slave", action="store_true", help="start python -m slave too")
    ap.add_argument("--record", metavar="FILE.mcap", type=writable_file,
                    help="flight recorder (MCAP, JSON)")
    ap.add_argument("--impair", metavar="NETEM", type=_impairment,
                    help='relay impairment, e.g. "delay 50ms"')
    ap.add_argument("--impair-up", metavar="NETEM", type=_impairment,
                    help="master→slave only (overrides)")
    ap.add_argument("--impair-down", metavar="NETEM", type=_impairment,
                    help="slave→master only (overrides)")
    ap.add_argument("--impair-schedule", metavar="SCHEDULE", type=_schedule,
                    help='time-varying relay impairment, e.g. "0s: delay 50ms; 20s: delay '
                         '250ms 30ms; 40s: delay 100ms" (both ways, times from the start)')
    ap.add_argument("--relay-log", metavar="FILE.csv", type=writable_file,
                    help="with a relay: write the delay it applied to each datagram")
    ap.add_argument("--seed", type=integer(ge=0), default=None,
                    help="impairment seed, >= 0 ([impair] seed)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config value (TOML syntax), also passed to the slave")
    lo, hi = SCHED_FIFO_PRIORITIES
    ap.add_argument("--realtime", nargs="?", type=integer(ge=lo, le=hi), const=10,
                    default=None, metavar="PRIO",
                    help=f"run the loop thread with SCHED_FIFO (priority {lo}-{hi}, default "
                         "10; the page does not inherit it; a spawned slave asks for its own)")
    ap.add_argument("--training", action="store_true",
                    help="training mode: the virtual drone alone, same page and pilots, "
                         "no slave and no link")
    ap.add_argument("--control", choices=["onboard", "ground"],
                    help="where the position loop runs ([control] mode, design §9)")
    ap.add_argument("--predictor", choices=["none", "ftc"],
                    help="ground control: FTC predictor (4.91)-(4.92) or none")
    ap.add_argument("--lead", choices=["on", "off", "auto"],
                    help="reference lead: the virtual drone rolled forward over the up-link")
    ap.add_argument("--log-level", default="INFO",
                    choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    ap.add_argument("--ui-host", metavar="ADDR", type=_ui_host,
                    help="serve the operator page on ADDR instead of 127.0.0.1 (it has no "
                         "authentication: anyone reaching it can Disarm or Land; prefer an "
                         "SSH tunnel)")
    ap.add_argument("--fleet", action="store_true",
                    help="fly the [fleet] vehicles at their formation offsets (Zenoh)")
    add_link_arguments(ap, "master")
    return ap


def wants_relay(args: argparse.Namespace) -> bool:
    return bool(args.impair or args.impair_up or args.impair_down or args.impair_schedule)


def check_flags(ap: OneLineParser, args: argparse.Namespace) -> None:
    """The flags that exclude or need each other (one line, exit 2)."""
    impair = args.impair or args.impair_up or args.impair_down
    if args.training and (args.spawn_slave or wants_relay(args) or args.fleet):
        ap.fail("--training flies without a slave and a link: drop --spawn-slave, --fleet "
                "and --impair*")
    if impair and args.impair_schedule:
        ap.fail("give --impair* or --impair-schedule, not both")
    if args.relay_log and not wants_relay(args):
        ap.fail("--relay-log logs the relay's delays: give --impair* or --impair-schedule")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = build_parser()
    args = ap.parse_args(argv)
    check_flags(ap, args)
    return args


# -- the configuration, before any socket or process ------------------------------------
@dataclass(frozen=True)
class Setup:
    """The checked flags and configuration of one run."""

    args: argparse.Namespace
    cf: ConfigFile
    overrides: tuple[str, ...]   # --set and the flags' overrides, passed to a spawned slave
    mcfg: MasterConfig
    lcfg: LinkConfig
    fcfg: FleetConfig | None     # with --fleet
    pilot_name: str
    seed: int                    # the relay's
    recorder_rate_hz: float

    @property
    def log_path(self) -> Path:
        return Path(self.mcfg.log_dir) / "master.log"


def configure(args: argparse.Namespace) -> Setup:
    """Load the config with the flags' overrides and check every value the master reads;
    raises :class:`ConfigError` (one line naming the file and the key)."""
    overrides = list(args.set)
    if args.transport:
        overrides.append(f'link.transport="{args.transport}"')
    overrides += [f'control.{k}="{v}"' for k, v in (("mode", args.control), (
        "predictor", args.predictor), ("lead", args.lead)) if v]
    overrides += link_overrides(args, "master")
    cf = ConfigFile.load(args.config).with_overrides(overrides)
    from master.ui_exposure import ui_host_overrides

    cf = cf.with_overrides(ui_host_overrides(
        read_fields(UiConfig, cf.section("ui", required=False), only=["host"])["host"],
        args.ui_host))
    check_config(cf, MASTER_SECTIONS)  # keys (a typo fails, not flies) and values
    mcfg = MasterConfig.from_section(cf.section("master", required=False))
    lcfg = LinkConfig.from_section(cf.section("link", required=False))
    fcfg: FleetConfig | None = None
    if args.fleet:
        from master.fleet import FleetConfig

        fcfg = FleetConfig.from_section(cf.section("fleet"))
        if lcfg.transport != "zenoh":
            raise ConfigError('--fleet flies over Zenoh: set link.transport = "zenoh" (or '
                              "--transport zenoh); UDP stays one to one")
    _validate(cf, mcfg)
    if wants_relay(args):
        from master.impair import check_relay_link

        check_relay_link(lcfg)
    seed = args.seed if args.seed is not None else \
        ImpairConfig.from_section(cf.section("impair", required=False)).seed
    pilot_name = choose_pilot(args.pilot or mcfg.pilot)
    if pilot_name == "joystick" and args.pilot == "joystick":
        _check_joystick(cf)
    return Setup(args, cf, tuple(overrides), mcfg, lcfg, fcfg, pilot_name, seed,
                 RecorderConfig.from_section(cf.section("recorder", required=False)).rate_hz)


def _validate(cf: ConfigFile, mcfg: MasterConfig) -> None:
    """Build the pure objects once so a value that only fails in combination with others
    (the envelope against the vehicle, the predictor's [slave] keys) fails before any
    socket is opened."""
    from master.build import build_drone

    build_drone(cf)
    if mcfg.predictive_display:
        from master.prediction import PhantomPredictor

        PhantomPredictor.from_config(cf)  # the [slave] keys the master reads


def _check_joystick(cf: ConfigFile) -> None:
    """The ``[joystick]`` mapping is valid. A pad need not be there yet: the master
    starts without one, says so, and takes the first one plugged in."""
    from master.pilots.joystick import JoystickConfig

    JoystickConfig.from_section(cf.section("joystick", required=False))


def choose_pilot(name: str) -> str:
    if name != "auto":
        return name
    from master.pilots.joystick import joystick_count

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
