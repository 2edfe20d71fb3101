"""examples/minimal_client.py, written from PROTOCOL.md alone, flies a real slave:
arm, take-off, a 1 m square, landing, disarm — with and without the HMAC key."""

from __future__ import annotations

import ast
import json
import sys
from pathlib import Path

import pytest

from tests.system.harness import CONFIG, ROOT, Ports, Proc, read_json, set_args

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


@pytest.mark.parametrize("keyed", [False, True], ids=["crc", "hmac"])
def test_minimal_client_flies_the_square_and_lands_the_slave(tmp_path: Path,
                                                             keyed: bool) -> None:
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
    assert rc == 0, out[-3000:]
    result = json.loads(out.strip().splitlines()[-1])
    print(f"\nminimal client ({'hmac' if keyed else 'crc'}): {result}")
    assert result["final_mode"] == "idle" and result["armed"] is False
    assert result["max_altitude_m"] >= 0.9  # took off to ~1 m
    assert min(result["extent_xy_m"]) >= 0.9  # flew the 1 m square
    assert result["rms_error_m"] <= 0.15
    ss = read_json(tmp_path / "slave.json")
    assert [(t["from"], t["to"], t["cause"]) for t in ss["transitions"]] == [
        ("idle", "armed", "arm"), ("armed", "takeoff", "takeoff"),
        ("takeoff", "flying", "at_target"), ("flying", "landing", "land"),
        ("landing", "landed", "touchdown"), ("landed", "idle", "disarm")]
    assert ss["failsafe_events"] == {} and ss["final_mode"] == "idle" and not ss["armed"]
    assert ss["refs_rejected"] == 0 and ss["refs_accepted"] > 1000
    assert ss["link"]["authenticated"] is keyed
