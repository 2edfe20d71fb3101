"""``python -m master``: the local site — virtual drone, pilot, link, page, recorder.

Usage::

    python -m master [--config FILE] [--pilot joystick|square|hover|auto]
                     [--transport udp|zenoh] [--headless] [--duration S]
                     [--summary FILE] [--status FILE] [--status-every S]
                     [--spawn-slave] [--record FILE.mcap]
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
died, 2 for bad input: every flag (:mod:`common.cli`) and config value is checked before
any socket or process starts, and a bad one prints one line naming the flag or key
(including an address beyond loopback without an HMAC key, and a non-loopback
``[ui] host`` without ``--ui-host``).

:func:`main` is parse → build → run → report, one module each:
:mod:`master.cli` (:func:`~master.cli.parse_args`, :func:`~master.cli.configure`),
:mod:`master.wiring` (:func:`~master.wiring.build`: relay, link, recorder, session,
slave, page), :mod:`master.run` (:func:`~master.run.announce`, :func:`~master.run.run`:
the loop on :class:`common.timing.FixedRateLoop`) and :mod:`master.report`
(:func:`~master.report.stop_parts`, :func:`~master.report.report`: the summary).
"""

from __future__ import annotations

import logging
import signal
import sys
import time

from common.config import ConfigError
from master.cli import configure, parse_args, setup_logging
from master.report import report, stop_parts
from master.run import Flight, StopFlag, announce, run
from master.wiring import Parts, StartError, build

log = logging.getLogger("master")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        setup = configure(args)
    except (ConfigError, ValueError) as exc:
        print(f"master: {exc}", file=sys.stderr)
        return 2
    setup_logging(args.log_level, setup.log_path)
    stop = StopFlag()
    signal.signal(signal.SIGINT, stop.handle)
    signal.signal(signal.SIGTERM, stop.handle)
    parts, flight = Parts(), Flight()
    try:
        build(setup, parts)
        announce(setup, parts)
        run(setup, parts, flight, stop)
    except KeyboardInterrupt:
        log.info("stopping (second interrupt)")
    except (ConfigError, StartError) as exc:
        print(f"master: {exc}", file=sys.stderr)
        flight.exit_code = 2
    finally:
        t_end = time.monotonic()
        ended = stop_parts(setup, parts, flight)
        if parts.session is not None:
            report(setup, parts, flight, stop, t_end, ended)
        if parts.link is not None:
            parts.link.close()
    return flight.exit_code


if __name__ == "__main__":
    sys.exit(main())
