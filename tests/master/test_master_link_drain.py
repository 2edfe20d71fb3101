"""The master drains a backlog in one tick (master.link.MASTER_POLL_MAX): a loaded master
that ticks slowly under a flood must not leave datagrams for the kernel to drop."""

from __future__ import annotations

import socket
import time

from common.link.endpoint import LinkEndpoint
from common.link.protocol import MessageType
from common.link.transport import MAX_POLL, UdpTransport
from master.link import MASTER_POLL_MAX, EndpointLink


def test_one_tick_drains_four_times_what_a_slave_tick_does() -> None:
    backlog = 1000
    assert MAX_POLL < backlog <= MASTER_POLL_MAX
    ep = LinkEndpoint(UdpTransport(0, 9), sender_id="master", sends=MessageType.REFERENCE)
    link = EndpointLink(ep)
    with ep, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        port = ep.transport.local_port  # type: ignore[attr-defined]
        for k in range(backlog):
            tx.sendto(b"not a datagram of ours %d" % k, ("127.0.0.1", port))
        time.sleep(0.2)  # all in the socket's buffer
        assert link.poll() == []
        counted = sum(ep.stats.rejected.values())
        assert counted == backlog, counted
