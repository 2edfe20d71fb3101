"""lab.netlab.flood: bounded in count and time, loopback only, nothing it makes is accepted."""

from __future__ import annotations

import json
import socket
import subprocess
import time

import pytest

from common.link import Rejected, decode
from lab.netlab.flood import KINDS, Mutator, flood
from tests.support.robustness import PY, ROOT


@pytest.fixture
def sink():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    try:
        yield s
    finally:
        s.close()


def _drain(s: socket.socket) -> int:
    n = 0
    while True:
        try:
            s.recv(65535)
            n += 1
        except BlockingIOError:
            return n


def test_flood_stops_at_its_count(sink):
    res = flood(sink.getsockname()[1], count=500, seconds=10, rate=100_000, seed=1)
    assert res.sent == 500 and res.stopped_by == "count"
    assert sum(res.by_kind.values()) == 500 and set(res.by_kind) <= set(KINDS)
    time.sleep(0.05)
    assert _drain(sink) == 500


@pytest.mark.realtime  # its wall-clock bound: not in make test's idle lane
def test_flood_stops_at_its_time_limit_and_keeps_its_rate(sink):
    t0 = time.monotonic()
    res = flood(sink.getsockname()[1], count=1_000_000, seconds=0.5, rate=2_000, seed=2)
    assert time.monotonic() - t0 < 1.0
    assert res.stopped_by == "seconds"
    assert 500 <= res.sent <= 1_100, res  # ≈ 0.5 s × 2000/s
    _drain(sink)


@pytest.mark.parametrize("kw", [dict(host="10.0.0.1"), dict(count=-1), dict(seconds=0),
                                dict(seconds=1e6), dict(rate=0), dict(kinds=("nope",))])
def test_flood_refuses_unbounded_or_non_loopback_use(kw):
    args = dict(count=1, seconds=1.0, rate=10.0) | kw
    with pytest.raises(ValueError):
        flood(47999, **args)


@pytest.mark.parametrize("key", [None, b"k" * 32])
def test_nothing_the_flooder_makes_would_be_accepted(key):
    gen = Mutator(3, kinds=KINDS, key=key)
    for _ in range(5000):
        kind, data = gen.next()
        try:
            msg = decode(data, key)
        except Rejected:
            continue
        # what still decodes comes from a sender neither end accepts ("unknown_sender")
        assert msg.header.sender not in ("master", "slave"), (kind, msg.header)


@pytest.mark.slow
def test_flood_command_line_prints_its_result(sink):
    out = subprocess.run([PY, "-m", "lab.netlab.flood", "--port", str(sink.getsockname()[1]),
                          "--count", "200", "--seconds", "5", "--rate", "50000"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["sent"] == 200 and res["stopped_by"] == "count"
