"""Zenoh transport: the same datagrams as UDP, carried by Eclipse Zenoh pub/sub (design §6, §10).

Each side publishes on one key expression and subscribes to the other's, e.g. the master
publishes ``quadtele/<vehicle>/ref`` and subscribes ``quadtele/<vehicle>/state``; the
vehicle id in the key lets several vehicles share one Zenoh network.

The session talks only to the endpoints it is given:

* *peer* mode (default): one side listens on ``tcp/ADDR:PORT`` (its own address, 127.0.0.1
  by default), the other connects to it; or
* *client* mode: both sides connect out to a router (``python -m common.link.router``),
  for sites where neither can accept a connection;
* multicast scouting off (it would join 224.0.0.224 on every interface) unless asked for,
  gossip scouting off (it would forward peers' locators), scouting delay 0;
* ``listen/endpoints`` is exactly what is given (Zenoh's default listener would be on every
  interface); ``connect/endpoints`` retried every 0.1-1 s, so the processes can start in
  any order;
* the admin space stays disabled and received messages are capped at 64 KiB.

Addresses beyond loopback need ``remote_ok=True`` (an HMAC key on the link,
:mod:`common.link.addresses`): Zenoh itself authenticates nothing here, the link's
HMAC does, end to end, through any router.

The subscriber callback runs on a Zenoh thread: it only appends the payload bytes to a
bounded deque (oldest dropped and counted when full); :meth:`ZenohTransport.poll` drains
it from the control loop. The publisher drops rather than blocks under congestion and
sends express (unbatched) at real-time priority: the newest reference matters, a late
one does not. Scans go by :meth:`ZenohTransport.send_bulk`, a second publisher on the
same key at the lowest data priority, batched: behind every reference and state.
"""

from __future__ import annotations

import json
import logging
import threading
from collections import deque
from typing import Any

from common.link.addresses import check_address
from common.link.protocol import MAX_DATAGRAM_BYTES
from common.link.transport import MAX_POLL, ClosedOnExit

log = logging.getLogger(__name__)

_RX_MAX_MESSAGE_BYTES = 65536


ZENOH_MODES = ("peer", "client")


def zenoh_config_json(*, listen: list[str], connect: list[str], mode: str = "peer",
                      multicast_scouting: bool = False) -> dict[str, str]:
    """The ``insert_json5`` (key → JSON5 value) pairs of a session that talks to exactly
    the endpoints given (``mode``: "peer", "client" or "router")."""
    return {
        "mode": json.dumps(mode),
        "scouting/multicast/enabled": json.dumps(bool(multicast_scouting)),
        "scouting/gossip/enabled": "false",
        "scouting/delay": "0",
        "listen/endpoints": json.dumps(listen),
        "connect/endpoints": json.dumps(connect),
        "connect/retry": "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}",
        "adminspace/enabled": "false",
        "transport/link/rx/max_message_size": str(_RX_MAX_MESSAGE_BYTES),
    }


def tcp_endpoint(host: str, port: int, *, remote_ok: bool = False, bind: bool = False) -> str:
    """``tcp/HOST:PORT`` after checking the address (:func:`check_address`) and the port."""
    check_address(host, authenticated=remote_ok, bind=bind)
    if not 0 < port <= 65535:
        raise ValueError(f"Zenoh TCP port must be in 1..65535, got {port}")
    return f"tcp/{host}:{port}"


def parse_endpoint(endpoint: str, *, remote_ok: bool = False, bind: bool = False) -> str:
    """Check a ``tcp/ADDR:PORT`` endpoint (IPv4 literal) and return it unchanged."""
    proto, sep, rest = endpoint.partition("/")
    host, colon, port = rest.rpartition(":")
    if proto != "tcp" or not sep or not colon or not port.isdigit():
        raise ValueError(f"Zenoh endpoint {endpoint!r} must look like tcp/ADDR:PORT, "
                         "e.g. tcp/10.0.0.3:47011")
    return tcp_endpoint(host, int(port), remote_ok=remote_ok, bind=bind)


def open_session(*, listen: list[str], connect: list[str], mode: str = "peer",
                 multicast_scouting: bool = False) -> Any:
    """A Zenoh session on exactly these (already checked) endpoints; OSError if it fails.

    Several :class:`ZenohTransport` objects may share one (``session=``): the fleet
    master talks to every vehicle through one session.
    """
    import zenoh

    conf = zenoh.Config()
    for k, v in zenoh_config_json(listen=listen, connect=connect, mode=mode,
                                  multicast_scouting=multicast_scouting).items():
        conf.insert_json5(k, v)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        where = ", ".join(listen or connect) or "scouting"
        raise OSError(f"cannot open Zenoh session on {where}: {exc} (port in use, or not "
                      "an address of this machine? change [link] zenoh_port / bind_host)") \
            from None


