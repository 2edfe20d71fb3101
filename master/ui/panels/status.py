"""The banner (link, mode and failsafe pills, the colour key, the "what next" hint) and
the *Status* folder's table (link, RTT, loss, delay, one-way delay up and down, clock
offset, playout H and late fraction, prediction horizon, slave mode, failsafe, pilot,
recording, position; one row per vehicle of a fleet). Drawn at ``status_hz``."""

from __future__ import annotations

import html

import viser

from master.ui.snapshot import PILOT_SOURCES, LinkStatus, UiSnapshot

LINK_COLOURS = {"up": "#2f9e44", "waiting": "#e8a100", "down": "#e03131",
                "training": "#7048e8"}
"""Link state → colour of its pill and of its status row."""
UNKNOWN_COLOUR = "#868e96"
PAD_PILLS = {"lost": "JOYSTICK LOST", "none": "NO JOYSTICK"}
"""The joystick pilot's pad state → its red pill (none while the pad is connected)."""


class StatusPanel:
    """The banner, then the *Status* folder, built at the top of the control panel."""

    def __init__(self, gui: viser.GuiApi, flight_controller: str = "") -> None:
        self._fc = flight_controller
        self._banner = gui.add_html(banner_html(None, flight_controller))
        with gui.add_folder("Status"):
            self._table = gui.add_html(status_html(None))

    def draw(self, snap: UiSnapshot) -> None:
        banner = banner_html(snap, self._fc)
        if self._banner.content != banner:
            self._banner.content = banner
        table = status_html(snap)
        if self._table.content != table:
            self._table.content = table


def _ms(v: float | None, nd: int = 1) -> str:
    return "—" if v is None else f"{v:.{nd}f} ms"


def banner_html(snap: UiSnapshot | None, flight_controller: str = "") -> str:
    """The pills (link, mode, failsafe, and the pad's while the joystick pilot has none),
    what flies the real drone, the colour key, ● REC and the hint."""
    state = "waiting" if snap is None else snap.link.state
    colour = LINK_COLOURS.get(state, UNKNOWN_COLOUR)
    mode = "—" if snap is None else snap.slave_mode
    fs = "none" if snap is None else snap.failsafe
    fs_colour = UNKNOWN_COLOUR if fs in ("none", "ok", "") else "#e03131"
    rec = "" if snap is None or snap.recording is None else (
        '<span style="color:#e03131;font-weight:600">● REC</span>')
    pill = ("display:inline-block;padding:2px 8px;border-radius:10px;color:white;"
            "font-weight:600;font-size:0.8em;margin-right:4px")
    pad = "" if snap is None else PAD_PILLS.get(snap.pad or "", "")
    pad_pill = (f'<span data-field="Joystick" style="{pill};background:#e03131">{pad}</span>'
                if pad else "")
    return (
        '<div style="font-family:sans-serif;font-size:0.85em;line-height:1.7;'
        'padding:2px 4px 6px 4px">'
        f'<span style="{pill};background:{colour}">LINK {state.upper()}</span>'
        f'<span style="{pill};background:#495057">MODE {mode.upper()}</span>'
        f'<span style="{pill};background:{fs_colour}">FAILSAFE {fs.upper()}</span>'
        f'{pad_pill}{avoid_pill(snap, pill)}'
        f'{command_pill(None if snap is None else snap.command_notice, pill)}<br>'
        + (f'<span data-field="Flight controller">flight controller: '
           f'{html.escape(flight_controller)}</span><br>' if flight_controller else '') +
        f'<span style="color:#1c64dc">■</span> virtual drone&nbsp; '
        f'<span style="color:#ff8000">■</span> phantom (real drone)&nbsp; '
        f'<span style="color:#783ceb">□</span> predicted (now)&nbsp; {rec}'
        f'{hint_html(None if snap is None else snap.hint)}</div>')


def avoid_pill(snap: UiSnapshot | None, pill: str) -> str:
    """The amber AVOIDING pill while the master's avoidance bounds the sticks."""
    if snap is None or not snap.avoiding:
        return ""
    return f'<span data-field="Avoidance" style="{pill};background:#f59f00">AVOIDING</span>'


def obstacle_text(snap: UiSnapshot) -> str:
    """The Obstacle row: the nearest known obstacle's distance, and whether the
    avoidance is acting ("—" while the master knows no obstacle)."""
    if snap.obstacle_m is None:
        return "—"
    d = f"{snap.obstacle_m:.2f} m"
    return f'<b style="color:#e67700">{d} · avoiding</b>' if snap.avoiding else d


