"""Two hosts and a router, as network namespaces on this machine (design §10).

Real ``python -m master`` and ``python -m slave`` processes, each in its own namespace
(10.77.0.1 and 10.77.0.2 on a bridge; the router namespace is 10.77.0.3), fly the
scripted square over UDP, over Zenoh peer to peer and over Zenoh through
``python -m common.link.router`` in the third namespace. Meanwhile a forger in the router
namespace sends the sites datagrams without the key and with a wrong key: each is
rejected and counted by its reason, and the flight is unaffected. Without a key, neither
site starts. The UDP and the peer-to-peer flights fly at the same time
(:mod:`tests.support.pairs`). The namespaces exist only during this module and are
removed even when a test fails (try/finally, atexit, a per-process prefix). Run under the
flight lock.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from lab.netlab import netns
from lab.netlab.netem import NetemError, require_tools
from tests.support.collisions import assert_no_collision
from tests.support.pairs import Outcomes, fly_two_at_a_time
from tests.support.processes import (
    CONFIG,
    ROOT,
    SHORT_SQUARE,
    Proc,
    read_json,
    set_args,
    stop_after_disarm,
)

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

KEY_ENV = "QUADTELE_TWO_HOSTS_KEY"
KEY = "2h" * 16  # test-only key (32 bytes)
FLIGHT_S = 20.0
FORGE_ROUNDS = 150  # x 3 datagrams to each site, at 20 rounds/s from t = 3 s


def _why_no_namespaces() -> str | None:
    tools = require_tools()
    if tools:
        return tools
    if os.geteuid() != 0:
        return "network namespaces need root (run the suite as root to include these)"
    probe = f"qtbprobe{os.getpid()}"
    res = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    if res.returncode != 0:
        return f"cannot create a network namespace here: {res.stderr.strip()}"
    return None


NO_NS = _why_no_namespaces()
needs_ns = pytest.mark.skipif(NO_NS is not None, reason=NO_NS or "")


@pytest.fixture(scope="module")
def bed() -> Iterator[netns.Bed]:
    netns.remove_stale()
    try:
        with netns.testbed(netns.Bed.for_this_process("t")) as b:
            yield b
    except NetemError as exc:  # pragma: no cover - only where setup itself fails
        pytest.skip(f"cannot build the namespaces: {exc}")
    assert not netns.exists(b)


def _in(b: netns.Bed, host: str, *argv: str) -> list[str]:
    return ["ip", "netns", "exec", b.ns(host), sys.executable, *argv]


def _link_sets(b: netns.Bed, transport: str, mode: str) -> list[str]:
    sets = [f'link.transport="{transport}"', f'link.master_host="{b.addr("master")}"',
            f'link.slave_host="{b.addr("slave")}"', f'link.hmac_key_env="{KEY_ENV}"',
            'link.vehicle="nsdrone"']
    if mode == "router":
        sets += ['link.zenoh_mode="client"', f'link.router_host="{b.addr("router")}"']
    return sets


FORGER = textwrap.dedent("""
    import sys, time
    from common.link import Command, Reference, StateReport
    from common.link.codec import encode
    from common.link.protocol import Header, Message
    kind, targets, rounds = sys.argv[1], sys.argv[2].split(","), int(sys.argv[3])

    def forged(n):
        h = Header("master", 0x5EED, n, time.monotonic_ns())
        ref = Reference((0, 40, 0), (0, 0, 0), (1, 0, 0, 0), (1, 0, 0, 0), Command.LAND, 77)
        hs = Header("slave", 0x5EEE, n, time.monotonic_ns())
        st = StateReport((9, 9, 9), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (0, 0, 0, 0))
        wrong = b"not-the-key-" * 3
        return [encode(Message(h, ref), None), encode(Message(h, ref), wrong),
                encode(Message(hs, st), None), encode(Message(hs, st), wrong)]

    if kind == "udp":
        import socket
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        def send(i, d):
            host, port = targets[i].split(":")
            s.sendto(d, (host, int(port)))
    else:
        import json, zenoh
        from common.link.zenoh_transport import zenoh_config_json
        c = zenoh.Config()
        mode = "client" if kind == "router" else "peer"
        for k, v in zenoh_config_json(listen=[], connect=[targets[0]], mode=mode).items():
            c.insert_json5(k, v)
        z = zenoh.open(c)
        keys = ["quadtele/nsdrone/ref", "quadtele/nsdrone/state"]
        time.sleep(1.0)
        def send(i, d):
            z.put(keys[i], d)
    sent = 0
    for n in range(1, rounds + 1):
        a, b, c_, d = forged(n)
        for i, data in ((0, a), (0, b), (1, c_), (1, d)):
            send(i, data)
            sent += 1
        time.sleep(0.05)
    print(sent, flush=True)
