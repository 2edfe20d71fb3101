"""The ``[link]`` config section and the factory that turns it into a transport.

Usage (master or slave)::

    from common.config import ConfigFile
    from common.link import LinkConfig, LinkEndpoint

    cfg = LinkConfig.from_section(ConfigFile.load(path).section("link"))
    with LinkEndpoint.from_config(cfg, role="slave") as link:
        ...

The HMAC key never lives in the repository: ``hmac_key_env`` names an environment
variable holding it, or ``hmac_key_file`` a file holding it (raw bytes; one trailing
newline is stripped). Either way it must be at least 16 bytes; authentication is on
whenever a key is configured, and a configured key that cannot be read is an error
(fail closed), not a silent fall-back to no authentication.
"""

from __future__ import annotations

import logging
import os
import re
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from common.config import ConfigError, Section
from common.link.clock import CLOCK_MODES, ClockMode
from common.link.codec import MIN_KEY_BYTES
from common.link.playout import PlayoutConfig
from common.link.protocol import MAX_DATAGRAM_BYTES
from common.link.transport import (
    DEFAULT_RCVBUF_BYTES,
    Transport,
    UdpTransport,
    require_loopback,
)

log = logging.getLogger(__name__)

Role = Literal["master", "slave"]
ROLES: tuple[Role, ...] = ("master", "slave")
_KEY_PART = re.compile(r"[A-Za-z0-9_\-]{1,32}")
_MAX_RCVBUF_BYTES = 256 << 20  # a typo guard; the kernel caps far lower anyway


@dataclass(frozen=True)
class LinkConfig:
    """Everything the link needs; build with :meth:`from_section`."""

    transport: Literal["udp", "zenoh"] = "udp"
    host: str = "127.0.0.1"
    master_port: int = 47001      # UDP port the master receives on
    slave_port: int = 47002       # UDP port the slave receives on
    rate_hz: float = 100.0        # send rate of each side
    max_datagram_bytes: int = MAX_DATAGRAM_BYTES
    rcvbuf_bytes: int = DEFAULT_RCVBUF_BYTES  # UDP SO_RCVBUF asked for (0: kernel default)
    zenoh_port: int = 47010       # TCP port of the Zenoh link
    zenoh_listener: Role = "slave"  # which side listens; the other connects
    zenoh_prefix: str = "quadtele"
    vehicle: str = "drone1"       # key expressions: <prefix>/<vehicle>/ref and /state
    zenoh_queue_len: int = 256
    rtt_window: int = 256         # samples in the rolling RTT / delay percentiles
    reject_log_interval_s: float = 5.0
    hmac_key_env: str = ""
    hmac_key_file: str = ""
    key: bytes | None = field(default=None, repr=False)  # resolved secret, never printed
    clock: ClockMode = "estimate"  # "estimate" | "shared" | "synced" (common.link.clock)
    clock_window_s: float = 30.0   # line fit of the clock offset over this window
    clock_bin_s: float = 1.0       # one minimum-RTT sample per bin
    playout: PlayoutConfig = field(default_factory=PlayoutConfig)
    # test only: an artificial clock (offset + skew) on the side(s) named by the role
    test_clock_offset_s: float = 0.0
    test_clock_skew_ppm: float = 0.0
    test_clock_role: Literal["both", "master", "slave"] = "both"

    @property
    def authenticated(self) -> bool:
        return self.key is not None

    @property
    def ref_key(self) -> str:
        return f"{self.zenoh_prefix}/{self.vehicle}/ref"

    @property
    def state_key(self) -> str:
        return f"{self.zenoh_prefix}/{self.vehicle}/state"

    @classmethod
    def from_section(cls, sec: Section, *, environ: dict[str, str] | None = None) -> LinkConfig:
        """Read and check ``[link]``; resolves the HMAC key (``environ`` defaults to os)."""
        transport = sec.str("transport", "udp", choices=["udp", "zenoh"])
        host = sec.str("host", "127.0.0.1")
        try:
            require_loopback(host)
        except ValueError as exc:
            raise sec.fail("host", f"must be a loopback address such as 127.0.0.1 ({exc})") \
                from None
        master_port = sec.int("master_port", 47001, ge=1, le=65535)
        slave_port = sec.int("slave_port", 47002, ge=1, le=65535)
        if master_port == slave_port:
            raise sec.fail("slave_port", f"must differ from master_port ({master_port})")
        prefix = sec.str("zenoh_prefix", "quadtele")
        vehicle = sec.str("vehicle", "drone1")
        for k, v in (("zenoh_prefix", prefix), ("vehicle", vehicle)):
            if not _KEY_PART.fullmatch(v):
                raise sec.fail(k, f"must be 1-32 letters, digits, _ or -, got {v!r}")
        key_env = sec.str("hmac_key_env", "")
        key_file = sec.str("hmac_key_file", "")
        if key_env and key_file:
            raise sec.fail("hmac_key_file", "cannot be set together with hmac_key_env; "
                                            "choose one source for the key")
        key = _load_key(sec, key_env, key_file, os.environ if environ is None else environ)
        bin_s = sec.float("clock_bin_s", 1.0, gt=0, le=60)
        window = sec.float("clock_window_s", 30.0, gt=0, le=3600)
        if window < 2 * bin_s:
            raise sec.fail("clock_window_s", f"must be at least twice clock_bin_s "
                                             f"({bin_s:g} s), got {window:g} s")
        return cls(
            transport=transport,  # type: ignore[arg-type]
            host=host,
            master_port=master_port,
            slave_port=slave_port,
            rate_hz=sec.float("rate_hz", 100.0, gt=0, le=1000),
            max_datagram_bytes=sec.int("max_datagram_bytes", MAX_DATAGRAM_BYTES, ge=512,
                                       le=MAX_DATAGRAM_BYTES),
            rcvbuf_bytes=sec.int("rcvbuf_bytes", DEFAULT_RCVBUF_BYTES, ge=0,
                                 le=_MAX_RCVBUF_BYTES),
            zenoh_port=sec.int("zenoh_port", 47010, ge=1, le=65535),
            zenoh_listener=sec.str("zenoh_listener", "slave", choices=list(ROLES)),  # type: ignore[arg-type]
            zenoh_prefix=prefix,
            vehicle=vehicle,
            zenoh_queue_len=sec.int("zenoh_queue_len", 256, ge=1, le=65536),
            rtt_window=sec.int("rtt_window", 256, ge=8, le=100_000),
            reject_log_interval_s=sec.float("reject_log_interval_s", 5.0, ge=0),
            hmac_key_env=key_env,
            hmac_key_file=key_file,
            key=key,
            clock=sec.str("clock", "estimate", choices=list(CLOCK_MODES)),  # type: ignore[arg-type]
            clock_window_s=window,
            clock_bin_s=bin_s,
            playout=PlayoutConfig.from_section(sec),
            test_clock_offset_s=sec.float("test_clock_offset_s", 0.0, ge=-1e6, le=1e6),
            test_clock_skew_ppm=sec.float("test_clock_skew_ppm", 0.0, ge=-1e4, le=1e4),
            test_clock_role=sec.str("test_clock_role", "both",  # type: ignore[arg-type]
                                    choices=["both", "master", "slave"]),
        )


