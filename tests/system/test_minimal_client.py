"""examples/minimal_client.py, written from PROTOCOL.md alone, flies a real slave:
arm, take-off, a 1 m square, landing, disarm — with and without the HMAC key (the two
flights at the same time: :mod:`tests.support.pairs`)."""

from __future__ import annotations

import ast
import json
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.support.collisions import assert_no_collision
from tests.support.pairs import Outcomes, fly_two_at_a_time
from tests.support.processes import CONFIG, ROOT, Ports, Proc, read_json, set_args

pytestmark = pytest.mark.slow
CLIENT = ROOT / "examples" / "minimal_client.py"
KEY_ENV = "QUADTELE_MINIMAL_CLIENT_KEY"


def test_the_client_is_small_and_imports_nothing_of_the_project() -> None:
    text = CLIENT.read_text()
    assert len(text.splitlines()) <= 80
    tops = set()
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            tops |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            tops.add((node.module or "").split(".")[0])
    assert tops - set(sys.stdlib_module_names) == {"numpy", "msgpack"}


def _fly_minimal_client(keyed: bool) -> Callable[[Path], tuple[int, str, Path]]:
    def fly(tmp_path: Path) -> tuple[int, str, Path]:
        ports = Ports()
        sets = [f"link.master_port={ports.master}", f"link.slave_port={ports.slave}"]
        env = {KEY_ENV: "m" * 32} if keyed else {}
        if keyed:
            sets.append(f'link.hmac_key_env="{KEY_ENV}"')
        with Proc([sys.executable, "-m", "slave", "--config", CONFIG, "--summary",
                   str(tmp_path / "slave.json"), *set_args(sets)], env=env,
                  log=tmp_path / "slave.out") as slave:
            with Proc([sys.executable, str(CLIENT), "--slave", f"127.0.0.1:{ports.slave}",
                       "--bind", f"127.0.0.1:{ports.master}",
                       *(["--key-env", KEY_ENV] if keyed else [])],
                      env=env, log=tmp_path / "client.out") as client:
                rc = client.wait(120)
                out = client.output()
            slave.stop()
        return rc, out, tmp_path
    return fly


@pytest.fixture(scope="module")
def client_flights(request: pytest.FixtureRequest,
                   tmp_path_factory: pytest.TempPathFactory) -> Outcomes:
    """The keyless and the keyed flight, at the same time (independent ports/dirs)."""
    return fly_two_at_a_time(request, tmp_path_factory, {
        f"test_minimal_client_flies_the_square_and_lands_the_slave[{i}]":
            _fly_minimal_client(i == "hmac") for i in ("crc", "hmac")})


@pytest.mark.parametrize("keyed", [False, True], ids=["crc", "hmac"])
def test_minimal_client_flies_the_square_and_lands_the_slave(
        client_flights: Outcomes, request: pytest.FixtureRequest, keyed: bool) -> None:
    rc, out, tmp_path = client_flights.take(request.node.name)
    assert rc == 0, out[-3000:]
    result = json.loads(out.strip().splitlines()[-1])
    print(f"\nminimal client ({'hmac' if keyed else 'crc'}): {result}")
    assert result["final_mode"] == "idle" and result["armed"] is False
    assert result["max_altitude_m"] >= 0.9  # took off to ~1 m
    assert min(result["extent_xy_m"]) >= 0.9  # flew the 1 m square
    assert result["rms_error_m"] <= 0.15
    # wire v3: the client read the result of its disarm in the air, refused and why
    assert result["disarm_in_air"] == ["refused", "flying"], result
    ss = read_json(tmp_path / "slave.json")
    assert [(t["from"], t["to"], t["cause"]) for t in ss["transitions"]] == [
        ("idle", "armed", "arm"), ("armed", "takeoff", "takeoff"),
        ("takeoff", "flying", "at_target"), ("flying", "landing", "land"),
        ("landing", "landed", "touchdown"), ("landed", "idle", "disarm")]
    assert ss["failsafe_events"] == {} and ss["final_mode"] == "idle" and not ss["armed"]
    assert_no_collision(ss)
    assert ss["command_refusals"] == {"refused: flying": 1}, ss["command_refusals"]
    assert [(c["command"], c["result"]) for c in ss["command_results"]] == [
        ("arm", "done"), ("takeoff", "accepted"), ("takeoff", "done"), ("disarm", "refused"),
        ("land", "accepted"), ("land", "done"), ("disarm", "done")], ss["command_results"]
    # with a key, the references the client sent before it had heard the slave do not
    # echo the slave's session: not used, each counted as unconfirmed (PROTOCOL.md §4)
    reasons = ss["rejected_by_reason"]
    assert set(reasons) <= ({"unconfirmed"} if keyed else set()), reasons
    # (those are the client's references from before it heard the slave: ~20 on a quiet
    # host, more when the processes start slowly)
    assert (ss["refs_rejected"] == reasons.get("unconfirmed", 0) == ss["refs_unconfirmed"]
            <= result["refs_before_first_state"]), (ss["refs_unconfirmed"], result)
    assert ss["refs_accepted"] > 1000
    assert ss["link"]["authenticated"] is keyed
