"""lab.playout without flying: its grid, its refusals, what it counts as dropped, its table."""

from __future__ import annotations

import pytest

from lab.playout import Point, dropped, main, parse_points, table


def test_the_grid_is_the_issues_and_pareto_is_marked() -> None:
    pts = parse_points("100,250", "0,10,20,50,50p", "none,buffer,timeline")
    assert len(pts) == 2 * 5 * 3
    assert Point(250, 50, "pareto", "timeline") in pts
    assert Point(250, 50, "pareto", "timeline").impairment == (
        "delay 250ms 50ms distribution pareto")
    assert Point(100, 0, "normal", "none").impairment == "delay 100ms"


@pytest.mark.parametrize(("delays", "jitters", "playouts", "message"), [
    ("100", "0", "fastest", "--playouts items are none, buffer, timeline"),
    ("0", "0", "none", "--delays-ms items must be in (0, 2000]"),
    ("100", "150", "none", "--jitters items must be in [0, base delay]"),
    ("100", "0p", "none", "a pareto jitter needs a spread"),
])
def test_bad_grids_are_refused_with_the_reason(delays: str, jitters: str, playouts: str,
                                               message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace("[", r"\[")):
        parse_points(delays, jitters, playouts)


def test_the_command_line_refuses_a_bad_duration(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--duration", "0"])
    assert info.value.code == 2 and "--duration must be in (0, 60]" in capsys.readouterr().err


def test_dropped_is_what_each_playout_could_not_use() -> None:
    slave = {"rejected_by_reason": {"stale": 30}, "delay": {"playout": {"stale": 4}},
             "timeline": {"stale": 2}}
    assert dropped(slave, "none") == 30
    assert dropped(slave, "buffer") == 34
    assert dropped(slave, "timeline") == 2  # the endpoint's stale ones reached it anyway


def test_the_table_has_a_line_per_link_and_a_column_per_playout() -> None:
    rows = [{"base_delay_ms": 250.0, "jitter_ms": 50.0, "distribution": "pareto",
             "playout": p, "rms_m": v, "dropped_fraction": d, "failsafes": 0}
            for p, v, d in [("none", 0.2, 0.3), ("buffer", 0.4, 0.01), ("timeline", 0.21, 0.01)]]
    t = table(rows).splitlines()
    assert t[0] == ("| link | none rms_m (dropped) | buffer rms_m (dropped) | "
                    "timeline rms_m (dropped) |")
    assert t[2] == "| `delay 250ms 50ms pareto` | 0.200 (30.0 %) | 0.400 (1.0 %) | 0.210 (1.0 %) |"