""")


def _fly(b: netns.Bed, tmp: Path, transport: str, mode: str) -> dict[str, Any]:
    """One scripted square across the namespaces; returns both summaries and the
    forger's count."""
    env = {KEY_ENV: KEY}
    sets = [*_link_sets(b, transport, mode), *SHORT_SQUARE]
    procs: list[Proc] = []
    try:
        if mode == "router":
            router = Proc(_in(b, "router", "-m", "common.link.router", "--listen",
                              f"{b.addr('router')}:47011", "--stats", "5"),
                          log=tmp / "router.out").start()
            procs.append(router)
        slave = Proc(_in(b, "slave", "-m", "slave", "--config", CONFIG, "--summary",
                         str(tmp / "slave.json"), *set_args(sets)),
                     env=env, log=tmp / "slave.out").start()
        procs.append(slave)
        master = Proc(_in(b, "master", "-m", "master", "--config", CONFIG, "--headless",
                          "--pilot", "square", "--duration", str(FLIGHT_S), "--summary",
                          str(tmp / "master.json"),
                          *set_args([*sets, f'master.log_dir="{tmp}"'])),
                      env=env, log=tmp / "master.out").start()
        procs.append(master)
        if mode == "udp":
            targets = f"{b.addr('slave')}:47002,{b.addr('master')}:47001"
        elif mode == "router":
            targets = f"tcp/{b.addr('router')}:47011"
        else:  # anyone on the LAN can dial the slave's listener
            targets = f"tcp/{b.addr('slave')}:47010"
        time.sleep(3.0)
        forger = subprocess.run(
            _in(b, "router", "-c", FORGER, "udp" if mode == "udp" else mode, targets,
                str(FORGE_ROUNDS)), cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert forger.returncode == 0, forger.stderr
        rc = stop_after_disarm(master, 90)
        slave.stop()
        if mode == "router":
            router.stop()
        out = {"rc": rc, "master": read_json(tmp / "master.json"),
               "slave": read_json(tmp / "slave.json"), "forged": int(forger.stdout),
               "master_out": master.output()}
        if mode == "router":
            out["router_out"] = router.output()
        return out
    finally:
        for p in procs:
            p.kill()


def _assert_clean_flight_across(r: dict[str, Any],
                                sites: tuple[str, ...] = ("slave", "master")) -> None:
    s, ss = r["master"], r["slave"]
    assert r["rc"] == 0, r["master_out"][-3000:]
    assert s["authenticated"] is True and ss["link"]["authenticated"] is True
    assert s["rms_position_error_m"] is not None and s["rms_position_error_m"] <= 0.15, s
    assert s["max_position_error_m"] <= 0.40, s
    assert s["failsafe_events"] == 0, s["failsafe_kinds"]
    assert s["mission_done"] is True
    assert s["commands_issued"] == ["arm", "takeoff", "land", "disarm"]
    assert ss["final_mode"] in ("idle", "landed") and not ss["armed"]
    assert sum(ss["failsafe_events"].values()) == 0, ss["failsafe_events"]
    assert_no_collision(ss)
    assert s["virtual_path_length_m"] >= 8.0
    assert s["states_received"] > 0.9 * 100 * s["duration_s"] * 0.9
    # every forged datagram that reached a site was rejected there, with its reason
    per_site = r["forged"] // 2
    for where, reasons in (("slave", ss["rejected_by_reason"]),
                           ("master", s["rejected_by_reason"])):
        if where not in sites:
            continue
        assert {"missing_mac", "bad_mac"} <= set(reasons), (where, reasons)
        assert reasons["missing_mac"] + reasons["bad_mac"] >= 0.9 * per_site, (where, reasons)
    assert ss["refs_accepted"] > 1500


def _report(name: str, r: dict[str, Any]) -> None:
    s = r["master"]
    print(f"\n{name}: rms {s['rms_position_error_m']} m, max {s['max_position_error_m']} m, "
          f"rtt p50 {s['link_rtt_ms_p50']} ms p99 {s['link_rtt_ms_p99']} ms, one-way p50 "
          f"{s['link_one_way_ms_p50']} ms, failsafe {s['failsafe_events']}, states "
          f"{s['states_received']}, lost down {s['link_lost_down']}, slave loop "
          f"{s['slave_loop_hz']} Hz; forged {r['forged']}: master rejected "
          f"{s['rejected_by_reason']}, slave rejected {r['slave']['rejected_by_reason']}")


@pytest.fixture(scope="module")
def paired(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory,
           bed: netns.Bed) -> Outcomes:
    """The UDP and the Zenoh peer-to-peer squares at the same time (tests.support.pairs):
    their ports (UDP 47001/47002, Zenoh TCP 47010) and forgers are apart; the router's
    flight, on the same key expressions, flies alone."""
    return fly_two_at_a_time(request, tmp_path_factory, {
        "test_square_across_namespaces_over_udp": lambda tmp: _fly(bed, tmp, "udp", "udp"),
        "test_square_across_namespaces_over_zenoh_peer_to_peer":
            lambda tmp: _fly(bed, tmp, "zenoh", "peer"),
    })


@needs_ns
def test_square_across_namespaces_over_udp(paired: Outcomes,
                                           request: pytest.FixtureRequest) -> None:
    r = paired.take(request.node.name)
    _report("udp", r)
    _assert_clean_flight_across(r)
    assert "transport udp 10.77.0.1:47001 -> 10.77.0.2:47002, HMAC on" in r["master_out"]


@needs_ns
def test_square_across_namespaces_over_zenoh_peer_to_peer(paired: Outcomes,
                                                          request: pytest.FixtureRequest
                                                          ) -> None:
    r = paired.take(request.node.name)
    _report("zenoh peer", r)
    # the forger dials the slave's listener; a peer does not forward to other peers, so
    # only the slave hears it (the master listens nowhere)
    _assert_clean_flight_across(r, sites=("slave",))
    assert "zenoh peer connecting to tcp/10.77.0.2:47010" in r["master_out"]


@needs_ns
def test_square_across_namespaces_over_zenoh_via_the_router(bed: netns.Bed,
                                                            tmp_path: Path) -> None:
    r = _fly(bed, tmp_path, "zenoh", "router")
    _report("zenoh router", r)
    _assert_clean_flight_across(r)
    assert "zenoh client of router tcp/10.77.0.3:47011" in r["master_out"]
    final = json.loads(r["router_out"].strip().splitlines()[-1])
    assert final["event"] == "router_summary"
    # the whole flight went through the router (both sites are clients: no other path)
    assert final["messages"]["quadtele/nsdrone/ref"] >= r["master"]["refs_sent"] * 0.95
    assert final["messages"]["quadtele/nsdrone/state"] >= r["master"]["states_received"]


@needs_ns
@pytest.mark.parametrize(("prog", "flags"), [
    ("master", ["--headless", "--master-host", "10.77.0.1", "--peer-host", "10.77.0.2"]),
    ("slave", ["--slave-host", "10.77.0.2", "--peer-host", "10.77.0.1"]),
    ("slave", ["--transport", "zenoh", "--router", "10.77.0.3:47011"]),
])
def test_without_a_key_neither_site_starts(bed: netns.Bed, prog: str,
                                           flags: list[str]) -> None:
    host = "master" if prog == "master" else "slave"
    res = subprocess.run(_in(bed, host, "-m", prog, *flags), cwd=ROOT, capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert "beyond loopback needs the HMAC key" in lines[0]
    assert "link.hmac_key_env" in lines[0] and "link.hmac_key_file" in lines[0]


@needs_ns
def test_page_on_another_address_only_with_the_flag_and_a_warning(bed: netns.Bed,
                                                                  tmp_path: Path) -> None:
    sets = [*_link_sets(bed, "udp", "udp"), "master.slave_startup_timeout_s=2",
            f'master.log_dir="{tmp_path}"']
    with Proc(_in(bed, "master", "-m", "master", "--config", CONFIG, "--pilot", "hover",
                  "--duration", "1", "--ui-host", bed.addr("master"), *set_args(sets)),
              env={KEY_ENV: KEY}, log=tmp_path / "m.out") as m:
        m.wait(90)
        out = m.output()
    assert (f"WARNING: the operator page is served on {bed.addr('master')}:" in out
            and "anyone who can reach it can press Disarm or Land" in out), out[-2000:]
    assert f"UI: http://{bed.addr('master')}:" in out
