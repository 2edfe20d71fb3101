"""The ``[link]`` config section and the factory that turns it into a transport.

Usage (master or slave)::

    from common.config import ConfigFile
    from common.link import LinkConfig, LinkEndpoint

    cfg = LinkConfig.from_section(ConfigFile.load(path).section("link"))
    with LinkEndpoint.from_config(cfg, role="slave") as link:
        ...

Addresses (design §10): ``master_host`` is where the master is reached, ``slave_host``
where the slave is; each side binds its own by default (``bind_host`` overrides, e.g.
with the address of a NAT'd interface, or ``0.0.0.0`` written out to bind every
interface) and sends to the other's. All are IPv4 literals, 127.0.0.1 by default, and
**any address beyond loopback needs the HMAC key** (:mod:`common.link.addresses`):
starting without one is a :class:`ConfigError` naming ``link.hmac_key_env`` /
``link.hmac_key_file``. Zenoh in peer mode listens on the listener's own address; in
client mode both sides connect to the router at ``router_host:router_port``.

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
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from common.config import ConfigError, Section, nested, param, read_fields
from common.link.addresses import KEY_REQUIRED, check_address, is_loopback, parse_ipv4
from common.link.clock import ClockMode
from common.link.codec import MIN_KEY_BYTES
from common.link.playout import PlayoutConfig
from common.link.protocol import MAX_DATAGRAM_BYTES
from common.link.timeline import TimelineConfig
from common.link.transport import (
    DEFAULT_RCVBUF_BYTES,
    Transport,
    UdpTransport,
)

log = logging.getLogger(__name__)

Role = Literal["master", "slave"]
ROLES: tuple[Role, ...] = ("master", "slave")
_KEY_PART = re.compile(r"[A-Za-z0-9_\-]{1,32}")
_MAX_RCVBUF_BYTES = 256 << 20  # a typo guard; the kernel caps far lower anyway
_HOSTS = ("master_host", "slave_host", "bind_host", "router_host")


@dataclass(frozen=True)
class LinkConfig:
    """Everything the link needs; build with :meth:`from_section`."""

    transport: Literal["udp", "zenoh"] = param("udp")
    # IPv4 literals (read by _host); "" bind_host = this side's own host
    master_host: str = param("127.0.0.1", doc="the master's address (the slave sends here)")
    slave_host: str = param("127.0.0.1", doc="the slave's address (the master sends here)")
    bind_host: str = param("", doc='"0.0.0.0" only if written')
    master_port: int = param(47001, ge=1, le=65535, doc="UDP port the master receives on")
    slave_port: int = param(47002, ge=1, le=65535, doc="UDP port the slave receives on")
    rate_hz: float = param(100.0, gt=0, le=1000, doc="send rate of each side")
    max_datagram_bytes: int = param(MAX_DATAGRAM_BYTES, ge=512, le=MAX_DATAGRAM_BYTES)
    rcvbuf_bytes: int = param(DEFAULT_RCVBUF_BYTES, ge=0, le=_MAX_RCVBUF_BYTES,
                              doc="UDP SO_RCVBUF asked for (0: kernel default)")
    zenoh_port: int = param(47010, ge=1, le=65535, doc="TCP port of the Zenoh link")
    zenoh_listener: Role = param("slave", doc="which side listens; the other connects")
    zenoh_mode: Literal["peer", "client"] = param("peer", doc="client: through a router")
    router_host: str = param("127.0.0.1", doc="the Zenoh router (client mode)")
    router_port: int = param(47011, ge=1, le=65535)
    zenoh_multicast_scouting: bool = param(False, doc="off unless configured")
    zenoh_prefix: str = param("quadtele")
    vehicle: str = param("drone1", doc="key expressions: <prefix>/<vehicle>/ref and /state")
    zenoh_queue_len: int = param(256, ge=1, le=65536)
    rtt_window: int = param(256, ge=8, le=100_000,
                            doc="samples in the rolling RTT / delay percentiles")
    reject_log_interval_s: float = param(5.0, ge=0)
    hmac_key_env: str = param("")
    hmac_key_file: str = param("")
    key: bytes | None = field(default=None, repr=False,  # resolved secret, never printed
                              metadata={"config": False})
    clock: ClockMode = param("estimate", doc="common.link.clock")
    clock_window_s: float = param(30.0, gt=0, le=3600,
                                  doc="line fit of the clock offset over this window")
    clock_bin_s: float = param(1.0, gt=0, le=60, doc="one minimum-RTT sample per bin")
    playout: PlayoutConfig = nested(PlayoutConfig)
    timeline: TimelineConfig = nested(TimelineConfig)
    # test only (not in configs/default.toml): an artificial clock (offset + skew) on the
    # side(s) named by the role, to test the offset estimator with real processes
    test_clock_offset_s: float = param(0.0, ge=-1e6, le=1e6, test_only=True)
    test_clock_skew_ppm: float = param(0.0, ge=-1e4, le=1e4, test_only=True)
    test_clock_role: Literal["both", "master", "slave"] = param("both", test_only=True)

    @property
    def authenticated(self) -> bool:
        return self.key is not None

    def own_host(self, role: Role) -> str:
        """The address ``role`` is reached at (``master_host`` or ``slave_host``)."""
        return self.master_host if role == "master" else self.slave_host

    def peer_host(self, role: Role) -> str:
        """The address of the other side of ``role``."""
        return self.slave_host if role == "master" else self.master_host

    def bind_for(self, role: Role) -> str:
        """The local address ``role`` binds: ``bind_host`` if set, else its own host."""
        return self.bind_host or self.own_host(role)

    def addresses(self) -> dict[str, str]:
        """Every address this config may use, by key (``bind_host`` only if set)."""
        out = {"master_host": self.master_host, "slave_host": self.slave_host,
               "router_host": self.router_host}
        if self.bind_host:
            out["bind_host"] = self.bind_host
        return out

    @property
    def loopback_only(self) -> bool:
        """True when every address is loopback (no key needed)."""
        return all(is_loopback(a) for a in self.addresses().values())

    def require_key_beyond_loopback(self) -> None:
        """ValueError (naming the key options) if an address is beyond loopback and no
        key is configured."""
        if self.key is not None:
            return
        for k, a in self.addresses().items():
            if not is_loopback(a):
                raise ValueError(f"link.{k} is {a}: {KEY_REQUIRED}")

    @property
    def ref_key(self) -> str:
        return f"{self.zenoh_prefix}/{self.vehicle}/ref"

    @property
    def state_key(self) -> str:
        return f"{self.zenoh_prefix}/{self.vehicle}/state"

    @classmethod
    def from_section(cls, sec: Section, *,
                     environ: Mapping[str, str] | None = None) -> LinkConfig:
        """Read and check ``[link]``; resolves the HMAC key (``environ`` defaults to os)."""
        if sec.has("host"):
            raise sec.fail("host", "was replaced by master_host, slave_host and bind_host "
                                   "(all 127.0.0.1 by default); rename it")
        d = cls()
        hosts: dict[str, Any] = {k: _host(sec, k, getattr(d, k)) for k in _HOSTS}
        v = read_fields(cls, sec, only=[f for f in cls.__dataclass_fields__ if f not in _HOSTS])
        if v["master_port"] == v["slave_port"]:
            raise sec.fail("slave_port", f"must differ from master_port ({v['master_port']})")
        for k in ("zenoh_prefix", "vehicle"):
            if not _KEY_PART.fullmatch(v[k]):
                raise sec.fail(k, f"must be 1-32 letters, digits, _ or -, got {v[k]!r}")
        key_env, key_file = v["hmac_key_env"], v["hmac_key_file"]
        if key_env and key_file:
            raise sec.fail("hmac_key_file", "cannot be set together with hmac_key_env; "
                                            "choose one source for the key")
        key = _load_key(sec, key_env, key_file, os.environ if environ is None else environ)
        if v["clock_window_s"] < 2 * v["clock_bin_s"]:
            raise sec.fail("clock_window_s", f"must be at least twice clock_bin_s "
                                             f"({v['clock_bin_s']:g} s), got "
                                             f"{v['clock_window_s']:g} s")
        for k, a in hosts.items():
            try:
                check_address(a or "127.0.0.1", authenticated=key is not None,
                              bind=k == "bind_host")
            except ValueError as exc:
                raise sec.fail(k, f"is {a}: " + str(exc).removeprefix(f"{a} is beyond "
                                                                        "loopback: ")) from None
        return cls(**hosts, **v, key=key)


def _host(sec: Section, key: str, default: str) -> str:
    """An IPv4 literal (or "" for ``bind_host``: this side's own host)."""
    value = sec.str(key, default)
    if value == "" and key == "bind_host":
        return value
    try:
        parse_ipv4(value)
    except ValueError as exc:
        raise sec.fail(key, f"must be an IPv4 address: {exc}") from None
    return value


def _load_key(sec: Section, env: str, file: str, environ: Mapping[str, str]) -> bytes | None:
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
    cfg.require_key_beyond_loopback()  # also for configs built without from_section
    remote_ok = cfg.key is not None
    if cfg.transport == "udp":
        local, peer = ((cfg.master_port, cfg.slave_port) if role == "master"
                       else (cfg.slave_port, cfg.master_port))
        return UdpTransport(local, peer if peer_port is None else peer_port,
                            cfg.bind_for(role), peer_host=cfg.peer_host(role),
                            remote_ok=remote_ok, max_datagram_bytes=cfg.max_datagram_bytes,
                            rcvbuf_bytes=cfg.rcvbuf_bytes)
    if cfg.transport == "zenoh":
        if peer_port is not None:
            raise ValueError("peer_port applies to the UDP transport only")
        from common.link.zenoh_transport import ZenohTransport, tcp_endpoint

        pub, sub = ((cfg.ref_key, cfg.state_key) if role == "master"
                    else (cfg.state_key, cfg.ref_key))
        if cfg.zenoh_mode == "client":
            listen: list[str] = []
            connect = [tcp_endpoint(cfg.router_host, cfg.router_port, remote_ok=remote_ok)]
        elif cfg.zenoh_listener == role:
            listen = [tcp_endpoint(cfg.bind_for(role), cfg.zenoh_port, remote_ok=remote_ok,
                                   bind=True)]
            connect = []
        else:
            listen = []
            connect = [tcp_endpoint(cfg.own_host(cfg.zenoh_listener), cfg.zenoh_port,
                                    remote_ok=remote_ok)]
        return ZenohTransport(
            pub, sub, listen=listen, connect=connect, mode=cfg.zenoh_mode,
            multicast_scouting=cfg.zenoh_multicast_scouting, remote_ok=remote_ok,
            queue_len=cfg.zenoh_queue_len, max_datagram_bytes=cfg.max_datagram_bytes,
        )
    raise ConfigError(f"unknown link transport {cfg.transport!r}")
