"""Replay window: accept each sequence number once and only if it is the newest.

A control link wants the *latest* reference, so :class:`SequenceFilter` accepts a
datagram only when its sequence number is higher than every one accepted before from
the same sender and session; anything older is dropped. A 64-wide bitmap of the numbers
just below the newest (the IPsec/DTLS anti-replay window, RFC 4303 §3.4.3) tells, for
statistics, an old number that never arrived before ("stale", counted as *reordered*)
from one already seen ("duplicate").

Sessions: each process picks a random 64-bit session id at start and numbers its
messages 1, 2, 3… within it. A new session id from a known sender means the peer
restarted: the window is reset to the new session and the old id is remembered as
retired (the last :data:`RETIRED_SESSIONS` of them), so replayed datagrams of a retired
session are dropped ("old_session") instead of flipping the window back.

A known sender's session is only replaced by a datagram that *may switch*
(``may_switch=True``): the endpoint passes that only for a message that echoes the
receiver's own current session, i.e. from a peer that has heard this receiver. Anything
else from an unknown session is dropped as "unconfirmed_session" and leaves the current
session in place, so one forged or replayed datagram cannot cut off the real peer (a
denial of service). A restarted peer is accepted one round trip later, once it has
heard the receiver; first contact (no session known yet) needs no confirmation, which
keeps two fresh endpoints from waiting on each other.

Security note: this is only as strong as the authentication under it. Without an HMAC
key anyone on the host can forge any session and sequence number, so the filter only
protects against accidents (duplication, reordering, restarts). With a key an attacker
cannot forge datagrams, can replay only genuine ones, and a replay is dropped unless it
belongs to a session the receiver has never seen (recorded before the receiver itself
started). :attr:`common.link.endpoint.Received.confirmed` closes that gap: a message is
confirmed when it echoes the receiver's *current* session id, which no recording made
before this receiver started can do. Act on safety-relevant commands only if confirmed.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from enum import Enum
from typing import Final

WINDOW: Final = 64
RETIRED_SESSIONS: Final = 8
_MASK: Final = (1 << WINDOW) - 1


class Verdict(Enum):
    """Outcome of :meth:`SequenceFilter.check`."""

    ACCEPT = "accept"
    NEW_SESSION = "new_session"  # accepted; first message of a (new) session
    STALE = "stale"              # older than the newest, not seen before (reordered or late)
    DUPLICATE = "duplicate"      # already accepted
    OLD_SESSION = "old_session"  # a retired session of this sender
    UNCONFIRMED = "unconfirmed_session"  # a new session that has not heard us yet

    @property
    def accepted(self) -> bool:
        return self in (Verdict.ACCEPT, Verdict.NEW_SESSION)


@dataclass(frozen=True)
class SeqResult:
    """What one sequence number told us: the verdict and the gap it revealed."""

    verdict: Verdict
    gap: int = 0            # numbers skipped between the previous newest and this one
    reordered: bool = False  # an older number that arrived late (inside the window)


class _Track:
    __slots__ = ("bitmap", "highest", "retired", "session")

    def __init__(self, session: int, seq: int) -> None:
        self.session = session
        self.highest = seq
        self.bitmap = 1  # bit i set ⇔ (highest − i) was accepted or seen
        self.retired: deque[int] = deque(maxlen=RETIRED_SESSIONS)


class SequenceFilter:
    """Per-sender replay window; one instance per receiving endpoint."""

    def __init__(self, max_senders: int = 16) -> None:
        self._tracks: dict[str, _Track] = {}
        self._max_senders = max_senders

    def check(self, sender: str, session: int, seq: int, *, may_switch: bool = True) -> SeqResult:
        """Classify ``seq`` and, if accepted, record it.

        ``may_switch``: whether a new session of a known sender may replace the current
        one (the endpoint sets it only for messages that echo its own session).
        """
        tr = self._tracks.get(sender)
        if tr is None:
            if len(self._tracks) >= self._max_senders:  # bounded memory under forgery
                self._tracks.pop(next(iter(self._tracks)))
            self._tracks[sender] = _Track(session, seq)
            return SeqResult(Verdict.NEW_SESSION)
        if session != tr.session:
            if session in tr.retired:
                return SeqResult(Verdict.OLD_SESSION)
            if not may_switch:
                return SeqResult(Verdict.UNCONFIRMED)
            tr.retired.append(tr.session)
            tr.session, tr.highest, tr.bitmap = session, seq, 1
            return SeqResult(Verdict.NEW_SESSION)
        if seq > tr.highest:
            shift = seq - tr.highest
            tr.bitmap = ((tr.bitmap << shift) | 1) & _MASK if shift < WINDOW else 1
            tr.highest = seq
            return SeqResult(Verdict.ACCEPT, gap=shift - 1)
        offset = tr.highest - seq
        if offset >= WINDOW:
            return SeqResult(Verdict.STALE)  # too old to tell; not counted as reordered
        bit = 1 << offset
        if tr.bitmap & bit:
            return SeqResult(Verdict.DUPLICATE)
        tr.bitmap |= bit
        return SeqResult(Verdict.STALE, reordered=True)

    def session_of(self, sender: str) -> int | None:
        """The current session id of ``sender`` (None if never heard)."""
        tr = self._tracks.get(sender)
        return None if tr is None else tr.session

    def was_replaced(self, sender: str, session: int) -> bool:
        """``session`` is one of ``sender``'s retired sessions (replaced by a newer one)."""
        tr = self._tracks.get(sender)
        return tr is not None and session in tr.retired

    def highest(self, sender: str) -> int | None:
        """Newest accepted sequence number of ``sender`` (None if never heard)."""
        tr = self._tracks.get(sender)
        return None if tr is None else tr.highest

    def reset(self) -> None:
        self._tracks.clear()
