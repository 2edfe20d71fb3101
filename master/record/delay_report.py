"""The delay figures of a flight (design §9), for the master's summary.

:func:`delay_summary` turns the master's link snapshot (``delay`` part, see
:meth:`common.link.LinkEndpoint.delay_snapshot`) and the slave's summary into the keys

* ``one_way_ms_up_p50`` / ``one_way_ms_down_p50``: median one-way delay master → slave
  (as the slave measured every reference, with its clock estimate; the master's own
  figure from the echoes is ``one_way_ms_up_echo_p50``: the echoed references are the
  newest at each report, biased toward the early ones under jitter) and slave → master
  (every state report, master's clock), over the whole flight;
* ``clock_offset_ms``: the slave's clock minus the master's at the end, as estimated (0
  with ``[link] clock = "shared"`` or ``"synced"``), with ``clock_skew_ppm``;
* ``playout_ms``: H_up + H_down, the playout delay of the whole loop (design §9's h), when
  both buffers are on at the end (else null); ``playout_ms_up`` (what plays the slave's
  references: its timeline's H under ``playout = "timeline"``, else its buffer's, said by
  ``playout_up``: timeline, buffer or off), ``playout_ms_down`` (the master's), each null
  while that direction plays nothing;
* ``late_fraction``: datagrams that arrived after their playout time, over all datagrams
  received by both playouts (the timeline's references after their instant was played);
  ``late_fraction_up`` / ``_down`` per direction;
* ``predicted_phantom_rms_m`` / ``delayed_phantom_rms_m`` and the prediction horizon:
  from :mod:`master.prediction` (:func:`phantom_errors`), against the slave's own record of
  its state.
"""

from __future__ import annotations

from typing import Any

from common.rounding import rounded


def delay_summary(master_delay: dict[str, Any] | None,
                  slave: dict[str, Any] | None) -> dict[str, Any]:
    """The delay keys of the summary (see the module docstring); missing parts are null."""
    m = master_delay or {}
    s = (slave or {}).get("delay") or {}
    pm, ps = m.get("playout") or {}, s.get("playout") or {}
    h_down, h_up = pm.get("H_ms"), ps.get("H_ms")
    up_active, up_late_fraction = ps.get("active"), ps.get("late_fraction")
    up_offered, up_late = ps.get("offered") or 0, ps.get("late") or 0
    rule_up = "buffer" if up_active else "off"
    tl = (slave or {}).get("timeline") or {}
    if tl.get("H_ms") is not None:  # the references play on the timeline, at its H
        h_up, up_active, up_late_fraction = tl["H_ms"], True, tl.get("late_fraction")
        up_offered, up_late, rule_up = tl.get("inserted") or 0, tl.get("late") or 0, "timeline"
    offered = (pm.get("offered") or 0) + up_offered
    late = (pm.get("late") or 0) + up_late
    # The slave measures every reference it receives; the master sees only the echoed
    # ones, the newest at each report, which favours the references that came early.
    up = (s.get("in") or {}).get("p50_ms")
    if up is None:
        up = (m.get("out") or {}).get("p50_ms")
    return {
        "one_way_ms_up_p50": rounded(up, 3),
        "one_way_ms_down_p50": rounded((m.get("in") or {}).get("p50_ms"), 3),
        "one_way_ms_up_p99": rounded((m.get("out") or {}).get("p99_ms"), 3),
        "one_way_ms_down_p99": rounded((m.get("in") or {}).get("p99_ms"), 3),
        "one_way_ms_up_echo_p50": rounded((m.get("out") or {}).get("p50_ms"), 3),
        "clock": m.get("clock"),
        "clock_offset_ms": rounded(m.get("offset_ms"), 4),
        "clock_skew_ppm": rounded(m.get("skew_ppm"), 2),
        "clock_offset_ms_at_slave": rounded(s.get("offset_ms"), 4),
        "playout_ms": (rounded(h_up + h_down, 3)
                       if h_up is not None and h_down is not None else None),
        "playout_ms_up": rounded(h_up, 3),
        "playout_ms_down": rounded(h_down, 3),
        "playout_up": rule_up,
        "playout_active": {"up": up_active, "down": pm.get("active")},
        "late_fraction": rounded(late / offered, 5) if offered else 0.0,
        "late_fraction_up": rounded(up_late_fraction, 5),
        "late_fraction_down": rounded(pm.get("late_fraction"), 5),
    }