def command_pill(notice: str | None, pill: str) -> str:
    """The refused (or aborted) command, in orange beside the mode pill, with the
    slave's reason as its title and a line of its own (empty without a notice)."""
    if not notice:
        return ""
    label = "COMMAND ABORTED" if " aborted: " in notice else "COMMAND REFUSED"
    return (f'<span style="{pill};background:#f76707">{label}</span>'
            '<div data-field="Command" style="margin-top:2px;color:#d9480f;font-weight:600">'
            f'✖ {html.escape(notice)}</div>')


def hint_html(hint: str | None) -> str:
    """The "what next" box under the status pills (empty without a hint)."""
    if not hint:
        return ""
    return ('<div data-field="Next" style="margin-top:4px;padding:4px 6px;border-radius:4px;'
            'background:#fff3bf;color:#5c3c00;line-height:1.35">'
            f'<b>➜</b> {html.escape(hint)}</div>')


def status_html(snap: UiSnapshot | None) -> str:
    """The status table: one labelled row per field (labels are stable for tests)."""
    if snap is None:
        rows = [("Link", "waiting"), ("RTT", "—"), ("Loss", "—"), ("Delay / ref age", "—"),
                ("One-way up / down", "—"), ("Clock offset", "—"), ("Playout up", "—"),
                ("Playout down", "—"),
                ("Prediction horizon", "—"),
                ("Slave mode", "unknown"), ("Failsafe", "none"), ("Pilot", "—"),
                ("Recording", "off"), ("Position ξ_v", "—"), ("Obstacle", "—")]
    else:
        link = snap.link
        colour = LINK_COLOURS.get(link.state, UNKNOWN_COLOUR)
        loss = "—" if link.loss is None else f"{100.0 * link.loss:.1f} %"
        rows = [
            ("Link", f'<b style="color:{colour}">{link.state}</b>'),
            ("RTT", _ms(link.rtt_ms)),
            ("Loss", loss),
            ("Delay / ref age", f"{_ms(link.delay_ms)} / {_ms(link.ref_age_ms)}"),
            ("One-way up / down", f"{_ms(link.one_way_up_ms)} / {_ms(link.one_way_down_ms)}"),
            ("Clock offset", _ms(link.clock_offset_ms, 2)),
            ("Playout up", playout_up_text(link)),
            ("Playout down", ("off" if link.playout_ms is None else _ms(link.playout_ms))
             + ("" if link.late_fraction is None else f" / {100 * link.late_fraction:.1f} %")),
            ("Prediction horizon", _ms(link.horizon_ms)),
            ("Slave mode", f"<b>{html.escape(snap.slave_mode)}</b>"),
            ("Failsafe", html.escape(snap.failsafe)),
            ("Pilot", html.escape(PILOT_SOURCES.get(snap.pilot, snap.pilot))),
            ("Recording", "off" if snap.recording is None
             else f'<span style="color:#e03131">● {html.escape(snap.recording)}</span>'),
            ("Position ξ_v", " ".join(f"{v:+.2f}" for v in snap.virtual_position) + " m"),
            ("Obstacle", obstacle_text(snap)),
        ]
        for v in snap.fleet:  # a fleet: one row per vehicle
            c = LINK_COLOURS.get("down" if v.state == "lost" else v.state, UNKNOWN_COLOUR)
            err = "—" if v.error_m is None else f"{v.error_m:.2f} m"
            rows.append((f"Vehicle {html.escape(v.id)}",
                         f'<b style="color:{c}">{html.escape(v.state)}</b> · '
                         f"{html.escape(v.mode)} · failsafe {html.escape(v.failsafe)} · "
                         f"‖e‖ {err}" + (" · leader" if v.leader else "")))
    body = "".join(
        f'<tr><th style="text-align:left;font-weight:500;color:#868e96;padding:1px 8px 1px 0;'
        f'white-space:nowrap">{k}</th><td data-field="{k}" style="padding:1px 0">{v}</td></tr>'
        for k, v in rows)
    return ('<table style="font-family:sans-serif;font-size:0.82em;width:100%;'
            f'border-collapse:collapse">{body}</table>')



def playout_up_text(link: LinkStatus) -> str:
    """The slave's playout as applied: "timeline 372 ms · late 2.6 % · extrapolated 0.1 %",
    "buffer 480 ms · late 1.0 %", "off", or "—" before its first report."""
    if link.playout_up is None:
        return "—"
    if link.playout_up == "off" or link.playout_up_ms is None:
        return "off"
    text = f"{html.escape(link.playout_up)} {_ms(link.playout_up_ms, 0)}"
    if link.late_up is not None:
        text += f" · late {100 * link.late_up:.1f} %"
    if link.playout_up == "timeline" and link.extrapolated_up is not None:
        text += f" · extrapolated {100 * link.extrapolated_up:.1f} %"
    return text
