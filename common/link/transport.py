"""Transports: move opaque datagrams between master and slave (design §6).

One small interface, :class:`Transport`, shaped for a fixed-rate control loop: ``send``
never blocks, ``poll`` drains every datagram already waiting and returns at once, and
``wait`` lets a loop with nothing else to do sleep until data arrives.

* :class:`UdpTransport` (default): one UDP socket bound to host:local_port that sends
  to peer_host:peer_port. The master receives on ``master_port`` and sends to
  ``slave_port``; the slave the other way round.
* :class:`common.link.zenoh_transport.ZenohTransport`: Eclipse Zenoh pub/sub, a peer
  with explicit endpoints or a client of a router, scouting off.

Addresses are IPv4 literals, 127.0.0.1 by default. An address beyond loopback is
refused with a :class:`ValueError` unless the caller says the link is authenticated
(``remote_ok=True``, which :func:`common.link.config.make_transport` passes only when an
HMAC key is configured; see :mod:`common.link.addresses`).

The UDP socket asks for a receive buffer of :data:`DEFAULT_RCVBUF_BYTES` (1 MiB) instead
of the kernel default (``net.core.rmem_default``, 212,992 bytes on most Linux systems,
i.e. only about 170 small datagrams, since each costs its payload plus ~1 kB of kernel
bookkeeping): a receiver descheduled for a few tens of milliseconds during a flood would
otherwise see the kernel drop datagrams before the application could count them. Linux
grants twice the request (the bookkeeping share), capped by ``net.core.rmem_max``; what
was granted is read back (:attr:`UdpTransport.rcvbuf_bytes`) and logged at debug level,
and a capped request is never an error.

**Receive times from the kernel.** The socket asks for ``SO_TIMESTAMPNS``: the kernel
stamps each datagram as it lands in the socket buffer, and :meth:`UdpTransport.poll_stamped`
hands that time on with the datagram (in ``time.monotonic_ns``'s clock). A receiver whose
loop was descheduled for a few milliseconds, or one that polls once per control step,
then measures the network's one-way delay and not its own lateness, and its echo says how
long the datagram really waited (design §8). Where the option is refused the stamp is
``None`` and the receiver uses its own time, as :meth:`Transport.poll` does.
"""

from __future__ import annotations

import errno
import ipaddress
import logging
import select
import socket
import struct
import sys
import time
from types import TracebackType
from typing import Protocol, Self, runtime_checkable

from common.link.addresses import check_address
from common.link.protocol import MAX_DATAGRAM_BYTES

log = logging.getLogger(__name__)

#: Most datagrams one ``poll`` returns (bounds the work of one control step).
MAX_POLL: int = 256

#: SO_RCVBUF asked for by :class:`UdpTransport` (``[link] rcvbuf_bytes``); 0 keeps the
#: kernel default.
DEFAULT_RCVBUF_BYTES: int = 1 << 20


def require_loopback(host: str) -> str:
    """Return ``host`` if it is an IPv4 loopback literal (127.x.y.z), else raise ValueError."""
    try:
        addr = ipaddress.ip_address(host)
    except ValueError:
        raise ValueError(
            f"link host {host!r} is not an IP address; use 127.0.0.1 (the link is loopback-only)"
        ) from None
    if addr.version != 4 or not addr.is_loopback:
        raise ValueError(
            f"link host {host} is not IPv4 loopback; the link binds and connects to "
            "127.0.0.1 only (use the impairment relay or Zenoh routing for other setups)"
        )
    return host


def _set_rcvbuf(sock: socket.socket, want: int, port: int) -> int:
    """Ask for a ``want``-byte receive buffer on ``sock``; return what the kernel granted.

    Never raises: a refused or capped request leaves the buffer the kernel chose.
    """
    before = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    if want == 0:
        return before
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, want)
    except OSError as exc:
        log.debug("UDP port %d: SO_RCVBUF %d refused (%s); keeping %d bytes",
                  port, want, exc, before)
        return before
    got = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    capped = " (capped by net.core.rmem_max)" if got < want else ""
    log.debug("UDP port %d: receive buffer %d bytes granted for %d asked%s (was %d)",
              port, got, want, capped, before)
    return got


