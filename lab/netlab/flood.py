"""Bounded datagram flooder: random bytes and mutated valid datagrams, to 127.0.0.1 only.

A robustness tool for the link's receivers (the master's and the slave's UDP ports): it
sends at most ``count`` datagrams, for at most ``seconds``, at most ``rate`` per second,
then stops by itself. Nothing it sends should ever be accepted by a master or a slave:

* **random**: 0 … 1100 random bytes (some above the 1024-byte limit);
* **byte mutations** of valid encoded datagrams (Reference and StateReport): 1–4 bit
  flips, 1–4 bytes replaced, truncation, extension, insertion, deletion, splicing;
* **structural mutations**: the valid msgpack map re-packed with one field made wrong
  (NaN/inf/huge floats, a non-unit quaternion, bad version or type, a key removed or
  added, a value of the wrong type, a non-map payload), always with a valid trailer
  (the CRC-32, or the tag when the flooder is given the link's key);
* optionally **forged** datagrams: valid messages tagged with a wrong HMAC key.

Without a key, a receiver checks the CRC-32 trailer before parsing, so a corrupted
datagram is simply "bad_checksum". To keep the parser and the schema checks behind it
under fire, half of the random and byte-mutated datagrams (:data:`RESEAL_FRACTION`) get
a valid CRC-32 of their mutated body (the mutation is applied to the body, then the
trailer re-computed): those reach "not_msgpack", "schema", "non_finite", … like the
structural mutations do. With a key, the byte mutations keep the genuine tag and all
fail the tag check ("bad_mac").

Every valid base message comes from the sender id ``fuzz-0000`` (never ``master`` or
``slave``, and no 1–4 byte change turns it into either), with a random session, so even
a mutation that still decodes is refused by the receiver's ``accept_from`` check
("unknown_sender"); on an HMAC link everything fails the tag check first.

Library::

    res = flood(port, count=100_000, seconds=20, rate=8000, seed=1)
    res.sent, res.by_kind

Command line (JSON result on stdout)::

    python -m lab.netlab.flood --port 47002 --count 100000 --seconds 20 [--rate 8000]
"""

from __future__ import annotations

import argparse
import json
import math
import random
import socket
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import msgpack

from common.link.codec import CRC_BYTES, TAG_BYTES, encode, seal
from common.link.protocol import Command, Header, Message, Mode, Reference, StateReport
from common.link.transport import require_loopback

__all__ = ["FUZZ_SENDER", "KINDS", "RESEAL_FRACTION", "FloodResult", "Mutator", "Paced",
           "check_bounds", "flood", "main", "send_paced"]

FUZZ_SENDER = "fuzz-0000"
KINDS = ("random", "bitflip", "bytes", "truncate", "extend", "insert", "delete", "splice",
         "field", "forged")
DEFAULT_KINDS = tuple(k for k in KINDS if k != "forged")
MAX_COUNT = 10_000_000
MAX_SECONDS = 600.0
MAX_RATE = 200_000.0
#: Without a key: the share of random and byte-mutated datagrams sent with a valid CRC-32.
RESEAL_FRACTION = 0.5


def _base_messages(rng: random.Random, n: int) -> list[Message]:
    """``n`` valid messages (half references, half state reports) from FUZZ_SENDER."""
    out: list[Message] = []
    for i in range(n):
        h = Header(FUZZ_SENDER, rng.getrandbits(63) | 1, rng.randrange(1, 2**40),
                   time.monotonic_ns(), rng.getrandbits(40), rng.randrange(0, 10**7),
                   rng.getrandbits(63))
        a = rng.uniform(-math.pi, math.pi)
        q = (math.cos(a / 2), 0.0, math.sin(a / 2), 0.0)
        x = tuple(rng.uniform(-5, 5) for _ in range(3))
        v = tuple(rng.uniform(-2, 2) for _ in range(3))
        if i % 2 == 0:  # by keyword: a field added to the wire keeps its default
            p: Reference | StateReport = Reference(
                xi_v=x, xi_dot_v=v, q_v=q, q_vpsi=q, command=rng.choice(list(Command)),
                command_counter=rng.randrange(0, 2**32), pilot="fuzz")
        else:
            p = StateReport(
                xi_r=x, xi_dot_r=v, q_r=q, omega_r=tuple(rng.uniform(-1, 1) for _ in range(3)),
                rotor_speeds_rad_s=tuple(rng.uniform(0, 500) for _ in range(4)),
                mode=rng.choice(list(Mode)), failsafe="ok", armed=rng.random() < 0.5,
                loop_hz=500.0, period_error_p99_ms=0.1, overruns=0,
                ref_age_ms=rng.choice([None, 1.5]), refs_accepted=rng.randrange(10**6))
        out.append(Message(h, p))
    return out


_BAD_FLOATS = (math.nan, math.inf, -math.inf, 1e300, -1e300, 1e6, 0.0)


