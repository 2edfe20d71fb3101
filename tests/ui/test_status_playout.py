"""The status panel's "Playout up": the slave's playout as its reports say it applies it."""

from __future__ import annotations

from master.ui.panels.status import playout_up_text
from master.ui.snapshot import LinkStatus


def up(kind: str | None, h: float | None, late: float | None = None,
       extra: float | None = None) -> LinkStatus:
    return LinkStatus("up", playout_up=kind, playout_up_ms=h, late_up=late,
                      extrapolated_up=extra)


def test_the_timeline_shows_its_h_late_and_extrapolated_shares() -> None:
    assert playout_up_text(up("timeline", 372.4, 0.026, 0.001)) == (
        "timeline 372 ms · late 2.6 % · extrapolated 0.1 %")


def test_the_buffer_shows_its_h_and_late_share() -> None:
    assert playout_up_text(up("buffer", 480.0, 0.01, 0.0)) == "buffer 480 ms · late 1.0 %"


def test_no_h_is_shown_while_none_is_applied() -> None:
    assert playout_up_text(up("off", None, 0.0, 0.0)) == "off"
    assert playout_up_text(up(None, None)) == "—"  # no report yet
