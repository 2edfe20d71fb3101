"""Replay window: newest-only acceptance, duplicate vs reordered, sessions."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from common.link.sequence import RETIRED_SESSIONS, WINDOW, SequenceFilter, Verdict

S1, S2 = 0x1111, 0x2222


def test_in_order_with_gaps() -> None:
    f = SequenceFilter()
    assert f.check("m", S1, 1).verdict is Verdict.NEW_SESSION
    assert f.check("m", S1, 2).verdict is Verdict.ACCEPT
    r = f.check("m", S1, 5)
    assert r.verdict is Verdict.ACCEPT and r.gap == 2
    assert f.highest("m") == 5


def test_duplicate_and_reordered() -> None:
    f = SequenceFilter()
    for n in (1, 2, 4):
        f.check("m", S1, n)
    assert f.check("m", S1, 4).verdict is Verdict.DUPLICATE  # newest again
    assert f.check("m", S1, 2).verdict is Verdict.DUPLICATE  # seen, inside the window
    late = f.check("m", S1, 3)  # never seen: reordered, still dropped (4 won)
    assert late.verdict is Verdict.STALE and late.reordered
    again = f.check("m", S1, 3)
    assert again.verdict is Verdict.DUPLICATE


def test_too_old_is_stale_unclassified() -> None:
    f = SequenceFilter()
    f.check("m", S1, 1)
    f.check("m", S1, 1 + WINDOW + 10)
    r = f.check("m", S1, 5)
    assert r.verdict is Verdict.STALE and not r.reordered


def test_senders_are_independent() -> None:
    f = SequenceFilter()
    f.check("a", S1, 10)
    assert f.check("b", S1, 1).verdict is Verdict.NEW_SESSION
    assert f.check("a", S1, 9).verdict is Verdict.STALE


def test_restart_new_session_resets_and_old_session_cannot_come_back() -> None:
    f = SequenceFilter()
    for n in range(1, 100):
        f.check("m", S1, n)
    assert f.check("m", S2, 1).verdict is Verdict.NEW_SESSION  # peer restarted, seq reset
    assert f.check("m", S2, 2).verdict is Verdict.ACCEPT
    assert f.check("m", S1, 100).verdict is Verdict.OLD_SESSION  # replay of the old life
    assert f.session_of("m") == S2


def test_unconfirmed_new_session_leaves_the_current_one_in_place() -> None:
    f = SequenceFilter()
    f.check("m", S1, 5)
    assert f.check("m", S2, 1, may_switch=False).verdict is Verdict.UNCONFIRMED
    assert f.session_of("m") == S1
    assert f.check("m", S1, 6).verdict is Verdict.ACCEPT
    assert f.check("m", S2, 2, may_switch=True).verdict is Verdict.NEW_SESSION


def test_retired_sessions_are_bounded() -> None:
    f = SequenceFilter()
    for s in range(1, RETIRED_SESSIONS + 3):
        f.check("m", s, 1)
    assert f.check("m", RETIRED_SESSIONS + 1, 2).verdict is Verdict.OLD_SESSION


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(1, 200), max_size=300))
def test_accepts_exactly_the_running_maxima(seqs: list[int]) -> None:
    f = SequenceFilter()
    best = 0
    for n in seqs:
        r = f.check("m", S1, n)
        assert r.verdict.accepted == (n > best)
        if n > best:
            best = n
        else:
            assert r.verdict in (Verdict.STALE, Verdict.DUPLICATE)