class Mutator:
    """Deterministic (seeded) generator of hostile datagrams; :meth:`next` -> (kind, bytes)."""

    def __init__(self, seed: int = 0, *, kinds: tuple[str, ...] = DEFAULT_KINDS,
                 key: bytes | None = None, corpus_size: int = 64) -> None:
        bad = [k for k in kinds if k not in KINDS]
        if bad or not kinds:
            raise ValueError(f"flood kinds must be among {', '.join(KINDS)}, got {kinds}")
        self.rng = random.Random(seed)
        self.kinds = kinds
        self.key = key
        self.wrong_key = bytes(self.rng.getrandbits(8) for _ in range(32))
        msgs = _base_messages(self.rng, corpus_size)
        # the bytes a real peer would send (tagged with the link's key when it has one)
        self.valid = [encode(m, key) for m in msgs]
        self.forged = [encode(m, self.wrong_key) for m in msgs]
        self.bodies = [d[:-(TAG_BYTES if key else CRC_BYTES)] for d in self.valid]
        self.maps = [msgpack.unpackb(b, raw=False) for b in self.bodies]

    def _rand_bytes(self, n: int) -> bytes:
        return self.rng.randbytes(n)

    def next(self) -> tuple[str, bytes]:
        """One hostile datagram and its kind (one of :data:`KINDS`)."""
        r = self.rng
        kind = r.choice(self.kinds)
        # keyless: mutate the body and re-append a valid CRC-32 (see the module docstring)
        reseal = self.key is None and r.random() < RESEAL_FRACTION
        corpus = self.bodies if reseal else self.valid
        base = bytearray(r.choice(corpus))
        if kind == "random":
            data = self._rand_bytes(r.choice((0, 1, 2, 8, 16, 17, 64, 220, 300, 1024, 1025,
                                              1100)) if r.random() < 0.3
                                    else r.randrange(0, 1101))
            return kind, seal(data) if reseal else data
        if kind == "bitflip":
            for _ in range(r.randint(1, 4)):
                i = r.randrange(len(base))
                base[i] ^= 1 << r.randrange(8)
        elif kind == "bytes":
            for _ in range(r.randint(1, 4)):
                base[r.randrange(len(base))] = r.randrange(256)
        elif kind == "truncate":
            del base[r.randrange(len(base)):]
        elif kind == "extend":
            base += self._rand_bytes(r.randint(1, 64))
        elif kind == "insert":
            i = r.randrange(len(base) + 1)
            base[i:i] = self._rand_bytes(r.randint(1, 4))
        elif kind == "delete":
            i = r.randrange(len(base))
            del base[i:i + r.randint(1, 4)]
        elif kind == "splice":
            other = r.choice(corpus)
            i, j = r.randrange(len(base)), r.randrange(len(other))
            base = base[:i] + other[j:]
        elif kind == "field":
            return kind, self._field_mutation()
        elif kind == "forged":
            return kind, r.choice(self.forged)
        return kind, seal(bytes(base)) if reseal else bytes(base)

    def _field_mutation(self) -> bytes:
        """A valid map with one field made wrong, re-packed with a valid trailer."""
        r = self.rng
        m = json.loads(json.dumps(r.choice(self.maps)))  # deep copy of plain types
        p = m["p"]
        op = r.randrange(9)
        if op == 0:  # a non-finite or huge float in a vector
            k = r.choice([k for k, v in p.items() if isinstance(v, list)])
            p[k][r.randrange(len(p[k]))] = r.choice(_BAD_FLOATS)
        elif op == 1:  # a non-unit quaternion
            p["q"] = [r.uniform(-2, 2) for _ in range(4)]
        elif op == 2:
            m["v"] = r.choice([0, 2, 255, -1, "1", 1.0])
        elif op == 3:
            m["t"] = r.choice(["", "cmd", "REF", 1, None])
        elif op == 4:
            del m[r.choice(list(m))]
        elif op == 5:
            m[r.choice(["x", "extra", "pp"])] = r.randrange(100)
        elif op == 6:  # wrong value type somewhere in the payload
            k = r.choice(list(p))
            p[k] = r.choice(["s", None, True, [], {}, 2**70, -1, b"\x00"])
        elif op == 7:
            m["p"] = r.choice([[], "p", 0, None])
        else:  # header integers out of range
            m[r.choice(["ss", "n", "ts", "ec", "eh", "es"])] = r.choice([-1, 0, 2**64, 1.5])
        try:
            data = msgpack.packb(m, use_bin_type=True)
        except (OverflowError, ValueError, TypeError):
            data = msgpack.packb({"v": 1, "t": "ref", "p": None}, use_bin_type=True)
        return seal(data, self.key)


