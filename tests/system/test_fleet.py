"""A fleet of three over Zenoh on loopback, started as docs/operations.md shows it
(``python -m master --fleet --transport zenoh --spawn-slave --pilot square``, with the
page, a shorter square and this test's ports): one master, the three real slave
processes it spawns at their formation offsets. Mid-flight one slave is killed: the
other two fly the square to the end within the acceptance bounds of their offsets, and
the summary and the page show the killed one as lost. The flight log has one phantom
per vehicle."""

from __future__ import annotations

import os
import re
import signal
import time
from pathlib import Path

import pytest

from tests.support.collisions import assert_no_collision
from tests.support.processes import (
    SHORT_SQUARE,
    Ports,
    Proc,
    master_cmd,
    read_json,
    wait_for,
)

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

IDS = ("drone1", "drone2", "drone3")  # [fleet] of configs/default.toml
KILLED = "drone2"


def _spawned_pids(out: str) -> dict[str, int]:
    """The pids the master announces: ``master: slave started, pid drone1 11, drone2 12``."""
    line = re.search(r"master: slave started, pid (.*?), log ", out)
    assert line, out[-3000:]
    return {vid: int(pid) for vid, pid in (p.split() for p in line.group(1).split(", "))}


def test_fleet_of_three_one_killed_the_others_fly_on(tmp_path: Path) -> None:
    ports = Ports()
    link = [f"link.zenoh_port={ports.zenoh}"]
    rec = tmp_path / "fleet.mcap"
    summary = tmp_path / "master.json"
    cmd = master_cmd(tmp_path, ports, "--fleet", "--transport", "zenoh", "--spawn-slave",
                     "--pilot", "square", "--duration", "24", "--summary", str(summary),
                     "--record", str(rec), sets=[*SHORT_SQUARE, *link])
    cmd.remove("--headless")  # the page is on: it must show the lost vehicle
    with Proc(cmd, log=tmp_path / "master.out") as m:
        assert wait_for(lambda: "command takeoff" in m.output(), 60), m.output()[-3000:]
        pids = _spawned_pids(m.output())
        assert sorted(pids) == sorted(IDS)
        time.sleep(6.0)  # in the square
        os.kill(pids[KILLED], signal.SIGKILL)
        rc = m.wait(120)
        out = m.output()
    assert rc == 0, out[-3000:]
    s = read_json(summary)
    f = s["fleet"]
    print(f"\nfleet: session rms {s['rms_position_error_m']} m; " + "; ".join(
        f"{vid}: {v['link']}, rms {v['rms_position_error_m']} m, max "
        f"{v['max_position_error_m']} m, failsafe {v['failsafe_events']}, lost at "
        f"{v['lost_at_s']}, final {v['final_mode']}" for vid, v in f["vehicles"].items()))
    assert s["mission_done"] is True
    assert s["commands_issued"] == ["arm", "takeoff", "land", "disarm"]
    # the killed one: lost, in the summary and on the page
    assert f["lost"] == [KILLED]
    assert f["vehicles"][KILLED]["link"] == "lost"
    assert f["vehicles"][KILLED]["lost_events"] == 1
    assert f["page"][KILLED]["state"] == "lost"
    # the other two flew the square to the end in formation
    for vid in IDS:
        if vid == KILLED:
            continue
        v = f["vehicles"][vid]
        assert f["page"][vid]["state"] == "up"
        assert v["link"] == "up" and v["lost_events"] == 0
        assert v["rms_position_error_m"] is not None and v["rms_position_error_m"] <= 0.15, v
        assert v["max_position_error_m"] <= 0.40, v
        assert v["failsafe_events"] == 0, v
        assert v["final_mode"] in ("idle", "landed") and v["armed"] is False
        assert v["commands_issued"] == ["arm", "takeoff", "land", "disarm"]
        ss = v["slave"]  # the summary the spawned slave wrote
        assert ss["failsafe_events"] == {} and ss["final_mode"] == "idle"
        assert_no_collision(ss)
        assert [t["cause"] for t in ss["transitions"]] == [
            "arm", "takeoff", "at_target", "land", "touchdown", "disarm"]
    # one phantom per vehicle in the flight log
    from master.record.recorder import read_log

    topics = read_log(rec)
    for vid in IDS:
        assert len(topics.get(f"/fleet/{vid}/real/state", [])) > 100, vid
    assert len(topics[f"/fleet/{KILLED}/real/state"]) < len(topics["/fleet/drone1/real/state"])