#: ``SO_TIMESTAMPNS`` (= ``SCM_TIMESTAMPNS``) of Linux's generic socket options, which
#: Python's :mod:`socket` does not name; its control message is a ``struct timespec``.
_SO_TIMESTAMPNS: int = 35
_TIMESPEC = struct.Struct("@qq")
_ANCBUF: int = socket.CMSG_SPACE(_TIMESPEC.size)
#: a kernel stamp further than this before the poll is not believed (a clock step)
_MAX_STAMP_AGE_NS: int = 10 * 1_000_000_000


def _enable_rx_stamps(sock: socket.socket, port: int) -> bool:
    """Ask the kernel to stamp every received datagram; False where it will not."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
    except OSError as exc:
        log.debug("UDP port %d: SO_TIMESTAMPNS refused (%s); receive times are the "
                  "poll's", port, exc)
        return False
    return True


def kernel_stamp_to_monotonic_ns(ancdata: list[tuple[int, int, bytes]],
                                 realtime_minus_monotonic_ns: int, now_ns: int) -> int | None:
    """The receive time of one datagram from its ``SCM_TIMESTAMPNS`` control message,
    moved from ``CLOCK_REALTIME`` (the kernel's) to ``time.monotonic_ns``'s clock;
    None without one, or when it is after ``now_ns`` or more than 10 s before it (the
    wall clock was stepped between the stamp and the poll)."""
    for level, kind, data in ancdata:
        if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(data) >= _TIMESPEC.size:
            sec, nsec = _TIMESPEC.unpack_from(data)
            t = sec * 1_000_000_000 + nsec - realtime_minus_monotonic_ns
            return t if now_ns - _MAX_STAMP_AGE_NS <= t <= now_ns else None
    return None


@runtime_checkable
class Transport(Protocol):
    """What :class:`common.link.endpoint.LinkEndpoint` needs from a transport."""

    def send(self, data: bytes) -> bool:
        """Send one datagram; never blocks, never raises for a peer that is not up.

        True if the datagram was handed to the network, False if it was dropped here
        (full buffer, refused, no peer yet…; the reason is in :meth:`counters`).
        """

    # A transport with priorities may also have ``send_bulk(data) -> bool``: the same
    # as send, behind every other datagram (the scans; ZenohTransport has it).

    def poll(self, max_items: int = MAX_POLL) -> list[bytes]:
        """Every datagram received so far (up to ``max_items``), without blocking."""

    # A transport that knows when each datagram arrived may also have
    # ``poll_stamped(max_items) -> list[tuple[bytes, int | None]]``: the same datagrams,
    # each with its receive time in ``time.monotonic_ns``'s clock (None: unknown).
    # UdpTransport has it (kernel stamps); the endpoint uses it when its clock is that one.

    def wait(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` until a datagram is pending; True if one is."""

    def counters(self) -> dict[str, int]:
        """Transport-level counters (send failures, refused, queue drops…)."""

    def close(self) -> None:
        """Release sockets/sessions; idempotent."""

    def __enter__(self) -> Self: ...

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None, /) -> None: ...