@dataclass
class FloodResult:
    port: int
    sent: int = 0
    send_errors: int = 0
    elapsed_s: float = 0.0
    stopped_by: str = "count"
    by_kind: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Paced:
    """What :func:`send_paced` did."""

    sent: int
    send_errors: int
    elapsed_s: float
    stopped_by: str                  # "count" or "seconds"
    by_kind: dict[str, int]          # datagrams sent per kind


def check_bounds(what: str, *, host: str, port: int, count: int, seconds: float,
                 rate: float, max_count: int = MAX_COUNT, max_seconds: float = MAX_SECONDS,
                 max_rate: float = MAX_RATE) -> None:
    """ValueError unless the run is loopback-only and bounded in count, time and rate."""
    require_loopback(host)
    if not 0 < port <= 65535:
        raise ValueError(f"{what} port must be in 1..65535, got {port}")
    if not 0 <= count <= max_count:
        raise ValueError(f"{what} count must be in 0..{max_count}, got {count}")
    if not 0 < seconds <= max_seconds:
        raise ValueError(f"{what} seconds must be in (0, {max_seconds:g}], got {seconds}")
    if not 0 < rate <= max_rate:
        raise ValueError(f"{what} rate must be in (0, {max_rate:g}] per second, got {rate}")


def send_paced(dest: tuple[str, int], make: Callable[[], tuple[str, bytes]], *, count: int,
               seconds: float, rate: float,
               progress: Callable[[int, float], None] | None = None,
               progress_every_s: float = 5.0) -> Paced:
    """Send ``make()``'s datagrams to ``dest``: at most ``count``, for at most ``seconds``,
    at most ``rate`` per second (in batches of about a millisecond's worth); ``make``
    returns (kind, datagram); ``progress(sent, elapsed_s)`` every ``progress_every_s``."""
    kinds: Counter[str] = Counter()
    sent = errors = 0
    stopped_by = "count"
    t0 = time.monotonic()
    deadline, next_log = t0 + seconds, t0 + progress_every_s
    batch = max(1, min(256, int(rate / 1000)))  # about one batch per millisecond
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        while sent + errors < count:
            now = time.monotonic()
            if now >= deadline:
                stopped_by = "seconds"
                break
            if progress is not None and now >= next_log:
                progress(sent, now - t0)
                next_log += progress_every_s
            allowed = min(count - sent - errors, int((now - t0) * rate) + 1 - sent - errors)
            if allowed <= 0:
                time.sleep(min(batch / rate, max(0.0, deadline - now)))
                continue
            for _ in range(min(batch, allowed)):
                kind, data = make()
                try:
                    s.sendto(data, dest)
                except OSError:  # ECONNREFUSED from an earlier ICMP, ENOBUFS…
                    errors += 1
                    continue
                sent += 1
                kinds[kind] += 1
    return Paced(sent, errors, round(time.monotonic() - t0, 4), stopped_by,
                 dict(sorted(kinds.items())))


def flood(port: int, *, count: int, seconds: float, rate: float = 10_000.0, seed: int = 0,
          kinds: tuple[str, ...] = DEFAULT_KINDS, key: bytes | None = None,
          host: str = "127.0.0.1") -> FloodResult:
    """Send up to ``count`` hostile datagrams to ``host:port`` within ``seconds`` at most
    ``rate`` per second; returns what was sent. Loopback only; bounded in count AND time.
    """
    check_bounds("flood", host=host, port=port, count=count, seconds=seconds, rate=rate)
    gen = Mutator(seed, kinds=kinds, key=key)
    done = send_paced((host, port), gen.next, count=count, seconds=seconds, rate=rate)
    return FloodResult(port, done.sent, done.send_errors, done.elapsed_s, done.stopped_by,
                       done.by_kind)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m lab.netlab.flood",
        description="Send random and mutated datagrams to a 127.0.0.1 UDP port; bounded in "
                    "count and time. Prints the result as JSON.")
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--count", type=int, required=True, help="at most this many datagrams")
    ap.add_argument("--seconds", type=float, required=True, help="and at most this long")
    ap.add_argument("--rate", type=float, default=10_000.0, help="datagrams per second (max)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--kinds", default=",".join(DEFAULT_KINDS),
                    help=f"comma-separated among {','.join(KINDS)}")
    ap.add_argument("--key-env", metavar="VAR",
                    help="tag structural mutations with the key in this environment variable")
    args = ap.parse_args(argv)
    key = None
    if args.key_env:
        import os

        if args.key_env not in os.environ:
            print(f"flood: environment variable {args.key_env} is not set", file=sys.stderr)
            return 2
        key = os.environ[args.key_env].encode()
    try:
        res = flood(args.port, count=args.count, seconds=args.seconds, rate=args.rate,
                    seed=args.seed, kinds=tuple(k for k in args.kinds.split(",") if k),
                    key=key)
    except ValueError as exc:
        print(f"flood: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(res.to_dict()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
