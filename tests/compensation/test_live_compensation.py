"""Delay compensation in the live loop (design §9): real master, slave, relay.

Run under the shared flight lock: ``flock /tmp/quadtele-flight.lock pytest tests/compensation``.
Two flights run at once in each test (each ≤ 45 s of flight).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.support.processes import Ports, Proc, master_cmd, read_json, stop_after_disarm

pytestmark = pytest.mark.slow

def _fly(tmp: Path, name: str, impair: str, pilot: str, duration_s: float, *args: str,
         sets: list[str] | None = None) -> tuple[Proc, Path]:
    ports = Ports()
    summary = tmp / f"{name}.json"
    d = tmp / name
    d.mkdir()
    p = Proc(master_cmd(d, ports, "--pilot", pilot, "--spawn-slave", "--duration",
                        f"{duration_s:g}", "--impair", impair, "--summary", str(summary),
                        *args, sets=sets or []), log=tmp / f"{name}.out")
    return p.start(), summary


def _both(tmp: Path, a: tuple[Proc, Path], b: tuple[Proc, Path]) -> tuple[dict, dict]:
    try:
        for p, _ in (a, b):  # a square is over at its disarm; a hover at its duration
            stop_after_disarm(p, 120)
    finally:
        a[0].kill()
        b[0].kill()
    return read_json(a[1]), read_json(b[1])


def test_ground_control_needs_the_predictor_at_150ms_each_way(tmp_path: Path) -> None:
    """delay 150ms 20ms each way (h ≈ 0.37 s, about 2x the analytic margin 0.19 s): the
    plain delayed ground loop is caught unstable; with FTC (4.91)–(4.92) it flies. Every
    other flag at its default (the ground loop's F_u through the slave's completeness-first
    buffer, design §9): alone, twice, rms_m 0.189 and 0.191 m, rms_shifted_m 0.089 and
    0.088 m (with H fixed at 180 ms, as this test flew before: 0.192 and 0.087)."""
    imp = "delay 150ms 20ms"
    # the unstable plain loop swings into a wall of the box before its fallback engages
    # (seen since collisions are real: 1 collision, motors cut); it flies on after the
    # contact so that the fallback, which this test is about, is exercised
    none, ftc = _both(tmp_path,
                      _fly(tmp_path, "none", imp, "square", 40, "--control", "ground",
                           "--predictor", "none",
                           sets=['world.on_collision="continue"']),
                      _fly(tmp_path, "ftc", imp, "square", 40, "--control", "ground",
                           "--predictor", "ftc"))
    assert none["control"]["slave_control_seen"].get("ground", 0) > 0, none["control"]
    assert none["diverged"] is True and none["ground_fallback"] is True, none["control"]
    assert ftc["slave"]["collisions"] == 0, ftc["slave"]  # the FTC flight touches nothing
    assert ftc["control"]["mode"] == "ground" and ftc["control"]["predictor"] == "ftc"
    assert ftc["control"]["loop_delay_ms_p50"] > 1.5 * 1e3 * ftc["control"]["delay_margin_s"]["x"]
    assert ftc["control"]["slave_control_seen"].get("ground", 0) > 1500, ftc["control"]
    assert ftc["ground_fallback"] is False and ftc["failsafe_events"] == 0, ftc["control"]
    assert ftc["mission_done"] is True
    assert ftc["rms_shifted_m"] <= 0.15, ftc
    assert ftc["rms_m"] <= 0.30, ftc
    assert ftc["control"]["ftc_attitude"] == "delay"  # the default: τ_A in the horizon
    assert 80 < ftc["control"]["attitude_lag_ms"][0] < 250, ftc["control"]
    print(f"\nground none: rms {none['rms_m']} m, fallback {none['ground_fallback']}; ground ftc:"
          f" rms_m {ftc['rms_m']}, rms_shifted_m {ftc['rms_shifted_m']}, max {ftc['max_m']}")


def test_reference_lead_halves_the_onboard_lag_on_the_square(tmp_path: Path) -> None:
    """Onboard control, delay 200ms 20ms: lead on gives rms_m ≤ 0.5 × lead off."""
    imp = "delay 200ms 20ms"
    off, on = _both(tmp_path, _fly(tmp_path, "off", imp, "square", 40, "--lead", "off"),
                    _fly(tmp_path, "on", imp, "square", 40, "--lead", "on"))
    assert on["control"]["lead"] == "on" and on["control"]["lead_ms_p50"] > 150
    assert off["mission_done"] and on["mission_done"]
    assert on["failsafe_events"] == 0 and off["failsafe_events"] == 0
    assert on["rms_m"] <= 0.5 * off["rms_m"], (on["rms_m"], off["rms_m"])


def test_reference_lead_is_no_worse_on_the_hover(tmp_path: Path) -> None:
    imp = "delay 200ms 20ms"
    off, on = _both(tmp_path, _fly(tmp_path, "off", imp, "hover", 20, "--lead", "off"),
                    _fly(tmp_path, "on", imp, "hover", 20, "--lead", "on"))
    assert on["failsafe_events"] == 0 and off["failsafe_events"] == 0
    assert on["rms_m"] is not None and off["rms_m"] is not None
    # "no worse": within 10 % or 1 cm of lead off, whichever is larger (hover errors are cm)
    assert on["rms_m"] <= max(1.1 * off["rms_m"], off["rms_m"] + 0.01), (on["rms_m"],
                                                                         off["rms_m"])