def _load_key(sec: Section, env: str, file: str, environ: dict[str, str]) -> bytes | None:
    if env:
        if env not in environ:
            raise sec.fail("hmac_key_env", f"names environment variable {env}, which is not set;"
                                           f" export it (>= {MIN_KEY_BYTES} bytes) or remove "
                                           "the key")
        key = environ[env].encode()
        where = "hmac_key_env"
    elif file:
        p = Path(file).expanduser()
        try:
            key = p.read_bytes()
        except OSError as exc:
            raise sec.fail("hmac_key_file", f"names {p}, which cannot be read: "
                                            f"{exc.strerror}") from None
        if key.endswith(b"\n"):
            key = key[:-1]
        mode = p.stat().st_mode
        if mode & (stat.S_IRWXG | stat.S_IRWXO):
            log.warning("HMAC key file %s is readable by group/others; chmod 600 it", p)
        where = "hmac_key_file"
    else:
        return None
    if len(key) < MIN_KEY_BYTES:
        raise sec.fail(where, f"gives a key of {len(key)} bytes; use at least {MIN_KEY_BYTES} "
                              "(e.g. python -c 'import secrets; print(secrets.token_hex(32))')")
    return key


def make_transport(cfg: LinkConfig, role: Role, *, peer_port: int | None = None) -> Transport:
    """The transport of ``role`` ("master" or "slave") described by ``cfg``.

    ``peer_port`` (UDP only) overrides where datagrams go, e.g. the port of an
    impairment relay in front of the peer.
    """
    if role not in ROLES:
        raise ValueError(f"role must be 'master' or 'slave', got {role!r}")
    if cfg.transport == "udp":
        local, peer = ((cfg.master_port, cfg.slave_port) if role == "master"
                       else (cfg.slave_port, cfg.master_port))
        return UdpTransport(local, peer if peer_port is None else peer_port, cfg.host,
                            max_datagram_bytes=cfg.max_datagram_bytes,
                            rcvbuf_bytes=cfg.rcvbuf_bytes)
    if cfg.transport == "zenoh":
        if peer_port is not None:
            raise ValueError("peer_port applies to the UDP transport only")
        from common.link.zenoh_transport import ZenohTransport

        pub, sub = ((cfg.ref_key, cfg.state_key) if role == "master"
                    else (cfg.state_key, cfg.ref_key))
        listens = cfg.zenoh_listener == role
        return ZenohTransport(
            pub, sub, host=cfg.host,
            listen_port=cfg.zenoh_port if listens else None,
            connect_port=None if listens else cfg.zenoh_port,
            queue_len=cfg.zenoh_queue_len, max_datagram_bytes=cfg.max_datagram_bytes,
        )
    raise ConfigError(f"unknown link transport {cfg.transport!r}")