class ClosedOnExit:
    """``with obj:`` closes ``obj`` when the block ends (the transports and the endpoint)."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class UdpTransport(ClosedOnExit):
    """Non-blocking UDP: bind ``host:local_port``, send to ``peer_host:peer_port``.

    ``peer_host`` defaults to ``host`` (both 127.0.0.1: one machine). Any address beyond
    loopback needs ``remote_ok=True`` (the link has an HMAC key); ``0.0.0.0`` may be
    bound only when written out as ``host``.

    Port 0 binds an ephemeral port (tests); read it back from :attr:`local_port`.
    ``peer_port`` may be 0 until :meth:`set_peer_port` is called (datagrams sent before
    are counted in ``no_peer`` and dropped).

    "Connection refused" (an ICMP port-unreachable because the peer is not up yet) and a
    full socket buffer are counted, not raised, and :meth:`send` returns False: the
    control loop goes on regardless.

    ``rcvbuf_bytes``: the SO_RCVBUF to ask for (0: keep the kernel default); the size the
    kernel granted is in :attr:`rcvbuf_bytes`.
    """

    def __init__(self, local_port: int, peer_port: int, host: str = "127.0.0.1", *,
                 peer_host: str | None = None, remote_ok: bool = False,
                 max_datagram_bytes: int = MAX_DATAGRAM_BYTES,
                 rcvbuf_bytes: int = DEFAULT_RCVBUF_BYTES) -> None:
        peer_host = peer_host or host
        check_address(host, authenticated=remote_ok, bind=True)
        check_address(peer_host, authenticated=remote_ok)
        for name, port in (("local_port", local_port), ("peer_port", peer_port)):
            if not 0 <= port <= 65535:
                raise ValueError(f"UDP {name} must be in 0..65535, got {port}")
        if rcvbuf_bytes < 0:
            raise ValueError(f"UDP rcvbuf_bytes must be >= 0, got {rcvbuf_bytes}")
        self._host = host
        self._peer = (peer_host, peer_port)
        self._bufsize = max_datagram_bytes + 1  # one more, so oversize shows as too_large
        self._counts = {"send_failed": 0, "refused": 0, "no_peer": 0, "recv_errors": 0}
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((host, local_port))
        except OSError as exc:
            sock.close()
            hint = {errno.EADDRINUSE: " (another master/slave running? change [link] ports)",
                    errno.EADDRNOTAVAIL: f" ({host} is not an address of this machine; "
                                         "set [link] bind_host to one of its own, see "
                                         "`ip -br addr`)"}.get(exc.errno or 0, "")
            raise OSError(exc.errno, f"cannot bind UDP {host}:{local_port}: "
                                     f"{exc.strerror}{hint}") from None
        sock.setblocking(False)
        self._sock: socket.socket | None = sock
        self.local_port: int = sock.getsockname()[1]
        #: Receive buffer the kernel granted (bytes, as SO_RCVBUF reads back).
        self.rcvbuf_bytes: int = _set_rcvbuf(sock, rcvbuf_bytes, self.local_port)
        #: True when the kernel stamps each received datagram (:meth:`poll_stamped`).
        self.rx_stamps: bool = _enable_rx_stamps(sock, self.local_port)

    @property
    def peer_port(self) -> int:
        return self._peer[1]

    @property
    def peer_host(self) -> str:
        return self._peer[0]

    def set_peer_port(self, port: int) -> None:
        """Send to ``peer_host:port`` from now on (e.g. to go through a relay)."""
        if not 0 < port <= 65535:
            raise ValueError(f"UDP peer port must be in 1..65535, got {port}")
        self._peer = (self._peer[0], port)

    def send(self, data: bytes) -> bool:
        if self._sock is None:
            raise RuntimeError("UdpTransport.send after close()")
        if self._peer[1] == 0:
            self._counts["no_peer"] += 1
            return False
        try:
            self._sock.sendto(data, self._peer)
        except ConnectionRefusedError:
            self._counts["refused"] += 1
            return False
        except OSError as exc:  # BlockingIOError on a full buffer, ENOBUFS, EMSGSIZE…
            self._counts["send_failed"] += 1
            log.debug("UDP send to %s:%d failed: %s", *self._peer, exc)
            return False
        return True

    def poll(self, max_items: int = MAX_POLL) -> list[bytes]:
        return [data for data, _ in self.poll_stamped(max_items)]

    def poll_stamped(self, max_items: int = MAX_POLL) -> list[tuple[bytes, int | None]]:
        """:meth:`poll` with each datagram's kernel receive time (monotonic ns, or None
        where the kernel gave none)."""
        if self._sock is None:
            return []
        out: list[tuple[bytes, int | None]] = []
        offset: int | None = None
        while len(out) < max_items:
            try:
                data, anc, _flags, _addr = self._sock.recvmsg(self._bufsize, _ANCBUF)
            except BlockingIOError:
                break
            except ConnectionRefusedError:  # ICMP error queued by an earlier send
                self._counts["refused"] += 1
                continue
            except OSError as exc:
                self._counts["recv_errors"] += 1
                log.debug("UDP receive on port %d failed: %s", self.local_port, exc)
                break
            stamp: int | None = None
            if anc:
                if offset is None:  # once per poll: the two clocks read back to back
                    offset = time.time_ns() - time.monotonic_ns()
                stamp = kernel_stamp_to_monotonic_ns(anc, offset, time.monotonic_ns())
            out.append((data, stamp))
        return out

    def wait(self, timeout_s: float) -> bool:
        if self._sock is None:
            return False
        ready, _, _ = select.select([self._sock], [], [], max(0.0, timeout_s))
        return bool(ready)

    def counters(self) -> dict[str, int]:
        return dict(self._counts)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __repr__(self) -> str:
        return f"UdpTransport({self._host}:{self.local_port} -> {self._peer[0]}:{self._peer[1]})"
