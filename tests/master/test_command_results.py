"""master/command_results.py: each change of the slave's (ca, cr, cw) is one outcome,
a refusal is shown for NOTICE_S seconds, and the summary keeps them all (wire v3)."""

from __future__ import annotations

import numpy as np

from common.link import CommandResult
from master.command_results import NOTICE_S, CommandResults
from master.ui.panels.status import banner_html
from master.ui.snapshot import UiSnapshot

R = CommandResult
ISSUED = {1: "arm", 2: "takeoff", 3: "disarm", 4: "land"}


def _feed(res: CommandResults, reports: list[tuple[float, int, CommandResult, str]]) -> list:
    outs = [res.observe(t, lambda n: ISSUED.get(n, f"command #{n}"), ca, cr, cw)
            for t, ca, cr, cw in reports]
    return [o for o in outs if o is not None]


def test_each_change_is_one_outcome_and_repeats_are_not() -> None:
    res = CommandResults()
    outs = _feed(res, [(0.0, 0, R.NONE, ""), (0.1, 1, R.DONE, ""), (0.2, 1, R.DONE, ""),
                       (0.3, 2, R.ACCEPTED, ""), (0.4, 2, R.ACCEPTED, ""),
                       (1.5, 2, R.DONE, ""), (2.0, 3, R.REFUSED, "flying"),
                       (2.1, 3, R.REFUSED, "flying")])
    assert [(o.command, o.result, o.reason) for o in outs] == [
        ("arm", R.DONE, ""), ("takeoff", R.ACCEPTED, ""), ("takeoff", R.DONE, ""),
        ("disarm", R.REFUSED, "flying")]
    assert outs[-1].failed and not outs[0].failed
    assert outs[-1].sentence().startswith("disarm refused: flying (disarm, arm or take-off")
    summary = res.summary()
    assert summary["commands_refused"] == {"refused: flying": 1}
    assert [r["result"] for r in summary["command_results"]] == [
        "done", "accepted", "done", "refused"]


def test_a_refusal_is_noticed_for_notice_s_then_forgotten() -> None:
    res = CommandResults()
    _feed(res, [(10.0, 3, R.REFUSED, "flying")])
    assert res.notice(10.0 + NOTICE_S - 0.01) is not None
    assert res.notice(10.0 + NOTICE_S + 0.01) is None


def test_a_later_command_that_goes_through_clears_the_notice() -> None:
    res = CommandResults()
    _feed(res, [(10.0, 3, R.REFUSED, "flying"), (11.0, 4, R.ACCEPTED, "")])
    assert res.notice(11.0) is None


def test_an_abort_is_a_failure_with_its_reason() -> None:
    res = CommandResults()
    outs = _feed(res, [(0.0, 2, R.ACCEPTED, ""), (1.0, 2, R.ABORTED, "link_lost_hold")])
    assert outs[-1].failed and "link went silent" in outs[-1].sentence()
    assert res.summary()["commands_refused"] == {"aborted: link_lost_hold": 1}


def test_a_restarted_slave_reporting_nothing_yet_is_not_an_outcome() -> None:
    res = CommandResults()
    assert _feed(res, [(0.0, 2, R.DONE, ""), (5.0, 0, R.NONE, "")])[-1].result is R.DONE
    assert len(res.outcomes) == 1


def test_the_masters_own_refusal_is_noticed_and_counted() -> None:
    res = CommandResults()
    out = res.refused_here(3.0, "disarm", "the virtual drone is in the air (land first)")
    assert out.by == "master" and res.notice(3.5) == out
    assert out.sentence() == "disarm refused: the virtual drone is in the air (land first)"
    assert res.summary()["commands_refused"] == {"refused by the master: disarm": 1}


def test_the_banner_shows_a_notice_beside_the_pills_and_nothing_without_one() -> None:
    base = dict(t_s=0.0, virtual_position=np.zeros(3))
    html = banner_html(UiSnapshot(**base, command_notice="The real drone: arm refused: flying."))
    assert "COMMAND REFUSED" in html and 'data-field="Command"' in html
    assert "arm refused: flying" in html
    aborted = banner_html(UiSnapshot(**base,
                                     command_notice="The real drone: takeoff aborted: fc_refused."))
    assert "COMMAND ABORTED" in aborted
    assert "COMMAND" not in banner_html(UiSnapshot(**base))


def test_the_channel_names_the_command_of_a_counter() -> None:
    from common.link import Command
    from master.commands import CommandChannel

    ch = CommandChannel(repeats=1)
    ch.push(Command.ARM)
    ch.push(Command.TAKEOFF)
    ch.next(None)
    ch.next(None)
    ch.next(None)
    assert [ch.name_of(1), ch.name_of(2), ch.name_of(9)] == ["arm", "takeoff", "command #9"]
