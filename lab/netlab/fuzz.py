"""Structure-aware fuzzer of a live receiver: bounded, loopback only, nothing it sends is used.

It sends the cases of :mod:`lab.netlab.fuzz_cases` (valid messages of the codec's own
encoder with one thing broken, each over a net that makes it unusable) to one UDP port
of a master or a slave, and says, for every datagram, the reason the receiver will
count it under. That prediction (:func:`predict`) is the receiver's own path replayed
here: the codec's ``decode`` with the receiver's key and expected type, then its
``accept_from`` and its sequence filter, given the genuine peer's session and a
sequence number below which that session is stale. So a live campaign can compare,
reason by reason, the receiver's ``rejected_by_reason`` with what was sent.

Two guards:

* a case whose prediction is *used* (no reason: it would steer the drone or the
  phantom) is never sent: :class:`WouldBeUsedError` is raised;
* a case whose prediction is not among the reasons it was designed for is a
  *surprise*: the decoder and PROTOCOL.md §8 disagree. It is still sent (it is refused
  all the same), counted per family in ``surprises`` with one example, and the
  campaign fails on any.

The wire (version, keys, bounds, limits) is read from ``common.link`` when the fuzzer
starts (:mod:`lab.netlab.fuzz_wire`), so it follows a change of the wire.

Library::

    fz = Fuzzer(receives=MessageType.REFERENCE, peer_id="master", key=None, seed=1)
    res = fuzz(port, fz, count=200_000, seconds=60, rate=8000)
    res.by_reason, res.by_family, res.surprises

Command line (JSON result on stdout, a progress line on stderr every few seconds)::

    python -m lab.netlab.fuzz --port 47002 --target slave --count 200000 --seconds 60 \\
        [--rate 8000] [--key-env VAR] [--peer-session HEX --stale-below N] [--avoid-echo HEX]
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Final

from common.link.codec import Rejected, decode
from common.link.protocol import RECEIVED_TYPES, MessageType
from lab.netlab.flood import check_bounds, send_paced
from lab.netlab.fuzz_cases import Case, CaseMaker
from lab.netlab.fuzz_wire import WireModel, wire_model

log = logging.getLogger("lab.netlab.fuzz")

MAX_COUNT: Final = 10_000_000
MAX_SECONDS: Final = 1800.0
MAX_RATE: Final = 200_000.0
#: Unique cases made before sending; the stream cycles through them (every case's
#: prediction is independent of what the receiver saw before, so a repeat counts the same).
DEFAULT_POOL: Final = 20_000
TARGETS: Final = {"slave": (MessageType.REFERENCE, "master"),
                  "master": (MessageType.STATE, "slave")}


class WouldBeUsedError(RuntimeError):
    """The fuzzer made a datagram the receiver would use; it is never sent."""


@dataclass(frozen=True)
class ReceiverModel:
    """What the fuzzer knows of the receiver: its key, the type it takes, the one sender
    it accepts, the genuine peer's session and a stale sequence floor in it, its own
    session (never echoed)."""

    receives: MessageType
    peer_id: str
    key: bytes | None
    peer_session: int | None = None
    stale_floor: int | None = None
    own_session: int | None = None


def predict(data: bytes, rx: ReceiverModel, max_bytes: int) -> str | None:
    """The reason the receiver counts ``data`` under, or None if it would use it.

    The receiver's path (common.link.endpoint): decode, then ``accept_from``, then the
    sequence filter (a session it does not hold is ``unconfirmed_session`` unless the
    message echoes its own session, a sequence number at most the floor of the genuine
    session is ``stale``).
    """
    try:
        msg = decode(data, rx.key, max_bytes=max_bytes, expect=RECEIVED_TYPES[rx.receives])
    except Rejected as exc:
        return exc.reason
    h = msg.header
    if h.sender != rx.peer_id:
        return "unknown_sender"
    if msg.type is MessageType.SCAN:  # a scan never switches sessions (PROTOCOL.md §5)
        # in the genuine session its own stream would take it: never made (None: used)
        return "unconfirmed_session" if h.session != rx.peer_session else None
    if rx.own_session is not None and h.echo_session == rx.own_session:
        return None  # it may switch sessions: used
    if h.session != rx.peer_session:  # (peer_session None: it holds some other one)
        return "unconfirmed_session"
    if rx.stale_floor is not None and h.seq <= rx.stale_floor:
        return "stale"
    return None


@dataclass(frozen=True)
class Prepared:
    """A case ready to send, with the reason predicted for it."""

    case: Case
    reason: str


class Fuzzer:
    """Makes cases for one receiver and predicts each; :meth:`pool` -> prepared cases."""

    def __init__(self, *, receives: MessageType, peer_id: str, key: bytes | None,
                 seed: int = 0, peer_session: int | None = None,
                 stale_floor: int | None = None, own_session: int | None = None,
                 families: tuple[str, ...] | None = None,
                 model: WireModel | None = None) -> None:
        self.wire = model or wire_model()
        self.rx = ReceiverModel(receives, peer_id, key, peer_session, stale_floor,
                                own_session)
        self.maker = CaseMaker(self.wire, receives=receives, peer_id=peer_id, key=key,
                               seed=seed, peer_session=peer_session, stale_floor=stale_floor,
                               avoid_echo=own_session, families=families)
        self.surprises: Counter[str] = Counter()
        self.surprise_examples: dict[str, dict[str, Any]] = {}

    def prepare(self, case: Case) -> Prepared:
        """Predict ``case``; :class:`WouldBeUsedError` if the receiver would use it."""
        reason = predict(case.datagram, self.rx, self.wire.max_datagram_bytes)
        if reason is None:
            raise WouldBeUsedError(f"fuzz case {case.family} would be used by the receiver "
                              f"(refusing to send it): {case.datagram.hex()}")
        if reason not in case.expected:
            key = f"{case.family}:{reason}"
            self.surprises[key] += 1
            self.surprise_examples.setdefault(key, {
                "family": case.family, "got": reason, "expected": sorted(case.expected),
                "datagram_hex": case.datagram.hex()})
        return Prepared(case, reason)

    def next(self) -> Prepared:
        return self.prepare(self.maker.next())

    def pool(self, n: int) -> list[Prepared]:
        return [self.next() for _ in range(n)]


@dataclass
class FuzzResult:
    port: int
    target: str
    keyed: bool
    sent: int = 0
    send_errors: int = 0
    elapsed_s: float = 0.0
    stopped_by: str = "count"
    unique_cases: int = 0
    by_reason: dict[str, int] = field(default_factory=dict)
    by_family: dict[str, int] = field(default_factory=dict)
    surprises: dict[str, int] = field(default_factory=dict)
    surprise_examples: dict[str, dict[str, Any]] = field(default_factory=dict)
    wire_version: int = 0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def fuzz(port: int, fz: Fuzzer, *, count: int, seconds: float, rate: float = 8_000.0,
         pool: int = DEFAULT_POOL, host: str = "127.0.0.1", target: str = "",
         progress_every_s: float = 5.0, go: Callable[[], bool] | None = None) -> FuzzResult:
    """Send up to ``count`` cases of ``fz`` to ``host:port`` within ``seconds`` at most
    ``rate`` per second (loopback only); what was sent, by predicted reason and family.

    ``go``: once the cases are made, wait until it says True (within ``seconds``), so a
    campaign can make them while the drone takes off and start sending on time.
    """
    check_bounds("fuzz", host=host, port=port, count=count, seconds=seconds, rate=rate,
                 max_count=MAX_COUNT, max_seconds=MAX_SECONDS, max_rate=MAX_RATE)
    t_start = time.monotonic()
    cases = fz.pool(max(1, min(pool, count)))
    log.info("fuzz %s: %d cases made in %.1f s", target or port, len(cases),
             time.monotonic() - t_start)
    while go is not None and not go():
        if time.monotonic() - t_start > seconds:
            raise ValueError(f"fuzz: no go within {seconds:g} s")
        time.sleep(0.005)
    seconds = max(1e-3, seconds - (time.monotonic() - t_start))
    turn = iter(range(MAX_COUNT + len(cases)))

    def make() -> tuple[str, bytes]:  # kind: "reason family", split below
        p = cases[next(turn) % len(cases)]
        return f"{p.reason} {p.case.family}", p.case.datagram

    def show(sent: int, elapsed_s: float) -> None:
        log.info("fuzz %s: %d/%d sent in %.1f s", target or port, sent, count, elapsed_s)

    done = send_paced((host, port), make, count=count, seconds=seconds, rate=rate,
                      progress=show, progress_every_s=progress_every_s)
    reasons: Counter[str] = Counter()
    families: Counter[str] = Counter()
    for kind, n in done.by_kind.items():
        reason, family = kind.split(" ")
        reasons[reason] += n
        families[family] += n
    return FuzzResult(port, target, fz.rx.key is not None, done.sent, done.send_errors,
                      done.elapsed_s, done.stopped_by, len(cases),
                      dict(sorted(reasons.items())), dict(sorted(families.items())),
                      dict(sorted(fz.surprises.items())), fz.surprise_examples,
                      fz.wire.version)


def _hex(text: str | None) -> int | None:
    return None if text is None else int(text, 16)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m lab.netlab.fuzz",
        description="Send structure-aware mutations of valid messages to a master's or a "
                    "slave's 127.0.0.1 UDP port, each predicted to be refused; bounded in "
                    "count and time. Prints the result (counts by predicted reason) as JSON.")
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--target", choices=sorted(TARGETS), required=True,
                    help="the receiver: a slave takes references, a master state reports")
    ap.add_argument("--count", type=int, required=True, help="at most this many datagrams")
    ap.add_argument("--seconds", type=float, required=True, help="and at most this long")
    ap.add_argument("--rate", type=float, default=8_000.0, help="datagrams per second (max)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pool", type=int, default=DEFAULT_POOL,
                    help="unique cases made before sending (the stream cycles through them)")
    ap.add_argument("--key-env", metavar="VAR", help="the receiver's HMAC key is in this "
                    "environment variable (default: no key, CRC-32)")
    ap.add_argument("--peer-session", metavar="HEX",
                    help="the genuine peer's session at the receiver (enables the stale net)")
    ap.add_argument("--stale-below", type=int, metavar="N",
                    help="sequence numbers <= N of that session are stale at the receiver")
    ap.add_argument("--avoid-echo", metavar="HEX", help="the receiver's own session")
    ap.add_argument("--families", help="comma-separated subset of the case families")
    ap.add_argument("--go-file", type=Path, metavar="PATH",
                    help="make the cases, then wait for PATH to exist before sending")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s",
                        stream=sys.stderr)
    key = None
    if args.key_env:
        if args.key_env not in os.environ:
            print(f"fuzz: environment variable {args.key_env} is not set", file=sys.stderr)
            return 2
        key = os.environ[args.key_env].encode()
    if (args.peer_session is None) != (args.stale_below is None):
        print("fuzz: give --peer-session and --stale-below together", file=sys.stderr)
        return 2
    receives, peer = TARGETS[args.target]
    try:
        fz = Fuzzer(receives=receives, peer_id=peer, key=key, seed=args.seed,
                    peer_session=_hex(args.peer_session), stale_floor=args.stale_below,
                    own_session=_hex(args.avoid_echo),
                    families=tuple(args.families.split(",")) if args.families else None)
        go_file = args.go_file
        res = fuzz(args.port, fz, count=args.count, seconds=args.seconds, rate=args.rate,
                   pool=args.pool, target=args.target,
                   go=None if go_file is None else go_file.exists)
    except ValueError as exc:
        print(f"fuzz: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(res.to_dict()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
