"""Zenoh transport: the same datagrams as UDP, carried by Eclipse Zenoh pub/sub (SPEC 6).

Each side publishes on one key expression and subscribes to the other's, e.g. the master
publishes ``quadtele/<vehicle>/ref`` and subscribes ``quadtele/<vehicle>/state``.

The session is a *peer* that talks only to the endpoints it is given:

* multicast scouting off (it would join 224.0.0.224 on every interface) and gossip
  scouting off (it would forward peers' locators), scouting delay 0;
* ``listen/endpoints`` is exactly ``tcp/127.0.0.1:PORT`` on the listening side and empty
  on the connecting side (Zenoh's default listener would be on every interface);
* ``connect/endpoints`` is ``tcp/127.0.0.1:PORT`` on the connecting side, retried every
  0.1–1 s, so the two processes can start in any order;
* the admin space stays disabled and received messages are capped at 64 KiB.

The subscriber callback runs on a Zenoh thread: it only appends the payload bytes to a
bounded deque (oldest dropped and counted when full); :meth:`ZenohTransport.poll` drains
it from the control loop. The publisher drops rather than blocks under congestion and
sends express (unbatched) at real-time priority: the newest reference matters, a late
one does not.
"""

from __future__ import annotations

import json
import logging
import threading
from collections import deque
from types import TracebackType
from typing import Any, Self

from common.link.protocol import MAX_DATAGRAM_BYTES
from common.link.transport import MAX_POLL, require_loopback

log = logging.getLogger(__name__)

_RX_MAX_MESSAGE_BYTES = 65536


def zenoh_config_json(*, listen: list[str], connect: list[str]) -> dict[str, str]:
    """The ``insert_json5`` (key → JSON5 value) pairs of a loopback-only peer session."""
    return {
        "mode": '"peer"',
        "scouting/multicast/enabled": "false",
        "scouting/gossip/enabled": "false",
        "scouting/delay": "0",
        "listen/endpoints": json.dumps(listen),
        "connect/endpoints": json.dumps(connect),
        "connect/retry": "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}",
        "adminspace/enabled": "false",
        "transport/link/rx/max_message_size": str(_RX_MAX_MESSAGE_BYTES),
    }


def loopback_endpoint(host: str, port: int) -> str:
    """``tcp/HOST:PORT`` after checking HOST is loopback and PORT a real port."""
    require_loopback(host)
    if not 0 < port <= 65535:
        raise ValueError(f"Zenoh TCP port must be in 1..65535, got {port}")
    return f"tcp/{host}:{port}"


class ZenohTransport:
    """Zenoh peer session publishing ``pub_key`` and subscribed to ``sub_key``.

    Exactly one of ``listen_port`` / ``connect_port`` is given: the listening side opens
    tcp/127.0.0.1:listen_port, the other connects to it.
    """

    def __init__(self, pub_key: str, sub_key: str, *, listen_port: int | None = None,
                 connect_port: int | None = None, host: str = "127.0.0.1",
                 queue_len: int = 256, max_datagram_bytes: int = MAX_DATAGRAM_BYTES) -> None:
        if (listen_port is None) == (connect_port is None):
            raise ValueError("ZenohTransport needs exactly one of listen_port or connect_port")
        if queue_len < 1:
            raise ValueError(f"queue_len must be >= 1, got {queue_len}")
        import zenoh  # imported here so UDP-only use does not need it

        listen = [] if listen_port is None else [loopback_endpoint(host, listen_port)]
        connect = [] if connect_port is None else [loopback_endpoint(host, connect_port)]
        conf = zenoh.Config()
        for k, v in zenoh_config_json(listen=listen, connect=connect).items():
            conf.insert_json5(k, v)
        self.pub_key = pub_key
        self.sub_key = sub_key
        self.endpoint = (listen or connect)[0]
        self.port: int = listen_port if listen_port is not None else connect_port  # type: ignore[assignment]
        self.listening = listen_port is not None
        self._max = max_datagram_bytes
        self._queue: deque[bytes] = deque(maxlen=queue_len)
        self._ready = threading.Event()
        self._counts = {"queue_drops": 0, "oversized": 0, "send_failed": 0}
        self._closed = False
        try:
            self._session: Any = zenoh.open(conf)
        except zenoh.ZError as exc:
            raise OSError(f"cannot open Zenoh session on {self.endpoint}: {exc} "
                          "(port in use? change [link] zenoh_port)") from None
        self._pub = self._session.declare_publisher(
            pub_key, congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.REAL_TIME, express=True)
        self._sub = self._session.declare_subscriber(sub_key, self._on_sample)
        log.debug("Zenoh %s %s: pub %s, sub %s", "listening on" if self.listening
                  else "connecting to", self.endpoint, pub_key, sub_key)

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

    def send(self, data: bytes) -> None:
        if self._closed:
            raise RuntimeError("ZenohTransport.send after close()")
        try:
            self._pub.put(data)
        except Exception as exc:  # zenoh.ZError; never let the link kill the loop
            self._counts["send_failed"] += 1
            log.debug("Zenoh put on %s failed: %s", self.pub_key, exc)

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
        for obj in (self._sub, self._pub):
            try:
                obj.undeclare()
            except Exception as exc:  # already gone with the session
                log.debug("Zenoh undeclare failed: %s", exc)
        self._session.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def __repr__(self) -> str:
        mode = "listen" if self.listening else "connect"
        return f"ZenohTransport({mode} {self.endpoint}, pub {self.pub_key}, sub {self.sub_key})"
