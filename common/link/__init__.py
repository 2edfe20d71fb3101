"""Teleoperation link (design §6): messages, strict codec with a CRC-32 or an HMAC, replay
window, statistics, UDP and Zenoh transports, and the endpoint that ties them together.

The master and slave processes need only what is exported here:

* :class:`LinkConfig` ``.from_section(ConfigFile.load(path).section("link"))``;
* :class:`LinkEndpoint` ``.from_config(cfg, role="master"|"slave")``, then per tick
  ``poll() -> list[Received]`` (never blocks, never raises on bad input) and
  ``send(Reference(...) | StateReport(...))``; ``snapshot()`` for the UI and summaries;
* payloads :class:`Reference` (master → slave) and :class:`StateReport` (slave → master),
  enums :class:`Command` and :class:`Mode`.

Wire format (version 1; every field, rule and reason is in ``PROTOCOL.md`` at the top
of the repository, for people writing their own client): one msgpack map per datagram
(``body``), then a 16-byte truncated HMAC-SHA256 tag of it when a key is configured,
else its 4-byte CRC-32 (big-endian) — ``body || tag`` or ``body || crc``; the map's keys:

====  =====================================  ====  ==================================
key   envelope                               key   Reference payload ``p``
====  =====================================  ====  ==================================
v     version (1)                            x     ξ_v (3 floats, m)
t     "ref" or "state"                       xd    ξ̇_v (3 floats, m/s)
id    sender id (1-16 chars)                 q     q_v (4 floats, unit)
ss    session id (random u64, non-zero)      qy    q_vψ yaw quaternion (4, unit)
n     sequence number (u64, from 1)          c     command (none/arm/takeoff/…)
ts    send stamp, monotonic ns               cn    command counter (u32)
ec    echo: last peer stamp accepted (ns)    pl    pilot name ("" if none)
eh    echo hold: ns between that and now
es    echo session: peer session echoed
p     payload map
====  =====================================  ====  ==================================

StateReport payload: x ξ_r, xd ξ̇_r, q q_r, w Ω_r (rad/s), rw rotor speeds (4, rad/s),
md mode, fs failsafe token, ar armed, lh loop Hz, pe period error p99 (ms), ov overruns,
ra reference age (ms or nil), na/nr references accepted/rejected, ca command acknowledged.
"""

from common.link.codec import REASONS, TAG_BYTES, Rejected, check_key, decode, encode
from common.link.config import LinkConfig, make_transport
from common.link.endpoint import LinkEndpoint, Received, new_session_id
from common.link.protocol import (
    ABORT_REASONS,
    MAX_DATAGRAM_BYTES,
    REFUSAL_REASONS,
    VERSION,
    Command,
    CommandResult,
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
    "ABORT_REASONS",
    "MAX_DATAGRAM_BYTES",
    "REASONS",
    "REFUSAL_REASONS",
    "TAG_BYTES",
    "VERSION",
    "Command",
    "CommandResult",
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
