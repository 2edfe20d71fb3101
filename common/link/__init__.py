"""Teleoperation link (SPEC 6): messages, strict codec with optional HMAC, replay window,
statistics, UDP and Zenoh transports, and the endpoint that ties them together.

The master and slave processes need only what is exported here; see
:class:`LinkEndpoint` for the loop-side API and :class:`LinkConfig` for ``[link]``.
"""

from common.link.codec import REASONS, TAG_BYTES, Rejected, check_key, decode, encode
from common.link.config import LinkConfig, make_transport
from common.link.endpoint import LinkEndpoint, Received, new_session_id
from common.link.protocol import (
    MAX_DATAGRAM_BYTES,
    VERSION,
    Command,
    Header,
    Message,
    MessageType,
    Mode,
    Payload,
    Reference,
    StateReport,
)
from common.link.sequence import SeqResult, SequenceFilter, Verdict
from common.link.stats import LinkStats
from common.link.transport import Transport, UdpTransport, require_loopback

__all__ = [
    "MAX_DATAGRAM_BYTES",
    "REASONS",
    "TAG_BYTES",
    "VERSION",
    "Command",
    "Header",
    "LinkConfig",
    "LinkEndpoint",
    "LinkStats",
    "Message",
    "MessageType",
    "Mode",
    "Payload",
    "Received",
    "Reference",
    "Rejected",
    "SeqResult",
    "SequenceFilter",
    "StateReport",
    "Transport",
    "UdpTransport",
    "Verdict",
    "check_key",
    "decode",
    "encode",
    "make_transport",
    "new_session_id",
    "require_loopback",
]