class ZenohTransport(ClosedOnExit):
    """Zenoh session publishing ``pub_key`` and subscribed to ``sub_key``.

    Endpoints, either as ports on ``host`` (exactly one of ``listen_port`` /
    ``connect_port``: the listening side opens tcp/host:listen_port, the other connects
    to it) or as explicit lists ``listen`` / ``connect`` of ``tcp/ADDR:PORT``. ``mode``
    "client" connects to a router and never listens. Or ``session``: an open session
    (:func:`open_session`) shared with other transports, which :meth:`close` leaves open;
    ``ready``: an event shared with them, set whenever any of them receives.
    """

    def __init__(self, pub_key: str, sub_key: str, *, listen_port: int | None = None,
                 connect_port: int | None = None, host: str = "127.0.0.1",
                 listen: list[str] | None = None, connect: list[str] | None = None,
                 mode: str = "peer", multicast_scouting: bool = False,
                 remote_ok: bool = False, queue_len: int = 256,
                 max_datagram_bytes: int = MAX_DATAGRAM_BYTES, session: Any = None,
                 ready: threading.Event | None = None) -> None:
        if mode not in ZENOH_MODES:
            raise ValueError(f"Zenoh mode must be one of {', '.join(ZENOH_MODES)}, got {mode!r}")
        if session is not None:
            listen, connect = list(listen or []), list(connect or [])
        elif listen is None and connect is None:
            if (listen_port is None) == (connect_port is None):
                raise ValueError("ZenohTransport needs exactly one of listen_port or "
                                 "connect_port (or explicit listen/connect endpoints)")
            listen = [] if listen_port is None else [
                tcp_endpoint(host, listen_port, remote_ok=remote_ok, bind=True)]
            connect = [] if connect_port is None else [
                tcp_endpoint(host, connect_port, remote_ok=remote_ok)]
        else:
            listen = [parse_endpoint(e, remote_ok=remote_ok, bind=True) for e in listen or []]
            connect = [parse_endpoint(e, remote_ok=remote_ok) for e in connect or []]
        if session is None and mode == "client" and (listen or not connect):
            raise ValueError("a Zenoh client connects to a router and listens nowhere: "
                             "give connect endpoints only")
        if session is None and not (listen or connect or multicast_scouting):
            raise ValueError("a Zenoh peer with no listen or connect endpoint and scouting "
                             "off would never meet its peer")
        if queue_len < 1:
            raise ValueError(f"queue_len must be >= 1, got {queue_len}")
        import zenoh  # imported here so UDP-only use does not need it

        self.pub_key = pub_key
        self.sub_key = sub_key
        self.mode = mode
        self.listen_endpoints = tuple(listen)
        self.connect_endpoints = tuple(connect)
        self.endpoint = (listen or connect or ["scouting"])[0]
        self.port: int = int(self.endpoint.rpartition(":")[2]) if listen or connect else 0
        self.listening = bool(listen)
        self._max = max_datagram_bytes
        self._queue: deque[bytes] = deque(maxlen=queue_len)
        self._ready = ready if ready is not None else threading.Event()
        self._counts = {"queue_drops": 0, "oversized": 0, "send_failed": 0}
        self._closed = False
        self._owns_session = session is None
        self._session: Any = session if session is not None else open_session(
            listen=listen, connect=connect, mode=mode, multicast_scouting=multicast_scouting)
        self._pub = self._session.declare_publisher(
            pub_key, congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.REAL_TIME, express=True)
        # the bulk (scans): the same key at Zenoh's lowest data priority, batched, so
        # that references and states go first wherever a link or router queues
        self._bulk_pub = self._session.declare_publisher(
            pub_key, congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.DATA_LOW, express=False)
        self._sub = self._session.declare_subscriber(sub_key, self._on_sample)
        log.debug("Zenoh %s: listen %s, connect %s; pub %s, sub %s", mode, list(listen),
                  list(connect), pub_key, sub_key)

    def _on_sample(self, sample: Any) -> None:  # Zenoh thread
        payload = sample.payload
        if len(payload) > self._max:
            self._counts["oversized"] += 1
            data = payload.to_bytes()[: self._max + 1]  # still reaches decode: too_large
        else:
            data = payload.to_bytes()
        if len(self._queue) == self._queue.maxlen:
            self._counts["queue_drops"] += 1
        self._queue.append(data)
        self._ready.set()

    def send(self, data: bytes) -> bool:
        return self._put(self._pub, data, "send")

    def send_bulk(self, data: bytes) -> bool:
        """:meth:`send` at the bulk priority (``DATA_LOW``, batched): the scans."""
        return self._put(self._bulk_pub, data, "send_bulk")

    def _put(self, pub: Any, data: bytes, what: str) -> bool:
        if self._closed:
            raise RuntimeError(f"ZenohTransport.{what} after close()")
        try:
            pub.put(data)
        except Exception as exc:  # zenoh.ZError; never let the link kill the loop
            self._counts["send_failed"] += 1
            log.debug("Zenoh put on %s failed: %s", self.pub_key, exc)
            return False
        return True

    @property
    def pending(self) -> int:
        """Datagrams received and not yet polled."""
        return len(self._queue)

    def poll(self, max_items: int = MAX_POLL) -> list[bytes]:
        out: list[bytes] = []
        self._ready.clear()
        q = self._queue
        while q and len(out) < max_items:
            out.append(q.popleft())
        if q:
            self._ready.set()
        return out

    def wait(self, timeout_s: float) -> bool:
        if self._queue:
            return True
        self._ready.wait(max(0.0, timeout_s))
        return bool(self._queue)

    def counters(self) -> dict[str, int]:
        return dict(self._counts)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for obj in (self._sub, self._pub, self._bulk_pub):
            try:
                obj.undeclare()
            except Exception as exc:  # already gone with the session
                log.debug("Zenoh undeclare failed: %s", exc)
        if self._owns_session:
            self._session.close()

    def __repr__(self) -> str:
        how = "listen" if self.listening else "connect"
        return (f"ZenohTransport({self.mode} {how} {self.endpoint}, pub {self.pub_key}, "
                f"sub {self.sub_key})")
